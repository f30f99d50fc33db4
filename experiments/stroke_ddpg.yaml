# Seed 001 Table 4, row DDPG: one critic, a single noisy action, 1-D reward of Eq. 20.
#   ttjax train experiments/stroke_ddpg.yaml --out runs/stroke_ddpg
task: stroke
seed: 0
seeds: 1
algo:
  backbone: ddpg
  argmax: false
  vector_q: false
