# Two jammers (issue 18) on the sitl_short geometry: the fleet launch and demo tests.
alice_m: [0.0, 0.0, 0.0]
bob_m: [300.0, 0.0, 0.0]
eve_candidates_m:
  - [150.0, 250.0, 0.0]
  - [350.0, 0.0, 0.0]
  - [300.0, 20.0, 0.0]
  - [300.0, 70.0, 0.0]
uav_start_m: [60.0, 100.0]       # short flight for the SITL tests (Table I: [-100, 100])
uav_end_m: [240.0, 100.0]
altitude_m: 30.0                  # (Table I: 100 m) a short climb
max_speed_mps: 3.0
slot_s: 0.5
flight_time_s: 80.0
beta0_db: 90.0                    # reference SNR at 1 m per watt (gamma0 = 1e9)
path_loss_exponent: 3.4           # ground channels (psi)
eve_mean_gain_db: 20.0            # y_e of the paper's model ("20 dBm" read as 20 dB)
uav_power_avg_dbm: 10.0           # 0.01 W
uav_power_peak_dbm: 16.020599913279624   # 4 x average = 0.04 W
source_power_avg_dbm: 30.0        # 1 W
source_power_peak_dbm: 36.0       # 3.981 W
ellipse_a_m: 450.0
guard_bob_m: 50.0
guard_alice_m: 50.0
rel_tol: 1.0e-5                   # theta
max_iterations: 200               # m_max
opt_sample_points: 300            # stratified optimization sample of Eve's region
eval_grid_spacing_m: 5.0          # evaluation grid (>= 10,000 points for Table I)
uavs:
  - {id: uav0, uav_start_m: [60.0, 80.0], uav_end_m: [240.0, 80.0]}
  - {id: uav1, uav_start_m: [60.0, 140.0], uav_end_m: [240.0, 140.0]}
separation_m: 20.0
