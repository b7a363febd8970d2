# Parameters of the mavlink_bridge node (ros2 run uavjam_ros mavlink_bridge --ros-args
# --params-file config/mavlink.yaml). `uavjam export/upload --config` read the mission keys
# from the same place, so the node and the CLI build the same mission.
mavlink_bridge:
  ros__parameters:
    # Home: the WGS84 point where Alice stands (local origin). Default: ArduPilot SITL's CMAC.
    home_lat_deg: -35.363261
    home_lon_deg: 149.165230
    home_alt_m: 584.0            # metres above mean sea level
    autopilot: ardupilot         # ardupilot (item 0 is home) | px4
    end_action: rtl              # land | rtl | loiter
    tolerance_m: 1.0             # merge slots whose positions stay within this of the segment
    max_items: 700               # refuse longer missions (raise tolerance_m instead)
    # Jammer power -> DO_SET_SERVO: 0 W -> pwm_min_us, full scale -> pwm_max_us.
    servo_channel: 9
    pwm_min_us: 1000
    pwm_max_us: 2000
    power_full_scale_w: 0.0      # <= 0: the scenario's peak UAV power
    power_step_w: -1.0           # new servo item when power changes by more; < 0: 5 % of full scale
    # Files written on each new plan.
    export_dir: ""               # "" : ~/.uavjam/missions
    formats: all                 # waypoints | plan | all
    # Upload: "" disables it. udpout:HOST:PORT, udpin:HOST:PORT or tcp:HOST:PORT.
    url: ""
    signing_key_file: ""         # 32 raw bytes or 64 hex digits; "" : no signing
    clear_on_failure: true
    response_timeout_s: 1.5      # mission protocol default timeout
    retries: 5                   # mission protocol retries
    # Position relay: GLOBAL_POSITION_INT from the autopilot -> /uav/pose in local metres.
    # Topics (/uavjam/plan in; /uavjam/upload_status, /uav/pose, /uav/state, /diagnostics out)
    # are fixed names: remap them with --ros-args -r if needed.
    relay_position: false
    heartbeat_timeout_s: 5.0
    diagnostics_period_s: 1.0
    # Fly each plan on the autopilot at url (issue 10): none | offboard | mission. Flying
    # publishes /uav/pose, /uav/state (slot clock) and /alice/source_power (W); files in
    # flight_dir/flight_<plan id>/ ('' : export_dir).
    fly_mode: none
    flight_dir: ''
    ready_timeout_s: 120.0
    link_timeout_s: 5.0
    # WPNAV_SPEED = this x the plan's largest speed (at least 10 m/s): a late vehicle catches up
    # at (margin - 1) x the design speed (MODEL.md section 9); 1.5 regains a lag in twice its length.
    catch_up_margin: 1.5
    # On a SITL only: SIM_WIND_* set before arming, "SPEED,FROM_DEG[,TURB]" (uavjam fly --wind,
    # uavjam demo --autopilot sitl --wind); '' leaves the simulator's wind as it is.
    sim_wind: ''
    # Mission mode: later than this at the next waypoint, DO_CHANGE_SPEED to arrive on time
    # (at most the speed limit); 0: off.
    mission_late_s: 1.0
    # Closed loop: replan the rest of the flight from the current state (energy left) when the
    # error or the lateness passes these; 0: off. replan_solve_s: the solve's wall-clock limit.
    replan_error_m: 0.0
    replan_late_s: 0.0
    replan_solve_s: 60.0
    # A fleet (issue 18 item 5; launch/fleet.launch.py sets them): this vehicle's id and every
    # vehicle's, comma-separated. The bridges hold at their starts until all vehicles are at
    # theirs, start slot 0 together and all RTL when one fails (/uavjam/fleet_events). '' : alone.
    vehicle_id: ''
    fleet_vehicles: ''

# Jammer power encoding and flight settings read by `uavjam export/upload/fly --config` (not
# yet parameters of the bridge node, which uses these defaults). docs/MAVLINK.md has the math.
uavjam_mission:
  ros__parameters:
    # dbm: pwm_min_us = off (0 W); pwm_floor_us..pwm_max_us run linearly in dBm from
    # (full scale - power_floor_db) to full scale. linear: 0 W..full scale linear in watts.
    power_encoding: dbm
    pwm_floor_us: 0              # <= 0: pwm_min_us + 10 % of the span (1100 us)
    power_floor_db: 60.0         # dB below full scale; plan powers below it are flown as off
    power_step_db: 0.25          # new servo item when the power moves by more (error <= 0.5 dB)
