# i-S2R's first sim round from scratch (random init, no imitation warm start) at seed 000's 30,000
# updates, on the player's first model (player3_M0) with the training env of experiments/isr2_cell.yaml
# and Table 3's simulation preset (sigma 0.025): does BGS learn the task without the warm start?
# The C.1 evaluation (hit and return rate, 200 episodes) every 1,000 updates is metrics.csv's eval_* columns.
# GPU, resumable:  bash experiments/bench/gpu_isr2_cell.sh scratch   (rerun resumes)
#   ttjax train experiments/isr2_cell_scratch.yaml --out runs/isr2_cell_scratch
#   ttjax train experiments/isr2_cell_scratch.yaml --out runs/isr2_cell_scratch --resume runs/isr2_cell_scratch
task: rally
player: player3_M0
seed: 0
updates: 30000
checkpoint_every: 100
eval_every: 1000
eval_episodes: 200
env_class: envs.rally:RallyEnv
env: {robot_mode: servo, kinematics: chain, throw_spin: player}
policy: {kind: cnn}
learner: {preset: bgs_sim}
