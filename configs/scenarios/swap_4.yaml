# Four drones swapping through the centre of a 20 m circle, exactly symmetric (issue 10): the
# paper's law deadlocks here (simulate --law mapof), mapof_plus's reciprocal rule makes them pass
# round a small roundabout. r_m 3, r_d 6, targets 8 m, 2 m/s, 120 s, arrival 0.3 m, dt 0.01 s.
name: swap-4
description: Four drones swap sides through one point (a symmetric circle swap).
law: {k_eta: 1.0, k_g: 2.0, k_zeta: 2.0, r_m: 3.0, r_d: 6.0, temp_target_distance_m: 8.0}
control_law: mapof_plus
dynamics: {mass_kg: 0.619, k_d: 3.0, dt_s: 0.01, t_max_s: 120.0, arrival_tolerance_m: 0.3, max_speed_m_s: 2.0}
obstacles: []
drones:
  - {uav_id: uav1, start: [10.0, 0.0], goal: [-10.0, 0.0]}
  - {uav_id: uav2, start: [0.0, 10.0], goal: [0.0, -10.0]}
  - {uav_id: uav3, start: [-10.0, 0.0], goal: [10.0, 0.0]}
  - {uav_id: uav4, start: [0.0, -10.0], goal: [0.0, 10.0]}
