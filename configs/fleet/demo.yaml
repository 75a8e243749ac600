# The default fleet scenario of `mapof-service demo` (issue 10): four drones between two static
# obstacles - a head-on pair (uav1, uav2 swap the ends of y = 0) and a crossing pair (uav3, uav4
# on the diagonals), all meeting in the middle. Local metres (x east, y north) around the
# origin; see docs/demo.md. Issue 5's 2-drone demo is configs/fleet/crossing-2.yaml.
name: demo
description: four drones between two static obstacles - a head-on pair and a crossing pair.
fleet: demo
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_amsl_m: 488.0}
altitude_m: 5.0
max_speed_m_s: 0.85                   # the speed bound allows 0.89 here (check-config on a drone config)
mapof: {k_eta: 1.0, k_g: 2.0, k_zeta: 2.0, r_m: 3.0, r_d: 6.0, temp_target_distance_m: 8.0}
control_law: mapof_plus          # the fleet-grade law (docs/mapof-law.md); mapof: the paper's
time_limit_s: 150
obstacles:
  - {x_m: -8.0, y_m: -0.5}
  - {x_m: 8.0, y_m: -1.5}
drones:
  - {uav_id: uav1, start: [-20.0, 0.0], goal: [20.0, 0.0]}
  - {uav_id: uav2, start: [20.0, 0.0], goal: [-20.0, 0.0]}
  - {uav_id: uav3, start: [-12.0, -16.0], goal: [12.0, 16.0]}
  - {uav_id: uav4, start: [12.0, -16.0], goal: [-12.0, 16.0]}
