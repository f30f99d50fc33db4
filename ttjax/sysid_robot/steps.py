"""The time constant of a first-order fit to a joint's step response (the issue's reference for the
cell): a small velocity step (STEP_FRACTION of the speed limit, so no limit binds) on one joint at a
time from rest at the reference pose, after SETTLE_S at zero command; qd fitted by least squares with
qd = A (1 - exp(-(t - dead) / tau)) for t > dead, on a grid of dead time x time constant.
"""

from __future__ import annotations

import numpy as np

from ttjax.robot.limits import JOINT_NAMES

STEP_FRACTION = 0.02
SETTLE_S = 0.3
RESPONSE_S = 0.3
DEAD_GRID_S = np.arange(0.0, 0.08 + 1e-9, 0.0002)
TAU_GRID_S = np.geomspace(0.002, 0.3, 300)


def step_commands(limits, dt_s: float) -> np.ndarray:
    """(8, T, 8): episode j steps joint j by STEP_FRACTION qd_max at SETTLE_S."""
    n_settle, n_resp = int(round(SETTLE_S / dt_s)), int(round(RESPONSE_S / dt_s))
    cmds = np.zeros((len(JOINT_NAMES), n_settle + n_resp, len(JOINT_NAMES)), np.float32)
    for j in range(len(JOINT_NAMES)):
        cmds[j, n_settle:, j] = STEP_FRACTION * float(limits.qd_max[j])
    return cmds


def first_order_fit(t_s: np.ndarray, qd: np.ndarray, amplitude: float) -> tuple[float, float]:
    """(tau_s, dead_s) of the least-squares first-order-plus-dead-time fit to qd(t) (t from the step)."""
    best = (np.inf, 0.0, 0.0)
    for dead in DEAD_GRID_S:
        age = np.maximum(t_s[None, :] - dead, 0.0)
        model = amplitude * (1.0 - np.exp(-age / TAU_GRID_S[:, None]))
        sse = np.sum((model - qd[None]) ** 2, axis=1)
        k = int(np.argmin(sse))
        if sse[k] < best[0]:
            best = (float(sse[k]), float(TAU_GRID_S[k]), float(dead))
    return best[1], best[2]


def step_time_constants(log, limits, dt_s: float) -> dict:
    """Per joint (tau_s, dead_s) of the first-order fits to a log of step_commands' episodes. The
    response is qd after the step minus qd just before it, and the command step acts at the tick
    after it was logged (the joint log's convention: row i's command acts from t_i on)."""
    n_settle = int(round(SETTLE_S / dt_s))
    out = {}
    for j, name in enumerate(JOINT_NAMES):
        qd = log.qd[j, n_settle + 1:, j] - log.qd[j, n_settle, j]
        t = (np.arange(len(qd)) + 1) * dt_s
        tau, dead = first_order_fit(t, qd, STEP_FRACTION * float(limits.qd_max[j]))
        out[name] = {"tau_s": tau, "dead_s": dead}
    return out
