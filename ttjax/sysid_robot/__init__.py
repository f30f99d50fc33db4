"""Robot identification from joint logs (`ttjax sysid-robot JOINTS.csv --out DIR`): per joint the servo
surrogate's time constant, command-to-motion delay (and its per-episode spread), speed and acceleration
limits and, where the held-out error says it earns its place, a second-order term.

Modules, one job each: `windows` (a checked JointLog cut into open-loop windows), `model` (the
surrogate simulated over the windows, vectorized over windows and joints), `fit` (grid start +
Levenberg-Marquardt, all folds at once), `select` (k-fold by episode and the acceptance rule),
`spread` (per-episode delays), `steps` (first-order fits to step responses), `record` (joint logs from
the surrogate or from mjx.step), `report` (servo_model.json, report.json, PNGs, written whole).
"""
