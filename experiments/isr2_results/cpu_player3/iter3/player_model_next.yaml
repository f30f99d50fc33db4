# Player model estimated from recorded data by ttjax.human_models (seed 000 Table 1
# form; velocities toward the robot positive for y, |vx| <= max, m and m/s).
rows: [min_z_velocity_mps, max_z_velocity_mps, max_x_velocity_mps, min_y_velocity_mps, max_y_velocity_mps, x_start_min_m, x_start_max_m, y_start_min_m, y_start_max_m, z_start_min_m, z_start_max_m, x_land_min_m,
  x_land_max_m, y_land_min_m, y_land_max_m]
components:
- {min_z_velocity_mps: 1.25, max_z_velocity_mps: 2.71, max_x_velocity_mps: 1.7, min_y_velocity_mps: 4.12, max_y_velocity_mps: 6.31, x_start_min_m: -0.19, x_start_max_m: 0.19, y_start_min_m: 1.05, y_start_max_m: 2.51,
  z_start_min_m: 0.07, z_start_max_m: 0.62, x_land_min_m: -0.01, x_land_max_m: 0.67, y_land_min_m: -1.35, y_land_max_m: -0.2}
- {min_z_velocity_mps: 0.8701, max_z_velocity_mps: 2.2772, max_x_velocity_mps: 1.2304, min_y_velocity_mps: 3.196, max_y_velocity_mps: 4.8505, x_start_min_m: -0.2295, x_start_max_m: 0.0478, y_start_min_m: 0.4102,
  y_start_max_m: 1.4304, z_start_min_m: 0.1969, z_start_max_m: 0.747, x_land_min_m: -0.3597, x_land_max_m: 0.5261, y_land_min_m: -1.1756, y_land_max_m: -0.562}
- {min_z_velocity_mps: -0.3679, max_z_velocity_mps: 2.6228, max_x_velocity_mps: 2.1411, min_y_velocity_mps: 2.7752, max_y_velocity_mps: 6.194, x_start_min_m: -0.7223, x_start_max_m: 0.1519, y_start_min_m: 0.9752,
  y_start_max_m: 1.5855, z_start_min_m: 0.3565, z_start_max_m: 0.7543, x_land_min_m: -0.5239, x_land_max_m: 0.5458, y_land_min_m: -1.3387, y_land_max_m: -0.4843}
- {min_z_velocity_mps: -0.933, max_z_velocity_mps: 2.7585, max_x_velocity_mps: 2.0136, min_y_velocity_mps: 3.6273, max_y_velocity_mps: 5.7111, x_start_min_m: -0.4459, x_start_max_m: 0.6572, y_start_min_m: 0.4752,
  y_start_max_m: 1.6147, z_start_min_m: 0.2681, z_start_max_m: 0.778, x_land_min_m: -0.4939, x_land_max_m: 0.0974, y_land_min_m: -1.3299, y_land_max_m: -0.3894}
distributions:
  player3_M0: {min_z_velocity_mps: 1.25, max_z_velocity_mps: 2.71, max_x_velocity_mps: 1.7, min_y_velocity_mps: 4.12, max_y_velocity_mps: 6.31, x_start_min_m: -0.19, x_start_max_m: 0.19, y_start_min_m: 1.05,
    y_start_max_m: 2.51, z_start_min_m: 0.07, z_start_max_m: 0.62, x_land_min_m: -0.01, x_land_max_m: 0.67, y_land_min_m: -1.35, y_land_max_m: -0.2}
  player3_M1: {min_z_velocity_mps: 0.8701, max_z_velocity_mps: 2.2772, max_x_velocity_mps: 1.2304, min_y_velocity_mps: 3.196, max_y_velocity_mps: 4.8505, x_start_min_m: -0.2295, x_start_max_m: 0.0478, y_start_min_m: 0.4102,
    y_start_max_m: 1.4304, z_start_min_m: 0.1969, z_start_max_m: 0.747, x_land_min_m: -0.3597, x_land_max_m: 0.5261, y_land_min_m: -1.1756, y_land_max_m: -0.562}
  player3_M2: {min_z_velocity_mps: -0.3679, max_z_velocity_mps: 2.6228, max_x_velocity_mps: 2.1411, min_y_velocity_mps: 2.7752, max_y_velocity_mps: 6.194, x_start_min_m: -0.7223, x_start_max_m: 0.1519,
    y_start_min_m: 0.9752, y_start_max_m: 1.5855, z_start_min_m: 0.3565, z_start_max_m: 0.7543, x_land_min_m: -0.5239, x_land_max_m: 0.5458, y_land_min_m: -1.3387, y_land_max_m: -0.4843}
  player3_M3: {min_z_velocity_mps: -0.933, max_z_velocity_mps: 2.7585, max_x_velocity_mps: 2.0136, min_y_velocity_mps: 3.6273, max_y_velocity_mps: 5.7111, x_start_min_m: -0.4459, x_start_max_m: 0.6572,
    y_start_min_m: 0.4752, y_start_max_m: 1.6147, z_start_min_m: 0.2681, z_start_max_m: 0.778, x_land_min_m: -0.4939, x_land_max_m: 0.0974, y_land_min_m: -1.3299, y_land_max_m: -0.3894}
mixtures:
  player3_D1: [player3_M0, player3_M1]
  player3_D2: [player3_M0, player3_M1, player3_M2]
  player3_D3: [player3_M0, player3_M1, player3_M2, player3_M3]
provenance: ['D_3: D_2 + dD_3 from 4 balls seen on the reality']
