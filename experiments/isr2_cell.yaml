# i-S2R that closes on measured data (issue 35), against the robot cell (experiments/cells/default.yaml,
# MuJoCo ball): each iteration fine-tunes in the cell with its recorders on (at most
# identification.max_throws episodes per round), then fits `ttjax sysid` on the cameras' ball tracks and
# `ttjax sysid-robot` on the joint logs of every round so far, and reads the paddle's restitution from their
# racket hits (`ttjax sysid-racket`); the next sim round trains on the fitted ball_model.json (with that
# restitution) and servo_model.json, and on the human model with the fitted throws' spin.
# Seed 000 C budgets: 3 iterations, adaptation rounds of 5,000 updates, real fine-tuning 60 + 70 + 70
# updates with the Table 3 real preset (bgs_real: 5 directions x 3 repeats x 200 steps).
# The first round starts from the committed update-24700 policy (init_from; it was trained on S2R-Oracle
# throws with sim sigma 0.005, hence sim_learner sigma 0.005); from it each variant first trains
# sim_updates_first = 5,000 updates on its own distribution: i-S2R on the player's first model (D_0 =
# player3_M0), S2R on Table 9's hand-designed `large` (s2r_distribution; medium and narrow are the
# other columns), S2R-Oracle on its own (oracle_distribution). i-S2R without identification (the seed's
# loop, baseline `isr2`) shares iteration 1 and branches after it. The three first rounds (i-S2R's, S2R's,
# S2R-Oracle's) start from the same policy and train as one compiled player batch (speed.batch_first_rounds,
# default on; first_rounds/ holds its checkpoints). Evaluation: 200 rallies per row
# (ttjax.eval's rally assembly), the final comparison of every variant on the same throws (compare_seed)
# with paired 95 % intervals on the return-rate differences.
# GPU, in <= 9-minute resumable calls:  bash experiments/bench/gpu_isr2_cell.sh   (rerun resumes)
#   ttjax isr2 --config experiments/isr2_cell.yaml --out runs/isr2_cell   (the same, unbounded)
player: player3
seed: 0
init_from: experiments/results/h200_bgs_warm_24700
env: {robot_mode: servo, kinematics: chain, throw_spin: player}
policy: {kind: cnn}
sim_learner: {preset: bgs_sim, sigma: 0.005}
real_learner: {preset: bgs_real}
budgets:
  iterations: 3
  sim_updates_first: 5000
  sim_updates_adapt: 5000
  finetune_updates: [60, 70, 70]
  seeds: 3
  select_episodes: 50
evaluation: {rallies: 200, max_robot_turns: 100, batch: 1024}
reality:
  target: ttjax.cell.reality:CellReality
  env: {cell: experiments/cells/default.yaml}
identification:
  enabled: true
  max_throws: 300
  # Each fit: at most 300 episodes, an equal share of every round so far (300, then 150 + 150, then 100 x 3):
  # the ball fit of 300 cell episodes took 378 s on 2 CPU cores (experiments/results/isr2_cell/cell_record_300);
  # a GPU call is 9 minutes, and a fit cut short restarts from scratch.
  fit_max_throws: 300
  sysid: {}          # the ttjax sysid CLI's defaults (4 folds, 32 search trajectories, 8 rounds)
  # The coupled servo model (format 2, which the next sim round steps), fitted on single-joint windows: each
  # iteration the robot also runs a lab's identification excitation in the cell (CellReality.record_excitation;
  # 64 episodes of 2.4 s, as issue 34's bars were measured), whose joint log joins the rounds' play logs.
  sysid_robot: {coupled: true}
  excitation: {episodes: 16, duration_s: 2.4, extra_steps: [0.1, 0.2, 0.3], extra_stairs: [0.08, 0.15]}
  spin: true
  # The paddle's restitution from the rounds' racket hits (ttjax sysid-racket: each hit's ball track on both
  # sides and the paddle's motion from the joint log): ttjax sysid cuts the flights there and never sees the
  # paddle, whose training default (0.73) would otherwise stay whatever the cell's blade does.
  racket: true
baselines: [isr2, s2r, s2r_ft, s2r_oracle]
s2r_distribution: large
compare_seed: 7
