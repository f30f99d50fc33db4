# Seeds x players (seed 000 C.1: 3 seeds per player, best of 3 by a 50-episode evaluation);
# the seeds of one player train as one vmapped run. Players: Table 1 M_0 of players 1-5.
# GPU run: ttjax sweep experiments/sweep_players.yaml --out runs/sweep_players
task: rally
updates: 3000
checkpoint_every: 100
eval_every: 100
env_class: envs.rally:RallyEnv
env:
  robot_mode: servo
policy:
  kind: cnn
learner:
  preset: bgs_sim
players: [player1_M0, player2_M0, player3_M0, player4_M0, player5_M0]
presets: [bgs_sim]
