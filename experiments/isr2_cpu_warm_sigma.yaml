# experiments/isr2_cpu_warm.yaml with the perturbation sigma 0.005 instead of Table 3's 0.025 in
# both columns: the warm start's perturbed copies at 0.025 hit 5.6 % of what it hits 44 % of
# (experiments/bench/warm_sigma.py), so the rounds at 0.025 first knock it over. S2R and S2R+FT only.
#   ttjax isr2 --config experiments/isr2_cpu_warm_sigma.yaml --out runs/isr2_cpu_warm_sigma
player: player3
seed: 0
init_from: experiments/results/pretrain_scripted
env: {kinematics: chain}
policy: {kind: cnn}
sim_learner: {preset: bgs_sim, n_directions: 24, n_repeats: 3, sigma: 0.005}
real_learner: {preset: bgs_real, sigma: 0.005}
budgets:
  iterations: 3
  sim_updates_first: 20
  sim_updates_adapt: 10
  finetune_updates: [60, 70, 70]
  seeds: 3
  select_episodes: 50
baselines: [s2r, s2r_ft]
evaluation: {rallies: 50, max_robot_turns: 30, batch: 64}
reality:
  target: sim
  ball_model: gao
