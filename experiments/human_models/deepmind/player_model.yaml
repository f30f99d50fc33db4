# Player model estimated from recorded data by ttjax.human_models (seed 000 Table 1
# form; velocities toward the robot positive for y, |vx| <= max, m and m/s).
rows: [min_z_velocity_mps, max_z_velocity_mps, max_x_velocity_mps, min_y_velocity_mps, max_y_velocity_mps, x_start_min_m, x_start_max_m, y_start_min_m, y_start_max_m, z_start_min_m, z_start_max_m, x_land_min_m,
  x_land_max_m, y_land_min_m, y_land_max_m]
components:
- {min_z_velocity_mps: -0.3781, max_z_velocity_mps: 2.9398, max_x_velocity_mps: 2.8045, min_y_velocity_mps: 2.6185, max_y_velocity_mps: 8.086, x_start_min_m: -0.7486, x_start_max_m: 0.7434, y_start_min_m: 0.46,
  y_start_max_m: 1.85, z_start_min_m: 0.1902, z_start_max_m: 0.7765, x_land_min_m: -0.6445, x_land_max_m: 0.6589, y_land_min_m: -1.3491, y_land_max_m: -0.2156}
- {min_z_velocity_mps: -2.9563, max_z_velocity_mps: -0.5476, max_x_velocity_mps: 2.7124, min_y_velocity_mps: 3.4663, max_y_velocity_mps: 7.1735, x_start_min_m: -0.6836, x_start_max_m: 0.66, y_start_min_m: 1.1318,
  y_start_max_m: 1.4953, z_start_min_m: 0.1144, z_start_max_m: 0.4139, x_land_min_m: -0.6478, x_land_max_m: 0.6821, y_land_min_m: -1.3464, y_land_max_m: -0.4279}
distributions:
  recorded_M0: {min_z_velocity_mps: -0.3781, max_z_velocity_mps: 2.9398, max_x_velocity_mps: 2.8045, min_y_velocity_mps: 2.6185, max_y_velocity_mps: 8.086, x_start_min_m: -0.7486, x_start_max_m: 0.7434,
    y_start_min_m: 0.46, y_start_max_m: 1.85, z_start_min_m: 0.1902, z_start_max_m: 0.7765, x_land_min_m: -0.6445, x_land_max_m: 0.6589, y_land_min_m: -1.3491, y_land_max_m: -0.2156}
  recorded_M1: {min_z_velocity_mps: -2.9563, max_z_velocity_mps: -0.5476, max_x_velocity_mps: 2.7124, min_y_velocity_mps: 3.4663, max_y_velocity_mps: 7.1735, x_start_min_m: -0.6836, x_start_max_m: 0.66,
    y_start_min_m: 1.1318, y_start_max_m: 1.4953, z_start_min_m: 0.1144, z_start_max_m: 0.4139, x_land_min_m: -0.6478, x_land_max_m: 0.6821, y_land_min_m: -1.3464, y_land_max_m: -0.4279}
mixtures:
  recorded_D1: [recorded_M0, recorded_M1]
provenance: ['round 0: rallies', 'round 1: serves']
