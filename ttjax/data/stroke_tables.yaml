# Seed 001 (Gao, Tebbe, Zell: optimal stroke learning with a 3-D Q-value, TD3 backbone).
# Every number the stroke task and its learners take from the paper lives here, cited by
# table/equation and row. Frames: values are in the SEED's robot frame (x along the table
# toward the opponent, y across, z up); envs/stroke.py converts them at the env's edge
# (see `seed_frame` below). Lengths in m, speeds in m/s, spins in rad/s, angles in deg.

table1_collision:            # seed 001 Table 1 (ODE parameters, tuned for Gazebo)
  table:  {restitution: 0.97, friction: 0.05, mu2: 0.025, slip: 0.01}
  racket: {restitution: 0.9,  friction: 1.0,  mu2: 0.025, slip: 0.01}

table2_state_ranges:         # seed 001 Table 2: ball state at the hitting time, [lo, hi]
  training:
    target_x_m: [2.55, 2.55]
    target_y_m: [0.0, 0.0]
    pos_x_m: [0.675, 0.675]  # virtual hitting plane (Sec. 4.1)
    pos_y_m: [-0.60, 0.63]
    pos_z_m: [-0.01, 0.34]
    vel_x_mps: [-6.00, -1.35]
    vel_y_mps: [-1.95, 2.16]
    vel_z_mps: [-3.47, 3.15]
    spin_x_radps: [-127.67, 110.88]
    spin_y_radps: [-299.99, 299.81]
    spin_z_radps: [-193.81, 189.65]
    episodes: 10000
  evaluation:
    target_x_m: [2.55, 2.55]
    target_y_m: [0.0, 0.0]
    pos_x_m: [0.675, 0.675]
    pos_y_m: [-0.68, 0.68]
    pos_z_m: [-0.01, 0.34]
    vel_x_mps: [-5.94, -2.52]
    vel_y_mps: [-1.29, 2.02]
    vel_z_mps: [-3.40, 2.60]
    spin_x_radps: [-95.08, 111.53]
    spin_y_radps: [-299.62, 299.73]
    spin_z_radps: [-189.05, 189.47]
    episodes: 1000

action_ranges:               # seed 001 Sec. 4.1, text below Table 2
  racket_speed_mps: [0.0, 2.0]   # v_x^r along the seed's x axis (the hitting direction)
  beta_deg: [-50.0, 50.0]        # racket angle about the seed's y axis
  gamma_deg: [-50.0, 50.0]       # racket angle about the seed's z axis

reward:                      # seed 001 Eq. 11-14, 17-20
  net_clear_height_m: 0.173  # Eq. 13: "the measured actual height of the net"
  scalar_k: 0.5              # Eq. 20: k of the 1-D reward of the scalar baselines

table3_hyperparameters:      # seed 001 Table 3 (+ Sec. 4.1 text for noise, buffer)
  training:
    batch_size: 512
    epochs: 100
    episodes_per_epoch: 100
    learning_rate: 1.0e-4
  retraining:
    batch_size: 50
    epochs: 20               # Sec. 4.3: "retrained with 20 epochs"
    episodes_per_epoch: 20
    learning_rate: 5.0e-5
  optimizer: adam
  layers: [256, 256, 3]
  activation: relu
  output_activation: {actor: tanh, critic: linear}
  action_noise_std: 0.1      # Sec. 4.1: N(0, 0.1) of Eq. 10
  replay_buffer_size: 5000   # Sec. 4.1
  evaluation_episodes: 1000  # Sec. 4.1: "1000 episodes were run for evaluation after each epoch"

sensing:                     # seed 001 Sec. 3.1.2 / 4.1
  camera_rate_hz: 150        # Sec. 3.1.2: stereo cameras at 150 Hz

table4_reference:            # seed 001 Table 4: evaluation on the 1000 balls (cm, cm, fraction)
  - {algo: TRPO,                    eps_d_cm: 47.0, eps_h_cm: 31.0, success_rate: 0.848}
  - {algo: PPO,                     eps_d_cm: 44.2, eps_h_cm: 30.8, success_rate: 0.871}
  - {algo: SAC,                     eps_d_cm: 43.5, eps_h_cm: 29.0, success_rate: 0.892}
  - {algo: DDPG,                    eps_d_cm: 25.6, eps_h_cm: 22.1, success_rate: 0.956}
  - {algo: DDPG+argmax,             eps_d_cm: 23.0, eps_h_cm: 22.3, success_rate: 0.974}
  - {algo: DDPG+argmax+3D Q-value,  eps_d_cm: 21.3, eps_h_cm: 21.7, success_rate: 0.979}
  - {algo: TD3,                     eps_d_cm: 25.2, eps_h_cm: 22.3, success_rate: 0.972}
  - {algo: TD3+argmax,              eps_d_cm: 22.2, eps_h_cm: 21.2, success_rate: 0.977}
  - {algo: TD3+argmax+3D Q-value,   eps_d_cm: 20.3, eps_h_cm: 21.2, success_rate: 0.985}

# ---- Choices the seed does not fix (each says why) ----
seed_frame:
  # Seed x (toward the opponent) = world +y, seed y = world -x, seed z = world z (a proper
  # rotation, 90 deg about z). Table 2 has balls at p_z = -0.01 m, below the surface, and the
  # racket's home (0.5, 0, 0) sits at z = 0 (Sec. 4.1): so the seed's z = 0 is the table
  # surface and the hitting plane x = 0.675 m lies BEHIND the robot's end line (a robot
  # standing behind the table hits balls that passed its end). How far behind is not given:
  # 10 cm (end line at seed x = 0.775). The target x = 2.55 m is then 0.405 m past the net.
  end_line_seed_x_m: 0.775
  z_offset_m: 0.0
alpha_weight_k_rad: 0.5236   # Eq. 16's k is not given: 30 deg at the side line
observation_noise:
  position_std_m: 0.005      # Sec. 4.1 applies Gaussian noise to positions, size not given
  spin_std_radps: 0.0        # the seed perturbs positions only
  frames: 10                 # observed frames before the hitting plane (67 ms at 150 Hz)
retraining_racket:           # Sec. 4.3 changes kappa_R^r and mu^r but gives no values: an
  restitution: 0.75          # inverted-rubber racket (REFERENCE.md: measured 0.69-0.77)
  friction: 0.5              # and half the Table 1 friction
incoming_launch:             # not in the seed: where the opponent's balls start (seed frame), see
  # envs/stroke_serve.py. Seed 001's balls were real serves and Table 2 gives only the ranges
  # of their hitting states, so balls are launched from around the opponent's end line
  # (seed x = 3.515 m), flown with ttjax.ball, and kept if they bounce once on the robot's half
  # and cross the hitting plane inside the Table 2 column. Ranges wide enough to cover Table 2.
  pos_x_m: [3.2, 3.9]
  pos_y_m: [-0.8, 0.8]
  pos_z_m: [0.10, 0.50]
  bounce_x_m: [0.80, 1.60]    # aimed bounce on the robot's half (end line 0.775, net 2.145)
  bounce_y_m: [-0.60, 0.60]
  flight_time_s: [0.25, 0.65] # launch to aimed bounce
  spin_x_radps: [-150.0, 150.0]
  spin_y_radps: [-350.0, 350.0]
  spin_z_radps: [-220.0, 220.0]
