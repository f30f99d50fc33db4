# Player model estimated from recorded data by ttjax.human_models (seed 000 Table 1
# form; velocities toward the robot positive for y, |vx| <= max, m and m/s).
rows: [min_z_velocity_mps, max_z_velocity_mps, max_x_velocity_mps, min_y_velocity_mps, max_y_velocity_mps, x_start_min_m, x_start_max_m, y_start_min_m, y_start_max_m, z_start_min_m, z_start_max_m, x_land_min_m,
  x_land_max_m, y_land_min_m, y_land_max_m]
components:
- {min_z_velocity_mps: 1.25, max_z_velocity_mps: 2.71, max_x_velocity_mps: 1.7, min_y_velocity_mps: 4.12, max_y_velocity_mps: 6.31, x_start_min_m: -0.19, x_start_max_m: 0.19, y_start_min_m: 1.05, y_start_max_m: 2.51,
  z_start_min_m: 0.07, z_start_max_m: 0.62, x_land_min_m: -0.01, x_land_max_m: 0.67, y_land_min_m: -1.35, y_land_max_m: -0.2}
- {min_z_velocity_mps: -1.3796, max_z_velocity_mps: 2.8949, max_x_velocity_mps: 2.8563, min_y_velocity_mps: 2.2804, max_y_velocity_mps: 6.5642, x_start_min_m: -0.7712, x_start_max_m: 0.609, y_start_min_m: 0.0628,
  y_start_max_m: 1.8373, z_start_min_m: 0.1962, z_start_max_m: 0.8241, x_land_min_m: -0.5963, x_land_max_m: 0.7141, y_land_min_m: -1.3469, y_land_max_m: -0.1993}
- {min_z_velocity_mps: -1.3952, max_z_velocity_mps: 2.8908, max_x_velocity_mps: 2.864, min_y_velocity_mps: 2.255, max_y_velocity_mps: 6.5971, x_start_min_m: -0.8097, x_start_max_m: 0.684, y_start_min_m: 0.0647,
  y_start_max_m: 1.8982, z_start_min_m: 0.198, z_start_max_m: 0.8245, x_land_min_m: -0.6763, x_land_max_m: 0.7075, y_land_min_m: -1.3505, y_land_max_m: -0.1994}
- {min_z_velocity_mps: -1.3777, max_z_velocity_mps: 2.8738, max_x_velocity_mps: 2.8286, min_y_velocity_mps: 2.2501, max_y_velocity_mps: 6.5788, x_start_min_m: -0.8083, x_start_max_m: 0.6831, y_start_min_m: 0.0694,
  y_start_max_m: 1.8929, z_start_min_m: 0.196, z_start_max_m: 0.8219, x_land_min_m: -0.685, x_land_max_m: 0.7133, y_land_min_m: -1.3502, y_land_max_m: -0.194}
distributions:
  player3_M0: {min_z_velocity_mps: 1.25, max_z_velocity_mps: 2.71, max_x_velocity_mps: 1.7, min_y_velocity_mps: 4.12, max_y_velocity_mps: 6.31, x_start_min_m: -0.19, x_start_max_m: 0.19, y_start_min_m: 1.05,
    y_start_max_m: 2.51, z_start_min_m: 0.07, z_start_max_m: 0.62, x_land_min_m: -0.01, x_land_max_m: 0.67, y_land_min_m: -1.35, y_land_max_m: -0.2}
  player3_M1: {min_z_velocity_mps: -1.3796, max_z_velocity_mps: 2.8949, max_x_velocity_mps: 2.8563, min_y_velocity_mps: 2.2804, max_y_velocity_mps: 6.5642, x_start_min_m: -0.7712, x_start_max_m: 0.609,
    y_start_min_m: 0.0628, y_start_max_m: 1.8373, z_start_min_m: 0.1962, z_start_max_m: 0.8241, x_land_min_m: -0.5963, x_land_max_m: 0.7141, y_land_min_m: -1.3469, y_land_max_m: -0.1993}
  player3_M2: {min_z_velocity_mps: -1.3952, max_z_velocity_mps: 2.8908, max_x_velocity_mps: 2.864, min_y_velocity_mps: 2.255, max_y_velocity_mps: 6.5971, x_start_min_m: -0.8097, x_start_max_m: 0.684, y_start_min_m: 0.0647,
    y_start_max_m: 1.8982, z_start_min_m: 0.198, z_start_max_m: 0.8245, x_land_min_m: -0.6763, x_land_max_m: 0.7075, y_land_min_m: -1.3505, y_land_max_m: -0.1994}
  player3_M3: {min_z_velocity_mps: -1.3777, max_z_velocity_mps: 2.8738, max_x_velocity_mps: 2.8286, min_y_velocity_mps: 2.2501, max_y_velocity_mps: 6.5788, x_start_min_m: -0.8083, x_start_max_m: 0.6831,
    y_start_min_m: 0.0694, y_start_max_m: 1.8929, z_start_min_m: 0.196, z_start_max_m: 0.8219, x_land_min_m: -0.685, x_land_max_m: 0.7133, y_land_min_m: -1.3502, y_land_max_m: -0.194}
mixtures:
  player3_D1: [player3_M0, player3_M1]
  player3_D2: [player3_M0, player3_M1, player3_M2]
  player3_D3: [player3_M0, player3_M1, player3_M2, player3_M3]
provenance: ['D_3: D_2 + dD_3 from 2100 balls seen on the reality']
