# ttjax isr2 on a CPU from the imitation warm start (experiments/results/pretrain_scripted): seed 000
# C's loop with the seed's real fine-tuning counts (bgs_real, Table 3: 5 directions x 3 repeats,
# 60 + 70 + 70 updates) and short sim rounds (20 / 10 updates of 24 directions x 3 repeats instead
# of 30k-45k / 5k of 200 x 15): the warm start stands in for the first round's long training.
#   ttjax isr2 --config experiments/isr2_cpu_warm.yaml --out runs/isr2_cpu_warm   (rerun resumes)
player: player3
seed: 0
init_from: experiments/results/pretrain_scripted
env: {kinematics: chain}
policy: {kind: cnn}
sim_learner: {preset: bgs_sim, n_directions: 24, n_repeats: 3}
real_learner: {preset: bgs_real}
budgets:
  iterations: 3
  sim_updates_first: 20
  sim_updates_adapt: 10
  finetune_updates: [60, 70, 70]
  seeds: 3
  select_episodes: 50
evaluation: {rallies: 50, max_robot_turns: 30, batch: 64}
reality:
  target: sim
  ball_model: gao
