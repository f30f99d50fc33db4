# The default cell (experiments/cells/default.yaml) with another seed: the hidden robot values drawn again
# from the same stated ranges (experiments/cells/README.md), everything else the same. A second cell to check
# that the robot identification's rule, chosen on the default cell, carries over (issue 34). Read only by
# ttjax.cell, never by training.
seed: 1                 # draws the hidden robot values below that are not written out
policy_hz: 75.0         # seed 000 D.2
episode_steps: 200      # seed 000 Table 3
reward_weights: real    # seed 000 Table 5 "real" column

robot:
  dt_s: 0.0013333333333333333   # 10 mjx.steps per 75 Hz policy step; the 4 ms joint log is every 3rd
  # ranges: (the stated ranges; defaults in ttjax/cell/config.py HiddenRanges, README table)
  # hidden:  (write any of kp_scale, kv_scale, damping_frac_kv, frictionloss, delay_ms, qd_limit_frac,
  #           qdd_limit_frac (8 values, JOINT_NAMES order) or latency_offset_ms (5, Table 4 order) to fix
  #           them; the rest are drawn with `seed`)

ball:
  model: mjx            # ttjax.cell.ball_mjx: contacts by MuJoCo; analytic: ttjax.ball with analytic_model
  analytic_model: gao   # seed 001's model: spin, Magnus; not the training default (isr)
  mjx: {}               # MjxBallParams fields (model: mjx)

throws:
  distribution: s2r_oracle   # seed 000 Table 9
  solve_model: gao           # the player aims with a spinning ball's flight
  spin: player               # ball_tables.yaml spin: of the distribution (DeepMind w_vel; ttjax.samplers)
  candidates: 16

sensing:
  latency: true
  obs_noise_ball_m: 0.002    # the vision system's ~2 mm (same as the ball recorder)
  obs_noise_joint: 0.0005    # encoder + EGM quantisation (chosen)

recorder:
  camera_hz: 125.0           # seed 000 D.1: ball tracked at 125 Hz
  camera_noise_m: 0.002
  false_detection_rate: 0.01
  dropout_rate: 0.03
  view_lo_m: [-1.6, -2.6, 0.0]
  view_hi_m: [1.6, 2.6, 1.8]
  joint_log_dt_s: 0.004      # EGM ~250 Hz (seed 000 D.1: ~248 Hz)
  joint_noise: 0.0
