# Warm start for BGS (not in seed 000, which trains from scratch for 30k-45k updates): imitate the
# scripted hitter of ttjax/scripted.py with the 976-parameter CNN by DAgger (ttjax/pretrain.py).
#   ttjax pretrain experiments/rally_pretrain.yaml --out runs/pretrain
#   ttjax train experiments/rally_oracle_warm.yaml --set init_from=runs/pretrain --out runs/warm
# Same env, policy and throws as experiments/rally_oracle.yaml (chain kinematics: the same numbers
# as mjx.kinematics of the MJCF, cheaper on a CPU).
task: rally
player: s2r_oracle
seed: 0
updates: 1
eval_episodes: 200
env_class: envs.rally:RallyEnv
env:
  robot_mode: servo
  kinematics: chain
policy:
  kind: cnn
learner:
  preset: bgs_sim
pretrain:
  rounds: 6
  episodes: 256
  noise: 0.05
  beta0: 0.5
  beta_decay: 0.5
  fit_steps: 3000
  batch: 1024
  learning_rate: 0.003
progress_every_s: 5
