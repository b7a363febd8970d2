# State of the (simulated) UAV, published by sim_uav besides its pose.

std_msgs/Header header

# Slot being flown, and the time at the end of it [s].
uint32 slot
float64 t_s
# Position in local metres (x east, y north, z up).
geometry_msgs/Point position
float64 source_power_w
float64 jam_power_w

# The plan being flown ("" when none).
string plan_id
# True once the last slot of the plan has been flown.
bool finished
# True while the UAV holds its position (no plan, or paused).
bool holding
