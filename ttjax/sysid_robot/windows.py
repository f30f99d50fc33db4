"""A joint log checked for what the fit would misread, and cut into open-loop windows.

A window is W ticks of one episode simulated from the measured state at its first tick, with
H ticks of command history before it (the longest delay the fit may find). Tick convention (the
joint log's): row i holds q, qd measured at t_i and the command that reaches the controller at
t_i, held until t_{i+1}; so the surrogate steps (q_i, qd_i, cmd_i delayed) -> (q_{i+1}, qd_{i+1}).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ttjax.errors import InputError
from ttjax.robot.joint_log import CMD_COLUMNS, Q_COLUMNS, QD_COLUMNS, JointLog

TICK_JITTER = 0.5            # a tick more than this fraction off the median is a gap or a units slip
MAX_PLAUSIBLE_TICK_S = 0.05  # a controller logs at >= 20 Hz; a larger median tick is ms, not s
SPEED_SLACK = 3.0            # |cmd| or |qd| beyond this x the robot's speed limit is a units slip
WINDOW_S = 0.2               # open-loop window (s): ~15 policy steps, what a policy's plan rests on
MAX_DELAY_S = 0.06           # longest command-to-motion delay the fit considers (s)


@dataclasses.dataclass(frozen=True)
class Windows:
    """Open-loop windows of a log, arrays numpy float32.

    q, qd: (N, W + 1, 8) measured, first row the initial state; qdd0: (N, 8) initial velocity
    rate (central difference, m/s^2, rad/s^2); cmd: (N, H + W, 8) commands from H ticks before
    the window; episode: (N,) index of each window's episode; half: (N,) 0 for the first half of
    its episode's windows, 1 for the second; dt_s: the tick; history: H."""
    q: np.ndarray
    qd: np.ndarray
    qdd0: np.ndarray
    cmd: np.ndarray
    episode: np.ndarray
    half: np.ndarray
    dt_s: float
    history: int
    n_episodes: int

    @property
    def length(self) -> int:
        return self.q.shape[1] - 1

    def subset(self, idx) -> "Windows":
        idx = np.asarray(idx)
        return dataclasses.replace(self, q=self.q[idx], qd=self.qd[idx], qdd0=self.qdd0[idx], cmd=self.cmd[idx],
                                   episode=self.episode[idx], half=self.half[idx])


def tick_of(log: JointLog) -> float:
    """The control tick (s): the median step of t over all episodes."""
    steps = np.diff(log.t_s, axis=1)[log.valid[:, 1:]]
    if steps.size == 0:
        raise InputError("no episode has two ticks", file=log.source)
    return float(np.median(steps))


def check_log(log: JointLog, qd_max: np.ndarray) -> float:
    """Refuse what the fit would misread (one InputError naming file, line, field); -> the tick (s)."""
    dt = tick_of(log)
    if dt > MAX_PLAUSIBLE_TICK_S:
        raise InputError(f"median tick {dt:g} s: t must be seconds (a controller logs at >= 20 Hz)",
                         file=log.source, line=int(log.line[0, 1]), field="t")
    steps = np.diff(log.t_s, axis=1)
    bad = log.valid[:, 1:] & (np.abs(steps - dt) > TICK_JITTER * dt)
    if bad.any():
        e, i = np.argwhere(bad)[0]
        raise InputError(f"tick {steps[e, i]:g} s against the log's {dt:g} s: a gap or a repeated time "
                         f"(the fit steps at one tick; split the episode there)", file=log.source,
                         line=int(log.line[e, i + 1]), field="t")
    for arr, cols in ((log.cmd, CMD_COLUMNS), (log.qd, QD_COLUMNS)):
        over = log.valid[..., None] & (np.abs(arr) > SPEED_SLACK * qd_max)
        if over.any():
            e, i, j = np.argwhere(over)[0]
            raise InputError(f"{arr[e, i, j]:g} is over {SPEED_SLACK:g} x the joint's speed limit {qd_max[j]:g} "
                             f"(m/s or rad/s expected)", file=log.source, line=int(log.line[e, i]), field=cols[j])
    # Positions must follow their velocities: q steps vs qd dt (a units slip, deg for rad, shows here).
    dq = np.diff(log.q, axis=1)
    v = 0.5 * (log.qd[:, 1:] + log.qd[:, :-1]) * np.diff(log.t_s, axis=1)[..., None]
    pair = log.valid[:, 1:, None] & log.valid[:, :-1, None]
    scale = np.maximum(np.abs(v), 1e-3 * qd_max * dt)
    off = pair & (np.abs(dq - v) > 10 * scale + 0.5 * qd_max * dt)
    if off.any():
        e, i, j = np.argwhere(off)[0]
        raise InputError(f"position step {dq[e, i, j]:g} does not follow the velocity (~{v[e, i, j]:g} per tick): "
                         f"q and qd must be m, rad and m/s, rad/s of the same joint", file=log.source,
                         line=int(log.line[e, i + 1]), field=Q_COLUMNS[j])
    return dt


def make_windows(log: JointLog, dt_s: float, window_s: float = WINDOW_S, max_delay_s: float = MAX_DELAY_S,
                 min_windows: int = 2) -> Windows:
    """Cut every episode into back-to-back windows of window_s after max_delay_s of history."""
    w = max(2, int(round(window_s / dt_s)))
    h = int(np.ceil(max_delay_s / dt_s)) + 2
    ep, start = [], []
    for e, n in enumerate(log.n_ticks):
        s = np.arange(h, int(n) - w, w)
        ep.append(np.full(len(s), e))
        start.append(s)
    ep, start = np.concatenate(ep), np.concatenate(start)
    if len(ep) < min_windows:
        raise InputError(f"episodes too short: need {h + w + 1} ticks ({(h + w + 1) * dt_s:.2f} s) for one "
                         f"window, {min_windows} windows in all", file=log.source)
    half = np.zeros(len(ep), np.int64)
    for e in np.unique(ep):
        k = np.flatnonzero(ep == e)
        half[k[len(k) // 2:]] = 1
    rows = start[:, None] + np.arange(w + 1)[None]
    hist = start[:, None] - h + np.arange(h + w)[None]
    q, qd = log.q[ep[:, None], rows], log.qd[ep[:, None], rows]
    qdd0 = (log.qd[ep, start + 1] - log.qd[ep, start - 1]) / (2 * dt_s)
    f32 = lambda a: np.asarray(a, np.float32)  # noqa: E731
    return Windows(q=f32(q), qd=f32(qd), qdd0=f32(qdd0), cmd=f32(log.cmd[ep[:, None], hist]), episode=ep,
                   half=half, dt_s=float(dt_s), history=h, n_episodes=log.n_episodes)
