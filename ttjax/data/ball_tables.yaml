# Throw distributions of the i-S2R rally task, as data (seed 000).
# Table 1 (C.3): ball models M0, M1, M2 of five players. Its garbled player headers read, left
# to right, as players 3, 5, 2, 4, 1 (REFERENCE.md, "Ball tables"); column index below = the
# column of Table 1 counting from 1 after the row label. Table 9 (K.1): hand-designed large,
# medium, narrow and the S2R-Oracle distribution. Velocities are speeds toward the robot end
# given positive for y (the world-frame vel_y is their negative); x velocity ranges over
# [-max, +max]; starts at y > 0, landings on the robot half (y < 0); all in m and m/s.
# Rows are the tables' rows in order.
rows: [min_z_velocity_mps, max_z_velocity_mps, max_x_velocity_mps, min_y_velocity_mps, max_y_velocity_mps, x_start_min_m, x_start_max_m, y_start_min_m, y_start_max_m, z_start_min_m, z_start_max_m, x_land_min_m, x_land_max_m, y_land_min_m, y_land_max_m]
distributions:
  player3_M0:  # Table 1, column 1
    {min_z_velocity_mps: 1.25, max_z_velocity_mps: 2.71, max_x_velocity_mps: 1.70, min_y_velocity_mps: 4.12, max_y_velocity_mps: 6.31, x_start_min_m: -0.19, x_start_max_m: 0.19, y_start_min_m: 1.05, y_start_max_m: 2.51, z_start_min_m: 0.07, z_start_max_m: 0.62, x_land_min_m: -0.01, x_land_max_m: 0.67, y_land_min_m: -1.35, y_land_max_m: -0.2}
  player3_M1:  # Table 1, column 2
    {min_z_velocity_mps: -1.47, max_z_velocity_mps: 2.95, max_x_velocity_mps: 3.05, min_y_velocity_mps: 2.17, max_y_velocity_mps: 6.63, x_start_min_m: -0.79, x_start_max_m: 0.63, y_start_min_m: 0.04, y_start_max_m: 1.87, z_start_min_m: 0.19, z_start_max_m: 0.83, x_land_min_m: -0.62, x_land_max_m: 0.74, y_land_min_m: -1.37, y_land_max_m: -0.15}
  player3_M2:  # Table 1, column 3
    {min_z_velocity_mps: -1.56, max_z_velocity_mps: 2.95, max_x_velocity_mps: 3.05, min_y_velocity_mps: 2.17, max_y_velocity_mps: 6.63, x_start_min_m: -0.83, x_start_max_m: 0.70, y_start_min_m: 0.04, y_start_max_m: 1.92, z_start_min_m: 0.19, z_start_max_m: 0.83, x_land_min_m: -0.71, x_land_max_m: 0.74, y_land_min_m: -1.37, y_land_max_m: -0.15}
  player5_M0:  # Table 1, column 4
    {min_z_velocity_mps: 0.88, max_z_velocity_mps: 2.84, max_x_velocity_mps: 1.41, min_y_velocity_mps: 3.97, max_y_velocity_mps: 6.38, x_start_min_m: 0.02, x_start_max_m: 0.73, y_start_min_m: 0.85, y_start_max_m: 1.68, z_start_min_m: 0.15, z_start_max_m: 0.45, x_land_min_m: -0.08, x_land_max_m: 0.76, y_land_min_m: -1.34, y_land_max_m: -0.23}
  player5_M1:  # Table 1, column 5
    {min_z_velocity_mps: -1.14, max_z_velocity_mps: 2.84, max_x_velocity_mps: 2.81, min_y_velocity_mps: 3.52, max_y_velocity_mps: 8.05, x_start_min_m: -0.86, x_start_max_m: 0.65, y_start_min_m: 0.37, y_start_max_m: 1.89, z_start_min_m: 0.08, z_start_max_m: 0.59, x_land_min_m: -0.52, x_land_max_m: 0.76, y_land_min_m: -1.36, y_land_max_m: -0.15}
  player5_M2:  # Table 1, column 6
    {min_z_velocity_mps: -1.27, max_z_velocity_mps: 3.07, max_x_velocity_mps: 2.89, min_y_velocity_mps: 2.74, max_y_velocity_mps: 8.82, x_start_min_m: -0.87, x_start_max_m: 0.67, y_start_min_m: 0.08, y_start_max_m: 1.95, z_start_min_m: 0.01, z_start_max_m: 0.63, x_land_min_m: -0.68, x_land_max_m: 0.76, y_land_min_m: -1.37, y_land_max_m: -0.15}
  player2_M0:  # Table 1, column 7
    {min_z_velocity_mps: 0.64, max_z_velocity_mps: 2.49, max_x_velocity_mps: 0.79, min_y_velocity_mps: 2.95, max_y_velocity_mps: 6.03, x_start_min_m: 0.10, x_start_max_m: 0.61, y_start_min_m: 0.61, y_start_max_m: 1.35, z_start_min_m: 0.18, z_start_max_m: 0.52, x_land_min_m: -0.08, x_land_max_m: 0.76, y_land_min_m: -1.33, y_land_max_m: -0.22}
  player2_M1:  # Table 1, column 8
    {min_z_velocity_mps: -1.23, max_z_velocity_mps: 2.79, max_x_velocity_mps: 2.59, min_y_velocity_mps: 2.19, max_y_velocity_mps: 7.11, x_start_min_m: -0.93, x_start_max_m: 0.79, y_start_min_m: 0.05, y_start_max_m: 1.83, z_start_min_m: -0.15, z_start_max_m: 1.10, x_land_min_m: -0.67, x_land_max_m: 0.76, y_land_min_m: -1.37, y_land_max_m: -0.18}
  player2_M2:  # Table 1, column 9
    {min_z_velocity_mps: -1.39, max_z_velocity_mps: 2.79, max_x_velocity_mps: 2.78, min_y_velocity_mps: 2.19, max_y_velocity_mps: 7.11, x_start_min_m: -0.93, x_start_max_m: 0.81, y_start_min_m: 0.04, y_start_max_m: 1.92, z_start_min_m: -0.29, z_start_max_m: 1.11, x_land_min_m: -0.74, x_land_max_m: 0.76, y_land_min_m: -1.37, y_land_max_m: -0.16}
  player4_M0:  # Table 1, column 10
    {min_z_velocity_mps: 0.04, max_z_velocity_mps: 2.25, max_x_velocity_mps: 1.50, min_y_velocity_mps: 4.44, max_y_velocity_mps: 7.33, x_start_min_m: -0.09, x_start_max_m: 0.68, y_start_min_m: 1.01, y_start_max_m: 1.88, z_start_min_m: 0.15, z_start_max_m: 0.72, x_land_min_m: -0.02, x_land_max_m: 0.75, y_land_min_m: -1.37, y_land_max_m: -0.27}
  player4_M1:  # Table 1, column 11
    {min_z_velocity_mps: -1.31, max_z_velocity_mps: 2.73, max_x_velocity_mps: 3.40, min_y_velocity_mps: 3.33, max_y_velocity_mps: 7.33, x_start_min_m: -0.8, x_start_max_m: 0.78, y_start_min_m: 0.21, y_start_max_m: 1.58, z_start_min_m: 0.24, z_start_max_m: 0.72, x_land_min_m: -0.19, x_land_max_m: 0.75, y_land_min_m: -1.37, y_land_max_m: -0.21}
  player4_M2:  # Table 1, column 12
    {min_z_velocity_mps: -1.72, max_z_velocity_mps: 2.73, max_x_velocity_mps: 3.45, min_y_velocity_mps: 2.96, max_y_velocity_mps: 7.36, x_start_min_m: -0.83, x_start_max_m: 0.83, y_start_min_m: 0.04, y_start_max_m: 1.58, z_start_min_m: 0.19, z_start_max_m: 0.76, x_land_min_m: -0.63, x_land_max_m: 0.76, y_land_min_m: -1.37, y_land_max_m: -0.15}
  player1_M0:  # Table 1, column 13
    {min_z_velocity_mps: 0.52, max_z_velocity_mps: 2.59, max_x_velocity_mps: 0.68, min_y_velocity_mps: 4.20, max_y_velocity_mps: 6.34, x_start_min_m: 0.25, x_start_max_m: 0.42, y_start_min_m: 1.08, y_start_max_m: 1.44, z_start_min_m: 0.33, z_start_max_m: 0.58, x_land_min_m: 0.07, x_land_max_m: 0.58, y_land_min_m: -1.31, y_land_max_m: -0.30}
  player1_M1:  # Table 1, column 14
    {min_z_velocity_mps: -0.70, max_z_velocity_mps: 2.75, max_x_velocity_mps: 2.30, min_y_velocity_mps: 2.73, max_y_velocity_mps: 6.94, x_start_min_m: -0.64, x_start_max_m: 0.55, y_start_min_m: 0.17, y_start_max_m: 1.81, z_start_min_m: 0.26, z_start_max_m: 0.76, x_land_min_m: -0.66, x_land_max_m: 0.73, y_land_min_m: -1.37, y_land_max_m: -0.16}
  player1_M2:  # Table 1, column 15
    {min_z_velocity_mps: -0.87, max_z_velocity_mps: 2.75, max_x_velocity_mps: 2.68, min_y_velocity_mps: 2.70, max_y_velocity_mps: 6.94, x_start_min_m: -0.80, x_start_max_m: 0.64, y_start_min_m: 0.17, y_start_max_m: 1.82, z_start_min_m: 0.26, z_start_max_m: 0.79, x_land_min_m: -0.666, x_land_max_m: 0.73, y_land_min_m: -1.37, y_land_max_m: -0.16}
  large:  # Table 9, column 1
    {min_z_velocity_mps: -10, max_z_velocity_mps: 10, max_x_velocity_mps: 10, min_y_velocity_mps: 2, max_y_velocity_mps: 35, x_start_min_m: -0.76, x_start_max_m: 0.76, y_start_min_m: 0.1, y_start_max_m: 2.0, z_start_min_m: -0.4, z_start_max_m: 1.2, x_land_min_m: -0.76, x_land_max_m: 0.76, y_land_min_m: -1.37, y_land_max_m: -0.1}
  medium:  # Table 9, column 2
    {min_z_velocity_mps: -0.1, max_z_velocity_mps: 2, max_x_velocity_mps: 1.5, min_y_velocity_mps: 3.5, max_y_velocity_mps: 8.5, x_start_min_m: -0.75, x_start_max_m: 0.4, y_start_min_m: 1.2, y_start_max_m: 1.37, z_start_min_m: 0.15, z_start_max_m: 0.6, x_land_min_m: -0.2, x_land_max_m: 0.7, y_land_min_m: -1.3, y_land_max_m: -0.5}
  narrow:  # Table 9, column 3
    {min_z_velocity_mps: -1.2, max_z_velocity_mps: 1.5, max_x_velocity_mps: 0.9, min_y_velocity_mps: 5.0, max_y_velocity_mps: 9.4, x_start_min_m: 0.15, x_start_max_m: 0.55, y_start_min_m: 1.01, y_start_max_m: 1.57, z_start_min_m: 0.25, z_start_max_m: 0.64, x_land_min_m: 0.18, x_land_max_m: 0.62, y_land_min_m: -1.26, y_land_max_m: -0.33}
  s2r_oracle:  # Table 9, column 4
    {min_z_velocity_mps: -1.72, max_z_velocity_mps: 2.72, max_x_velocity_mps: 3.45, min_y_velocity_mps: 2.96, max_y_velocity_mps: 7.35, x_start_min_m: -0.82, x_start_max_m: 0.82, y_start_min_m: 0.03, y_start_max_m: 1.58, z_start_min_m: 0.19, z_start_max_m: 0.75, x_land_min_m: -0.62, x_land_max_m: 0.75, y_land_min_m: -1.36, y_land_max_m: -0.15}
# Mixtures (seed 000 Fig. 13): D_i = D_0 + dD_1 + ... + dD_i, the union of the rounds' throws
# with equal weight per round, i.e. a mixture over the per-round distributions.
mixtures:
  player3_D1: [player3_M0, player3_M1]
  player3_D2: [player3_M0, player3_M1, player3_M2]
  player5_D1: [player5_M0, player5_M1]
  player5_D2: [player5_M0, player5_M1, player5_M2]
  player2_D1: [player2_M0, player2_M1]
  player2_D2: [player2_M0, player2_M1, player2_M2]
  player4_D1: [player4_M0, player4_M1]
  player4_D2: [player4_M0, player4_M1, player4_M2]
  player1_D1: [player1_M0, player1_M1]
  player1_D2: [player1_M0, player1_M1, player1_M2]
# Spin (issue 33). The seed's tables give none. Which distribution of ttjax/data/spin_tables.yaml the
# throws of each distribution or mixture above carry when spin is turned on (ttjax.samplers.player_spin;
# the rally env's `throw_spin: player`, the cell). The spin is drawn from DeepMind's recorded ball states
# (rally balls coming to the robot), not measured from these players: nothing better exists for them.
# A name here (e.g. `player3_M0: deepmind_serves`) overrides the default; 'none' is no spin.
spin:
  default: deepmind_rallies
