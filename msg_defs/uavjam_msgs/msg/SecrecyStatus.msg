# Live secrecy figures for the current slot, published by the monitor.
# Rates are in bit/s/Hz; positions in local metres (x east, y north, z up).

std_msgs/Header header

uint32 slot
# Time at the end of the slot [s].
float64 t_s
geometry_msgs/Point uav_position
float64 source_power_w
float64 jam_power_w

# Figures of this slot, over the evaluation grid of Eve's region.
float64 bob_rate_bps_hz
float64 eve_rate_worst_bps_hz
float64 eve_rate_mean_bps_hz
float64 secrecy_worst_bps_hz
float64 secrecy_mean_bps_hz
# Fraction of region points where the secrecy rate is > 0 (0..1).
float64 positive_share

# The same five figures averaged over the flight so far.
float64 avg_bob_rate_bps_hz
float64 avg_eve_rate_worst_bps_hz
float64 avg_eve_rate_mean_bps_hz
float64 avg_secrecy_worst_bps_hz
float64 avg_secrecy_mean_bps_hz

# Candidate Eve positions and the secrecy rate at each (this slot / flight average).
geometry_msgs/Point[] eve_candidates
float64[] secrecy_at_candidates_bps_hz
float64[] avg_secrecy_at_candidates_bps_hz

# The plan these figures were computed against.
string plan_id
