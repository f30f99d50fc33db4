# Seed 001 Table 4, last row: TD3 + argmax exploration + 3-D Q-value, Table 3 training
# protocol (100 epochs x 100 episodes, batch 512, Adam 1e-4, buffer 5000, noise 0.1; the
# defaults of ttjax/learners/td3.py, read from ttjax/data/stroke_tables.yaml).
#   ttjax train experiments/stroke_td3.yaml --out runs/stroke_td3
task: stroke
seed: 0
seeds: 1
algo:
  backbone: td3
  argmax: true
  vector_q: true
env:
  racket_mode: ideal
