# ROS 2 parameters of the uavjam nodes (ros2 run ... --ros-args --params-file config/nodes.yaml,
# or launch/uavjam.launch.py). Every key is declared by the node it belongs to, with a
# description and a range: `ros2 param describe /planner flight_time_s`.
# Floating-point values keep their decimal point: ROS reads 300 as an integer.
# Sections are "/**/<node>" so that they also apply to a stack in a namespace (__ns:=/uav1).
/**/planner:
  ros__parameters:
    scenario_file: ""            # empty: Table I (config/scenarios/table1.yaml)
    objective: expected          # expected | worst | cvar | coverage | known | paper | straight | hover
    eve_x_m: 150.0               # Eve for `known` / `hover`
    eve_y_m: 250.0
    # Scenario overrides (every scalar key of the scenario file, plus uav_start_m and
    # uav_end_m) default to the scenario file's values; set them here only to override, e.g.
    # flight_time_s: 300.0
    # Risk levels of the cvar / coverage objectives and of every plan's figures (MODEL.md 4.1):
    # alpha: 0.5                 # CVaR over the worst alpha share of E, in (0, 1]
    # s_min: 0.05                # a point is covered when its secrecy is >= s_min [bit/s/Hz], > 0
    # Prior over Eve's position, one line (default: the scenario file's, e.g. "uniform"):
    # prior: "gaussian(x=150.0, y=250.0, sigma=40.0)"   # centre in E, sigma > 0 [m]
    # prior: "mixture(3*gaussian(x=150.0, y=250.0, sigma=40.0) + 1*gaussian(x=300.0, y=70.0, sigma=20.0))"
    # prior: "grid(/path/prior.csv)"   # rows x_m,y_m,weight; the plan carries them inline
    speed_margin: 0.0            # plan at max_speed_mps / (1 + m): speed in hand to catch up
    plan_store_path: ~/.ros/uavjam/plan.json
    restore_plan: true
    plan_on_start: true
    replan_on_change: true
    replan_lead_slots: 0         # 0: from the solve time and the UAV's time scale
    diagnostics_period_s: 1.0
/**/sim_uav:
  ros__parameters:
    time_scale: 1.0              # 1.0 is real time
    pose_rate_hz: 50.0
    hold_rate_hz: 2.0
    initial_xy_m: [-100.0, 100.0]
    altitude_m: 100.0
/**/monitor:
  ros__parameters:
    heatmap_resolution_m: 10.0
    heatmap_rate_hz: 2.0
    heatmap_max_bps_hz: 0.0      # 0: Bob's rate in the slot is 100 in the heat map
    markers_rate_hz: 2.0
