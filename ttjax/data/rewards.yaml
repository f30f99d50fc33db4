# Reward weights of the i-S2R rally task (seed 000, Appendix G.2, Table 5), columns
# "Sim weight" and "Real weight"; ranges from the column "Range" (T = the episode's
# policy steps). Term definitions live beside their code in envs/rewards.py.
source: "seed 000, Table 5 (Rewards used in simulation and the real world)"
terms:
  #                 row  range                    sim   real
  state_transition:   {row: 1,  range: [0, 5],    sim: 1.0, real: 1.0}
  net_clearance:      {row: 2,  range: [0, 1],    sim: 1.0, real: 1.0}
  hit_and_land:       {row: 3,  range: [0, 1],    sim: 0.1, real: 0.1}
  real_fault:         {row: 4,  range: [-2, 0],   sim: 0.0, real: 1.0}
  episodic_jerk:      {row: 5,  range: [0, 1],    sim: 0.3, real: 0.0}
  episodic_accel:     {row: 6,  range: [0, 1],    sim: 0.3, real: 0.0}
  episodic_velocity:  {row: 7,  range: [0, 1],    sim: 0.4, real: 0.0}
  episodic_joint_angle: {row: 8, range: [0, 1],   sim: 1.0, real: 0.0}
  collision:          {row: 9,  range: [-T, 0],   sim: 1.0, real: 0.0}
  paddle_height:      {row: 10, range: [-T, 0],   sim: 0.5, real: 0.0}
  style:              {row: 11, range: [-T, 0],   sim: 1.0, real: 0.0}
# Sparse evaluation reward (seed 000, Appendix C.1): +1 robot hits the ball, +1 more if it
# then lands on the human side, -2 for a fault or a stop (0 for a miss).
sparse_eval:
  hit: 1.0
  land_opponent: 1.0
  fault: -2.0
# Shape parameters of our term definitions (not from the seed: Table 5 names the terms only;
# each is defined in envs/rewards.py and chosen as stated there).
shape:
  landing_target_m: [0.0, 0.685]   # centre of the opponent half (x, y): "a target in the centre of the table"
  landing_bonus_radius_m: 0.685    # bonus 2 at the target, falling linearly to 0 at this distance
  net_target_height_m: 0.15        # above the net top: bonus 1 there, 0 at the net or twice as high
  soft_limit_fraction: 0.8         # |qd|, |qdd| above this fraction of the limit start to cost
  jerk_ref_s: 0.05                 # jerk scale = qdd_max / jerk_ref_s (no jerk limit is published)
  joint_margin_fraction: 0.9       # |q - centre| above this fraction of the half range costs
  paddle_min_height_m: 0.15        # paddle centre above the table surface while over the table
  home_scale_rad: 1.0              # style: distance from home (rad or m) that costs the full -1
  home_return_s: 0.6               # style: time after the ball is out of play to get home before it costs
  approach_radius_m: 0.5           # (1): paddle-ball distance at which the approach score starts (0 -> share at the ball)
  approach_share: 0.5              # (1): share of the hit unit a near miss can earn (the hit pays the rest)
