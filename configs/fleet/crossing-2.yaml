# Issue 12's SITL acceptance, 2-drone crossing: issue 5's demo geometry (the default before issue 10
# made it 4 drones). Two drones swap sides between two static obstacles at 5 m altitude.
# mapof-service demo --scenario configs/fleet/crossing-2.yaml [--autopilot ARDUCOPTER]
name: crossing-2
description: UAV 1 and UAV 2 swap sides between two static obstacles at 5 m altitude.
fleet: demo
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
altitude_m: 5.0
max_speed_m_s: 0.85
mapof: {k_eta: 1.0, k_g: 2.0, k_zeta: 2.0, r_m: 3.0, r_d: 6.0, temp_target_distance_m: 8.0}
control_law: mapof_plus
obstacles:
  - {x_m: -8.0, y_m: -0.5}
  - {x_m: 8.0, y_m: -1.5}
drones:
  - {uav_id: uav1, start: [-20.0, 0.0], goal: [20.0, -1.0]}
  - {uav_id: uav2, start: [20.0, -3.0], goal: [-20.0, 2.4]}
