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
# Share of Eve's region (under the prior) where the secrecy rate is > 0 (0..1).
float64 positive_share
# CVaR_alpha: the mean secrecy over the worst `alpha` share of Eve's region under the prior.
float64 cvar_bps_hz
# Share of Eve's region (under the prior) with secrecy >= s_min (0..1).
float64 coverage

# The same figures of the flight so far: the rates averaged over the slots; the secrecy
# figures (worst, mean, positive share, CVaR, coverage) of the per-point flight-average
# secrecy, as the plan reports them (after the last slot they equal `uavjam evaluate`).
float64 avg_bob_rate_bps_hz
float64 avg_eve_rate_worst_bps_hz
float64 avg_eve_rate_mean_bps_hz
float64 avg_secrecy_worst_bps_hz
float64 avg_secrecy_mean_bps_hz
float64 avg_positive_share
float64 avg_cvar_bps_hz
float64 avg_coverage

# Candidate Eve positions and the secrecy rate at each (this slot / flight average).
geometry_msgs/Point[] eve_candidates
float64[] secrecy_at_candidates_bps_hz
float64[] avg_secrecy_at_candidates_bps_hz

# The plan these figures were computed against.
string plan_id

# The risk levels and the prior over Eve's position the figures are taken at (the plan's):
# means, CVaR and coverage weight the evaluation grid by the prior. `prior` is one line,
# e.g. "uniform" or "gaussian(x=150, y=250, sigma=40)" (uavjam_ros.prior.spec).
float64 alpha
float64 s_min
string prior
