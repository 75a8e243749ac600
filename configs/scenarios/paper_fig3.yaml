# The seed paper's Section IV simulation (Fig. 3): three static obstacles, three starts.
# Starts are [-2.0, 3 - i*8/1.7] for i = 0, 1, 2 (the print's "-3 - i 8/1.7" is a misprint;
# Section VI quotes [-2.0, 3 - 8/1.7] for i = 1). Temporary targets at 3 m as in the text, which does
# not meet the paper's own d > 1 + r_d/r_m (a warning says so).
name: paper-fig3
description: Seed paper Section IV / Fig. 3 - three static obstacles, three initial conditions.
law: {k_eta: 1.0, k_g: 2.0, k_zeta: 2.0, r_m: 2.0, r_d: 4.0, temp_target_distance_m: 3.0}
dynamics: {mass_kg: 0.619, k_d: 3.0, dt_s: 0.001, t_max_s: 60.0, arrival_tolerance_m: 0.05}
goal: [24.0, 2.0]
obstacles: [[6.0, 0.0], [12.5, 3.5], [18.0, -1.0]]
starts: [[-2.0, 3.0], [-2.0, -1.70588], [-2.0, -6.41176]]
