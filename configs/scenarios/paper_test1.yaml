# The seed paper's outdoor Test 1 (Section V-A, Fig. 5), simulated with the paper's model.
# The print says "security radius of r_d = 2 m"; r_m = 2 m and r_d = 4 m as in Section IV.
name: paper-test1
description: Seed paper Test 1 - two fixed obstacles, temporary targets at 6 m.
law: {k_eta: 1.0, k_g: 2.0, k_zeta: 2.0, r_m: 2.0, r_d: 4.0, temp_target_distance_m: 6.0}
dynamics: {mass_kg: 0.619, k_d: 3.0, dt_s: 0.001, t_max_s: 60.0, arrival_tolerance_m: 0.05}
goal: [-1.42, 1.18]
obstacles: [[5.0, 0.0], [11.3, -1.5]]
starts: [[18.75, -2.25]]
