# Written by experiments/human_models/spin_from_deepmind.py; do not edit by hand.
_doc: 'Spin distributions (rad/s, world frame: x across, y toward the opponent, z up) that the throw samplers (ttjax.samplers) give the player
  throws. The spin is drawn from DeepMind''s recorded ball states, not measured from the player: the seed''s player models (Table 1 / Table 9)
  give no spin, and nothing better exists for them.'
source: 'Google DeepMind, google-deepmind/competitive_robot_table_tennis (D''Ambrosio et al., ''Achieving Human Level Competitive Robot Table
  Tennis'', ICRA 2025): data/real/deepmind_ball_states/serves.json and rallies.json, w_vel_x/y/z of the states with vel_y < 0 (coming to the robot)'
license: CC-BY 4.0 (https://creativecommons.org/licenses/by/4.0/legalcode), Copyright 2025 Google LLC
how: 'per component the empirical quantiles at `levels`; the correlation of the components'' normal scores (Gaussian copula). A draw: z ~ N(0,
  R), u = Phi(z), w_i = Q_i(u_i), Q_i piecewise linear between the quantiles.'
computed_by: experiments/human_models/spin_from_deepmind.py
date: '2026-12-24'
levels: [0.0, 0.005, 0.01, 0.025, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 0.975,
  0.99, 0.995, 1.0]
distributions:
  deepmind_serves:
    n_states: 2704
    mean_radps: [2.68, -0.76, -3.45]
    std_radps: [17.18, 18.08, 17.4]
    quantiles_radps:
      x: [-81.43, -51.772, -43.944, -33.028, -25.098, -16.526, -12.004, -9.014, -6.649, -4.933, -3.253, -1.512, -0.235, 0.98, 2.703, 5.113, 7.73,
        10.06, 13.097, 16.998, 20.765, 25.244, 31.192, 36.07, 42.485, 48.093, 69.429]
      y: [-96.6, -69.955, -57.534, -38.035, -29.242, -20.581, -15.5, -11.988, -9.617, -7.379, -5.194, -3.217, -1.602, -0.097, 1.166, 2.697, 4.562,
        6.216, 8.054, 10.232, 13.815, 18.828, 26.667, 37.188, 48.044, 56.51, 98.295]
      z: [-59.152, -51.667, -48.645, -41.106, -33.294, -24.289, -19.959, -16.469, -13.568, -10.71, -8.562, -6.67, -5.026, -3.104, -1.417, 0.505,
        2.38, 3.979, 5.621, 8.054, 11.993, 17.666, 26.698, 33.988, 41.249, 46.372, 58.186]
    normal_score_correlation:
    - [1.0, 0.1019, -0.1092]
    - [0.1019, 1.0, 0.3668]
    - [-0.1092, 0.3668, 1.0]
  deepmind_rallies:
    n_states: 11999
    mean_radps: [35.9, 3.08, -1.4]
    std_radps: [37.66, 28.04, 26.06]
    quantiles_radps:
      x: [-250.279, -59.857, -50.223, -41.473, -32.537, -17.022, -3.872, 3.547, 11.079, 18.645, 25.24, 31.064, 36.35, 41.34, 45.976, 50.131, 54.244,
        58.25, 62.095, 66.404, 71.482, 77.525, 88.514, 98.53, 112.92, 124.39, 288.251]
      y: [-199.468, -94.073, -73.266, -49.012, -35.29, -23.763, -18.126, -13.76, -10.121, -7.041, -4.461, -1.869, 0.201, 2.24, 4.735, 7.128, 9.55,
        12.272, 15.44, 19.198, 23.82, 30.378, 43.034, 59.021, 89.709, 122.918, 257.787]
      z: [-277.152, -92.35, -70.893, -49.568, -39.898, -29.309, -22.378, -17.212, -13.48, -10.21, -7.359, -4.829, -2.65, -0.693, 1.023, 3.15,
        5.36, 7.755, 10.448, 13.939, 18.427, 24.471, 35.814, 47.703, 67.897, 87.81, 282.494]
    normal_score_correlation:
    - [1.0, 0.0406, -0.0667]
    - [0.0406, 1.0, 0.4552]
    - [-0.0667, 0.4552, 1.0]
