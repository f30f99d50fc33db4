# BGS against ARS V2-t at equal env steps, 3 seeds each vmapped, at a fifth of the Table 3 population
# (40 directions x 2 x 5 repeats x 200 steps = 80k env steps per update) so that thousands of updates
# fit one GPU call. Run twice: from the policy's random init (seed 000's setting), and from the
# imitation warm start (--set init_from=experiments/results/pretrain_scripted).
#   ttjax sweep experiments/sweep_bgs_vs_ars_small.yaml --out runs/bgs_vs_ars_small
task: rally
updates: 1500
checkpoint_every: 500
eval_every: 250
eval_episodes: 200
env_class: envs.rally:RallyEnv
env:
  robot_mode: servo
  kinematics: chain
policy:
  kind: cnn
learner:
  preset: bgs_sim
  n_directions: 40
  n_repeats: 5
players: [s2r_oracle]
presets: [bgs_sim, ars]
