# ES hyperparameters. Source: seed 000 (i-Sim2Real appendix), Table 3 "ES hyperparameters".
# Rows of Table 3 -> keys: "Step size" -> step_size; "Perturbation standard deviation" -> sigma;
# "Number of perturbations" -> n_directions; "Number of rollouts per perturbation" -> n_repeats;
# "Percentage to keep (top x% rollouts)" -> top_frac; "Maximum environment steps per rollout" ->
# horizon; "Use orthogonal perturbations" -> orthogonal; "Use observation normalization" -> obs_norm.
# ranking / filter_faults / common_env_keys are not in Table 3: ranking abs_diff follows the
# authors' public ES code (REFERENCE.md "Learners"), filtering is App. B "perturbation filtering".

bgs_sim:            # Table 3, column "Simulation"
  step_size: 0.00375
  sigma: 0.025
  n_directions: 200
  n_repeats: 15
  top_frac: 0.30
  horizon: 200
  orthogonal: true
  obs_norm: true
  ranking: abs_diff
  filter_faults: true
  common_env_keys: true

bgs_real:           # Table 3, column "Real fine-tuning"
  step_size: 0.00375
  sigma: 0.025
  n_directions: 5
  n_repeats: 3
  top_frac: 0.60
  horizon: 200
  orthogonal: true
  obs_norm: true
  ranking: abs_diff
  filter_faults: true
  common_env_keys: true

# ARS V2-t (Mania et al. 2018, Alg. 2): state normalization, i.i.d. Gaussian directions, top-b
# by max(R+, R-), step divided by the std of the 2b rewards used. Sizes are Table 3 "Simulation"
# so BGS and ARS compare at equal env steps per update (seed 000 App. B compares the two).
ars:
  step_size: 0.00375
  sigma: 0.025
  n_directions: 200
  n_repeats: 15
  top_frac: 0.30
  horizon: 200
  orthogonal: false
  obs_norm: true
  ranking: max
  filter_faults: false
  common_env_keys: false

# Evaluation and seed selection, seed 000 C.1 ("Seed Selection for Rounds of Simulated Training"):
# 3 models with 3 seeds, each evaluated for 50 episodes with the sparse reward (+1 hit, +1 lands
# on the opponent side, -2 fault); the highest average return is kept.
evaluation:
  episodes: 50
  seeds: 3
