# Player model estimated from recorded data by ttjax.human_models (seed 000 Table 1
# form; velocities toward the robot positive for y, |vx| <= max, m and m/s).
rows: [min_z_velocity_mps, max_z_velocity_mps, max_x_velocity_mps, min_y_velocity_mps, max_y_velocity_mps, x_start_min_m, x_start_max_m, y_start_min_m, y_start_max_m, z_start_min_m, z_start_max_m, x_land_min_m,
  x_land_max_m, y_land_min_m, y_land_max_m]
components:
- {min_z_velocity_mps: 1.25, max_z_velocity_mps: 2.71, max_x_velocity_mps: 1.7, min_y_velocity_mps: 4.12, max_y_velocity_mps: 6.31, x_start_min_m: -0.19, x_start_max_m: 0.19, y_start_min_m: 1.05, y_start_max_m: 2.51,
  z_start_min_m: 0.07, z_start_max_m: 0.62, x_land_min_m: -0.01, x_land_max_m: 0.67, y_land_min_m: -1.35, y_land_max_m: -0.2}
- {min_z_velocity_mps: -1.3796, max_z_velocity_mps: 2.8949, max_x_velocity_mps: 2.8563, min_y_velocity_mps: 2.2804, max_y_velocity_mps: 6.5642, x_start_min_m: -0.7712, x_start_max_m: 0.609, y_start_min_m: 0.0628,
  y_start_max_m: 1.8373, z_start_min_m: 0.1962, z_start_max_m: 0.8241, x_land_min_m: -0.5963, x_land_max_m: 0.7141, y_land_min_m: -1.3469, y_land_max_m: -0.1993}
distributions:
  player3_M0: {min_z_velocity_mps: 1.25, max_z_velocity_mps: 2.71, max_x_velocity_mps: 1.7, min_y_velocity_mps: 4.12, max_y_velocity_mps: 6.31, x_start_min_m: -0.19, x_start_max_m: 0.19, y_start_min_m: 1.05,
    y_start_max_m: 2.51, z_start_min_m: 0.07, z_start_max_m: 0.62, x_land_min_m: -0.01, x_land_max_m: 0.67, y_land_min_m: -1.35, y_land_max_m: -0.2}
  player3_M1: {min_z_velocity_mps: -1.3796, max_z_velocity_mps: 2.8949, max_x_velocity_mps: 2.8563, min_y_velocity_mps: 2.2804, max_y_velocity_mps: 6.5642, x_start_min_m: -0.7712, x_start_max_m: 0.609,
    y_start_min_m: 0.0628, y_start_max_m: 1.8373, z_start_min_m: 0.1962, z_start_max_m: 0.8241, x_land_min_m: -0.5963, x_land_max_m: 0.7141, y_land_min_m: -1.3469, y_land_max_m: -0.1993}
mixtures:
  player3_D1: [player3_M0, player3_M1]
provenance: ['D_1: D_0 + dD_1 from 1800 balls seen on the reality']
