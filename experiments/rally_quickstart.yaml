# The README's main job (`make run` -> `ttjax quickstart`): a few minutes of BGS on 2 CPU cores.
# Small: 24 directions x 2 signs x 3 repeats x 100 steps per update (Table 3 uses 200 x 2 x 15 x
# 200), chain kinematics (same numbers as MJX, cheaper on CPU), Table 3's sigma with a slightly
# larger step (0.01 with sigma 0.05 made it fall). Measured with the current reward on the shared
# 2-core CPU (load ~5): 100 updates in 282 s, evaluation on 50 fixed throws: shaped return 0.25 ->
# 0.32, hits 4 -> 8 %. Evaluated every 25 updates so the curve shows the unperturbed policy.
task: rally
player: s2r_oracle
seed: 0
updates: 100
checkpoint_every: 20
eval_every: 25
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
  n_directions: 24
  n_repeats: 3
  horizon: 100
  step_size: 0.005
  sigma: 0.025
progress_every_s: 5
