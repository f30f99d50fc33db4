# `make run` (`ttjax quickstart`): the short fine-tune of the shipped update-24700 rally policy.
# init_from is the policy under test (quickstart sets it from --policy). The learner is that run's
# (BGS with Table 3's sigma 0.005) at a size 2 CPU cores finish in under a minute: 48 directions x
# 2 signs x 3 repeats x 200 steps per update, 20 updates (1.15M env steps). With 48 directions
# instead of 200 the step is cut from the run's 0.00375 to 0.001: at 0.00375 with 16 directions
# the hit rate on 512 fresh throws fell 75.6 -> 72.1 % in 10 updates.
# The training sim: servo surrogate, kinematic chain, the S2R-Oracle throws the policy trained on.
# To fine-tune in the robot cell instead (issue 33; the cell's own robot on mjx.step and its ball,
# the default cell file experiments/cells/default.yaml): `ttjax quickstart --out DIR
# --set env_class=ttjax.cell.env:CellEnv --set 'env={}'` (CellEnv takes none of the sim's env keys;
# its observation and action have the rally env's shapes, so the policy and the rest stay).
task: rally
player: s2r_oracle
seed: 0
updates: 20
checkpoint_every: 20
eval_every: 0
eval_episodes: 64
env_class: envs.rally:RallyEnv
env:
  robot_mode: servo
  kinematics: chain
policy:
  kind: cnn
learner:
  preset: bgs_sim
  n_directions: 48
  n_repeats: 3
  horizon: 200
  step_size: 0.001
  sigma: 0.005
progress_every_s: 10
