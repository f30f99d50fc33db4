# BGS (seed 000 Table 3 "Simulation") on S2R-Oracle throws, started from the imitation warm start
# of experiments/rally_pretrain.yaml instead of a random init (the seed trains 30k-45k updates from
# scratch; this is the budget-limited path). GPU run:
#   ttjax train experiments/rally_oracle_warm.yaml --set init_from=runs/pretrain --out runs/warm
task: rally
player: s2r_oracle
seed: 0
updates: 2000
checkpoint_every: 100
eval_every: 100
eval_episodes: 200
env_class: envs.rally:RallyEnv
env:
  robot_mode: servo
  kinematics: chain
policy:
  kind: cnn
learner:
  preset: bgs_sim
  # Table 3's sigma is 0.025; from the imitated policy 0.005 (experiments/bench/warm_sigma.py):
  # 1500 updates on one H100 took returns 17.5 -> 62 %, hits 47 -> 66 %
  # (experiments/results/h100_bgs_warm_s0.005_1500); at 0.025, 2700 updates from the first warm start
  # (pretrain_scripted) reached 22.5 % returns (h100_bgs_warm_2700).
  sigma: 0.005
init_from: experiments/results/pretrain_long
