"""Joint logs of the robot's controller: the CSV the cell's joint recorder writes and the robot
identification (`ttjax sysid-robot`) reads, as padded per-episode arrays, or one InputError.

Format (one row per robot control tick, EGM ~250 Hz):
    episode,t,cmd_<j>...,q_<j>...,qd_<j>...   for j in JOINT_NAMES order
episode: a non-empty label (the cell writes integers); t: seconds from the episode's start,
strictly increasing within an episode; cmd: the joint-velocity command (m/s, rad/s) as it
reaches the controller (after the action latency, before the actuator's own delay); q, qd:
measured position (m, rad) and velocity (m/s, rad/s). Rows of an episode need not be
contiguous; episodes keep the order of their first row. Extra columns are ignored.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from ttjax.errors import InputError
from ttjax.robot.limits import JOINT_NAMES

CMD_COLUMNS = tuple(f"cmd_{j}" for j in JOINT_NAMES)
Q_COLUMNS = tuple(f"q_{j}" for j in JOINT_NAMES)
QD_COLUMNS = tuple(f"qd_{j}" for j in JOINT_NAMES)
COLUMNS = ("episode", "t") + CMD_COLUMNS + Q_COLUMNS + QD_COLUMNS
# Enough digits that a float32 state written and read back is the same float32.
_FORMAT = "%.9g"


@dataclasses.dataclass(frozen=True)
class JointLog:
    """N episodes padded to L ticks (valid ticks first).

    t_s: (N, L) s from the episode's start as written; cmd: (N, L, 8) m/s, rad/s; q: (N, L, 8)
    m, rad; qd: (N, L, 8) m/s, rad/s; valid: (N, L) bool; line: (N, L) CSV line of each tick
    (0 for padding); episode: the labels in file order. Padding is zeros.
    """

    source: str
    episode: tuple[str, ...]
    t_s: np.ndarray
    cmd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    valid: np.ndarray
    line: np.ndarray

    @property
    def n_episodes(self) -> int:
        return len(self.episode)

    @property
    def n_ticks(self) -> np.ndarray:
        """(N,) valid ticks per episode."""
        return self.valid.sum(axis=1)


def write_joint_log(path: str | Path, t_s, cmd, q, qd, valid=None, episode=None) -> Path:
    """Write (N, L) times and (N, L, 8) cmd/q/qd (numpy or jax arrays, host-side) as a joint log.

    valid: (N, L) bool, default all; only valid ticks are written. episode: N labels, default
    0..N-1. Returns the path. Refuses (InputError) shapes that do not match and non-finite
    values, so a file it writes always reads back."""
    path = Path(path)
    t_s = np.asarray(t_s, np.float64)
    cmd, q, qd = (np.asarray(a, np.float64) for a in (cmd, q, qd))
    if t_s.ndim != 2:
        raise InputError(f"t_s must be (episodes, ticks), got shape {t_s.shape}", file=str(path), field="t")
    n, length = t_s.shape
    for name, arr in (("cmd", cmd), ("q", q), ("qd", qd)):
        if arr.shape != (n, length, len(JOINT_NAMES)):
            raise InputError(f"{name} must be {(n, length, len(JOINT_NAMES))}, got {arr.shape}", file=str(path),
                             field=name)
    valid = np.ones((n, length), bool) if valid is None else np.asarray(valid, bool)
    episode = [str(i) for i in range(n)] if episode is None else [str(e) for e in episode]
    if valid.shape != (n, length) or len(episode) != n:
        raise InputError("valid must be (episodes, ticks) and episode one label per episode", file=str(path))
    rows = np.concatenate([t_s[..., None], cmd, q, qd], axis=-1)[valid]
    if not np.all(np.isfinite(rows)):
        raise InputError("non-finite value among the ticks to write", file=str(path))
    labels = np.repeat(np.asarray(episode, dtype=object), valid.sum(axis=1))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        for label, row in zip(labels, rows):          # host-side, after the rollout
            fh.write(label + "," + ",".join(_FORMAT % v for v in row) + "\n")
    return path


def _number(text: str, file: str, line: int, field: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise InputError(f"not a number: {text!r}", file=file, line=line, field=field) from None
    if not math.isfinite(value):
        raise InputError(f"value is {text.strip()} (NaN/inf not allowed)", file=file, line=line, field=field)
    return value


def read_joint_log(path: str | Path) -> JointLog:
    """Parse and validate a joint log; every problem is one InputError naming file, line, field."""
    path = Path(path)
    file = str(path)
    if not path.is_file():
        raise InputError("no such file", file=file)
    numeric = COLUMNS[1:]
    rows: dict[str, list[list[float]]] = {}
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip().lstrip("\ufeff") for h in next(reader)]
        except StopIteration:
            raise InputError(f"empty file (expected a header {','.join(COLUMNS[:3])},...)", file=file, line=1) from None
        missing = [c for c in COLUMNS if c not in header]
        if missing:
            raise InputError(f"missing column(s) {', '.join(missing)} (need episode,t,cmd_<j>,q_<j>,qd_<j> for "
                             f"j in {','.join(JOINT_NAMES)})", file=file, line=1, field=missing[0])
        dup = sorted({c for c in COLUMNS if header.count(c) > 1})
        if dup:
            raise InputError(f"column(s) {', '.join(dup)} appear more than once", file=file, line=1, field=dup[0])
        col = [header.index(c) for c in numeric]
        ep_col = header.index("episode")
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) < len(header):
                raise InputError(f"{len(row)} fields, header has {len(header)}", file=file, line=line_no)
            label = row[ep_col].strip()
            if not label:
                raise InputError("empty episode label", file=file, line=line_no, field="episode")
            vals = [float(line_no)] + [_number(row[c], file, line_no, name) for c, name in zip(col, numeric)]
            ticks = rows.setdefault(label, [])
            if ticks and vals[1] <= ticks[-1][1]:
                raise InputError(f"time not increasing within episode {label}: t={vals[1]:g} after t={ticks[-1][1]:g} "
                                 f"(line {int(ticks[-1][0])})", file=file, line=line_no, field="t")
            ticks.append(vals)
    if not rows:
        raise InputError("no data rows after the header", file=file, line=2)

    n_j = len(JOINT_NAMES)
    n, length = len(rows), max(len(r) for r in rows.values())
    out = np.zeros((n, length, 2 + 3 * n_j))
    valid = np.zeros((n, length), bool)
    for i, ticks in enumerate(rows.values()):          # host-side, once per file
        out[i, :len(ticks)] = ticks
        valid[i, :len(ticks)] = True
    return JointLog(source=file, episode=tuple(rows), t_s=out[..., 1], cmd=out[..., 2:2 + n_j],
                    q=out[..., 2 + n_j:2 + 2 * n_j], qd=out[..., 2 + 2 * n_j:], valid=valid,
                    line=out[..., 0].astype(np.int64))
