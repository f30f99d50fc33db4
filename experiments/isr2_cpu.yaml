# ttjax isr2 on a CPU: seed 000 C's loop with tiny budgets so it finishes in minutes.
# The seed's budgets are in experiments/isr2_seed.yaml (GPU).
player: player3
seed: 0
env: {episode_steps: 60, throw_candidates: 8, kinematics: chain}
policy: {kind: cnn}
sim_learner: {preset: bgs_sim, n_directions: 4, n_repeats: 1, horizon: 60}
real_learner: {preset: bgs_real, n_directions: 2, n_repeats: 1, horizon: 60}
budgets:
  iterations: 3
  sim_updates_first: 2
  sim_updates_adapt: 1
  finetune_updates: [1, 1, 1]
  seeds: 3
  select_episodes: 4
evaluation: {rallies: 10, max_robot_turns: 10, batch: 32}
reality:
  target: sim
  ball_model: gao
  obs_noise_ball_m: 0.003
  obs_noise_joint: 0.0005
min_throws: 2
