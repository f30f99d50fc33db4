# The README's main job (`make run` -> `ttjax quickstart`): a few minutes of BGS on 2 CPU cores.
# Small: 16 directions x 2 signs x 2 repeats x 100 steps per update (Table 3 uses 200 x 2 x 15 x
# 200), chain kinematics (same numbers as MJX, cheaper on CPU), a larger step than Table 3's so
# the return moves within 80 updates.
task: rally
player: s2r_oracle
seed: 0
updates: 80
checkpoint_every: 20
eval_every: 0
eval_episodes: 50
env_class: envs.rally:RallyEnv
env:
  robot_mode: servo
  kinematics: chain
  episode_steps: 100
policy:
  kind: cnn
learner:
  preset: bgs_sim
  n_directions: 16
  n_repeats: 2
  horizon: 100
  step_size: 0.01
  sigma: 0.05
progress_every_s: 5
