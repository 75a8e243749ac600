# Issue 12's SITL acceptance, head-on pair: two drones fly exactly at each other on one line
# (the paper's law deadlocks here; mapof_plus's reciprocal rule resolves it). No static obstacles.
# mapof-service demo --scenario configs/fleet/head-on-2.yaml [--autopilot ARDUCOPTER]
name: head-on-2
description: UAV 1 and UAV 2 swap ends of one 40 m east-west line at 5 m altitude.
fleet: demo
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
altitude_m: 5.0
max_speed_m_s: 0.85
mapof: {k_eta: 1.0, k_g: 2.0, k_zeta: 2.0, r_m: 3.0, r_d: 6.0, temp_target_distance_m: 8.0}
control_law: mapof_plus
obstacles: []
drones:
  - {uav_id: uav1, start: [-20.0, 0.0], goal: [20.0, 0.0]}
  - {uav_id: uav2, start: [20.0, 0.0], goal: [-20.0, 0.0]}
