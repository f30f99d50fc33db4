# BGS against ARS V2-t at equal env steps (both at seed 000 Table 3 "Simulation" sizes), 3 seeds
# each, vmapped (seed 000 App. B: ARS could not train the task). Curves in sweep.png.
# GPU run: ttjax sweep experiments/sweep_bgs_vs_ars.yaml --out runs/bgs_vs_ars
task: rally
updates: 1000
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
players: [s2r_oracle]
presets: [bgs_sim, ars]
