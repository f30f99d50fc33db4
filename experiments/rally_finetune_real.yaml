# Fine-tuning sizes of seed 000 Table 3 "Real fine-tuning" (5 directions, 3 repeats, top 60 %)
# with the real reward weights of Table 5, warm-started runs resume from a sim run's checkpoint.
# In simulation this is the cheap adaptation setting (C: 70 updates per cycle on the robot).
task: rally
player: player3_M1
seed: 0
updates: 70
checkpoint_every: 10
eval_every: 10
env_class: envs.rally:RallyEnv
env:
  robot_mode: servo
  reward_weights: real
policy:
  kind: cnn
learner:
  preset: bgs_real
