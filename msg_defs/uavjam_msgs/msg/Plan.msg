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

# Average secrecy rate figures of the plan [bit/s/Hz] (NaN: not given).
float64 expected_bps_hz
float64 worst_bps_hz
float64 objective_bps_hz
# CVaR at `alpha` [bit/s/Hz] and the share of Eve's region with secrecy >= s_min (0..1).
float64 cvar_bps_hz
float64 coverage

# The risk levels and the prior over Eve's position the figures are taken at. They are also
# in scenario_json (keys alpha, s_min, eve_prior*), which is what receivers compute with and
# which they check these against; a grid prior's weights are in it too (eve_prior_grid_m),
# so the plan is self-contained. `prior` is one line (uavjam_ros.prior.spec), e.g.
# "uniform", "gaussian(x=150, y=250, sigma=40)", "mixture(3*gaussian(...) + 1*gaussian(...))".
float64 alpha
float64 s_min
string prior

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
