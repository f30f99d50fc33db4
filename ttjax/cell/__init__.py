"""ttjax.cell: the stand-in for the real robot cell, the reality target of `ttjax eval --cell` and
`ttjax isr2`. Its own file (experiments/cells/*.yaml) describes it; the training side never reads it.

config (the cell file), robot (the MJCF robot on mjx.step with hidden actuator values),
ball_backend (the MuJoCo or analytic ball), env (CellEnv, the rally env's contract),
recorders (camera detections and joint logs out of the rollout, written outside jit).
"""
