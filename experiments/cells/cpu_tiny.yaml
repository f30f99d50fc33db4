# The default cell (same seed: the same hidden robot values, sensing and recorders) with the analytic
# Gao ball (spin, Magnus) instead of the MuJoCo ball and 60-step episodes: a stand-in that runs on a
# CPU in minutes, for experiments/isr2_cell_cpu.yaml and its long-tier test (tests/isr/test_isr2_cell.py).
seed: 0
policy_hz: 75.0
episode_steps: 60
reward_weights: real
robot:
  dt_s: 0.0013333333333333333
ball:
  model: analytic
  analytic_model: gao
throws:
  distribution: s2r_oracle
  solve_model: gao
  spin: player
  candidates: 8
