# experiments/isr2_cell.yaml at CPU size (minutes): one iteration against the CPU stand-in cell
# (experiments/cells/cpu_tiny.yaml: the default cell's robot with the analytic Gao ball, 60-step
# episodes), recorders on, both fits on their recordings, then the variants' comparison. The long-tier
# test tests/isr/test_isr2_cell.py runs it and ends in `ttjax eval --cell`.
#   ttjax isr2 --config experiments/isr2_cell_cpu.yaml --out runs/isr2_cell_cpu
player: player3
seed: 0
env: {episode_steps: 60, throw_candidates: 8, kinematics: chain, throw_spin: player}
policy: {kind: cnn}
sim_learner: {preset: bgs_sim, n_directions: 2, n_repeats: 1, horizon: 60}
real_learner: {preset: bgs_real, n_directions: 2, n_repeats: 2, horizon: 60}
budgets:
  iterations: 1
  sim_updates_first: 1
  sim_updates_adapt: 1
  finetune_updates: [2]
  seeds: 2
  select_episodes: 2
evaluation: {rallies: 4, max_robot_turns: 5, batch: 16}
reality:
  target: ttjax.cell.reality:CellReality
  env: {cell: experiments/cells/cpu_tiny.yaml}
identification:
  enabled: true
  max_throws: 16
  sysid: {folds: 2, search_trajectories: 4, max_rounds: 1}
  sysid_robot: {folds: 2, coupled: true}
  excitation: {episodes: 1, duration_s: 0.6, extra_steps: [], extra_stairs: [0.08]}
  spin: true
baselines: [s2r]
min_throws: 2
