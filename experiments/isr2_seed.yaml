# ttjax isr2 with seed 000 C's budgets (a GPU run): 3 iterations, 30k first sim round (the
# seed trained 30k-45k), 5k adapting rounds, 60 + 70 + 70 real fine-tuning updates, Table 3
# presets (bgs_sim: 200 directions x 15 repeats x 200 steps; bgs_real: 5 x 3 x 200), 3 seeds
# selected per C.1 on 50 episodes, 50 evaluation rallies (H).
player: player3
seed: 0
env: {}
policy: {kind: cnn}
sim_learner: {preset: bgs_sim}
real_learner: {preset: bgs_real}
budgets:
  iterations: 3
  sim_updates_first: 30000
  sim_updates_adapt: 5000
  finetune_updates: [60, 70, 70]
  seeds: 3
  select_episodes: 50
evaluation: {rallies: 50, max_robot_turns: 100, batch: 1024}
reality:
  target: sim
  ball_model: gao
