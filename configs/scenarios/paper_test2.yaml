# The seed paper's outdoor Test 2 (Section V-B, Fig. 6): UAV 2 is a moving obstacle flying to its own
# goal under F1 alone; only UAV 1 avoids. UAV 1 starts at [-15, 0]: the print's [0, -15] is a misprint
# (from there the two never come within r_d of each other, and nothing matches "two UAVs flying in
# parallel but going in different directions").
name: paper-test2
description: Seed paper Test 2 - a second UAV as a moving obstacle, 1 m/s speed limit.
law: {k_eta: 1.0, k_g: 2.0, k_zeta: 2.0, r_m: 3.0, r_d: 6.0, temp_target_distance_m: 8.0}
dynamics: {mass_kg: 0.619, k_d: 3.0, dt_s: 0.001, t_max_s: 120.0, arrival_tolerance_m: 0.05, max_speed_m_s: 1.0}
goal: [3.75, -1.0]
obstacles: []
starts: [[-15.0, 0.0]]
moving_obstacles:
  - {start: [3.2, -3.2], goal: [-16.2, 2.4], radius_m: 0.0}
