# A mission plan (MODEL.md): the UAV's trajectory and powers, one entry per time slot.
# Positions are local metres, x east, y north, z up, Alice at the origin.

std_msgs/Header header

# Objective the plan was solved for: one of the OBJECTIVE_* values below (the same as
# uavjam_ros.objectives.ALL; receivers refuse any other).
string OBJECTIVE_EXPECTED="expected"
string OBJECTIVE_WORST="worst"
string OBJECTIVE_KNOWN="known"
string OBJECTIVE_PAPER="paper"
string OBJECTIVE_STRAIGHT="straight"
string OBJECTIVE_HOVER="hover"
string OBJECTIVE_CVAR="cvar"
string OBJECTIVE_COVERAGE="coverage"
string objective
# Slot length [s].
float64 slot_s
# waypoints[n] is q[n], the UAV position at the end of slot n [m].
geometry_msgs/Point[] waypoints
# t_s[n] = (n + 1) * slot_s, the time at the end of slot n [s].
float64[] t_s
# Alice's transmit power in slot n [W].
float64[] source_power_w
# The UAV's jamming power in slot n [W].
float64[] jam_power_w

# Average secrecy rate figures of the plan [bit/s/Hz].
float64 expected_bps_hz
float64 worst_bps_hz
float64 objective_bps_hz

# Solver outcome.
bool converged
uint32 iterations
float64 solve_s

# q0, the UAV position at t = 0 [m].
geometry_msgs/Point start

# Content hash of the plan, so consumers can tell a new plan from a repeat.
string plan_id
# The resolved scenario as JSON, so consumers compute with the planner's numbers.
string scenario_json

# Time into the flight at which slot 0 of this plan begins [s]: 0 for a plan flown from
# the mission start; > 0 for a plan made by ~/replan_from_current, which continues the
# flight of parent_plan_id from `start` (the UAV's position at that time).
float64 flight_offset_s
string parent_plan_id
