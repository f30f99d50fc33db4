# Seed 001 Sec. 4.3: retrain a trained TD3 + argmax + 3-D Q agent after a racket change, with
# Table 3's retraining column (batch 50, 20 episodes per epoch, lr 5e-5, 20 epochs).
#   ttjax train experiments/stroke_retrain.yaml --set init_from=runs/stroke_td3 --out runs/retrain
# Without init_from it trains the same protocol from scratch on the changed racket.
# The changed racket: ttjax/data/stroke_tables.yaml `retraining_racket` (0.75 / 0.5).
task: stroke
seed: 0
seeds: 1
init_from: ""
algo:
  backbone: td3
  argmax: true
  vector_q: true
  protocol: retraining
env:
  racket_restitution: 0.75
  racket_friction: 0.5
