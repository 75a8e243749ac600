# Issue 10's 4-drone demo candidate: a head-on pair and a crossing pair between the demo's two
# obstacles. In core/fleet_sim (copter) all four arrive (separation >= 3.69 m); on the real stack
# (mapof-service demo --scenario configs/fleet/demo-4.yaml) uav1 was held as stuck 26.2 m out
# (2026-12-15): the open defect before this can become the demo's default.
name: demo-4
description: four drones between two static obstacles - a head-on pair and a crossing pair.
fleet: demo
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
altitude_m: 5.0
max_speed_m_s: 0.85
mapof: {k_eta: 1.0, k_g: 2.0, k_zeta: 2.0, r_m: 3.0, r_d: 6.0, temp_target_distance_m: 8.0}
control_law: mapof_plus
time_limit_s: 150
obstacles:
  - {x_m: -8.0, y_m: -0.5}
  - {x_m: 8.0, y_m: -1.5}
drones:
  - {uav_id: uav1, start: [-20.0, 0.0], goal: [20.0, 0.0]}
  - {uav_id: uav2, start: [20.0, 0.0], goal: [-20.0, 0.0]}
  - {uav_id: uav3, start: [-12.0, -16.0], goal: [12.0, 16.0]}
  - {uav_id: uav4, start: [12.0, -16.0], goal: [-12.0, 16.0]}
