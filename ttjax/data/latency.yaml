# Sensor and actuator latencies of the real system (seed 000, Appendix G.1, Table 4).
# The table heads its columns "mu" and "sigma^2" in ms; we read the second column as a
# variance (ms^2), as REFERENCE.md does, so the standard deviation is its square root
# (e.g. ball observation: 40 ms +- 2.86 ms). Each component is drawn once per episode,
# truncated at 0 and held fixed for the episode (seed 000, Appendix G).
source: "seed 000, Table 4 (Latencies (ms))"
components:
  ball_observation:  {mean_ms: 40.0, variance_ms2: 8.2}   # Table 4 row "Ball observation"
  abb_observation:   {mean_ms: 29.0, variance_ms2: 8.2}   # Table 4 row "ABB observation"
  festo_observation: {mean_ms: 33.0, variance_ms2: 9.0}   # Table 4 row "Festo observation"
  abb_action:        {mean_ms: 71.0, variance_ms2: 5.7}   # Table 4 row "ABB action"
  festo_action:      {mean_ms: 64.5, variance_ms2: 11.5}  # Table 4 row "Festo action"
