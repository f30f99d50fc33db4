# ARS V2-t (baseline) on the rally task with S2R-Oracle throws (seed 000 Table 9, column S2R-Oracle), the
# simulation hyperparameters of seed 000 Table 3 at the same sizes (preset ars).
# GPU run: ttjax train experiments/rally_oracle_ars.yaml --out runs/rally_oracle_ars
task: rally
player: s2r_oracle
seed: 0
updates: 3000
checkpoint_every: 100
eval_every: 100
env_class: envs.rally:RallyEnv
env:
  robot_mode: servo
policy:
  kind: cnn
learner:
  preset: ars
