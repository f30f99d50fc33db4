# ttjax isr2 on one GPU within the lead's 10-minute-per-command runs: seed 000 C's structure and
# Table 3 presets (bgs_sim 200 directions x 15 repeats x 200 steps; bgs_real 5 x 3 x 200) with
# the seed's real fine-tuning counts (60 + 70 + 70) but sim rounds cut from 30k/5k updates to
# 150/40 (the seed's counts are in experiments/isr2_seed.yaml). State this budget with results.
player: player3
seed: 0
env: {}
policy: {kind: cnn}
sim_learner: {preset: bgs_sim}
real_learner: {preset: bgs_real}
budgets:
  iterations: 3
  sim_updates_first: 150   # rerun the same command to continue (checkpoints every 10 updates)
  sim_updates_adapt: 40
  finetune_updates: [60, 70, 70]
  seeds: 3
  select_episodes: 50
evaluation: {rallies: 50, max_robot_turns: 100, batch: 1024}
reality:
  target: sim
  ball_model: gao
