"""Recorded ball detections in, padded per-trajectory arrays out, or one InputError.

Reads `traj_id,t,x,y,z` CSVs (seconds, metres) as a stereo rig writes them and
refuses, with file, line and problem, anything the fit would silently misread.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from pathlib import Path

import numpy as np

from ttjax.errors import InputError, read_text

REQUIRED_COLUMNS = ("traj_id", "t", "x", "y", "z")
MIN_POINTS_PER_TRAJECTORY = 12
# A thrown ball moves at < 40 m/s and lives in a room of < 20 m; median step
# speeds or coordinate spreads 100x beyond that are a units mistake, not data.
MAX_PLAUSIBLE_MEDIAN_SPEED_MPS = 100.0
MAX_PLAUSIBLE_EXTENT_M = 50.0
# Camera rigs record at >= 20 Hz; a median gap above this is time in milliseconds.
MAX_PLAUSIBLE_MEDIAN_DT_S = 0.05
# No detection for this long: the ball has left the view (a stream of throws under one id, or a
# throw and its return): what comes after is another flight.
FLIGHT_GAP_S = 0.3


@dataclasses.dataclass(frozen=True)
class Trajectories:
    """Detections of N trajectories padded to L points (valid points first).

    t_s: (N, L) seconds from each trajectory's first detection; pos_m: (N, L, 3);
    valid: (N, L) bool; line: (N, L) CSV line of each point (0 for padding);
    traj_id: the id strings in file order; t0_s: (N,) the dropped time origin.
    """

    source: str
    traj_id: tuple[str, ...]
    t_s: np.ndarray
    pos_m: np.ndarray
    valid: np.ndarray
    line: np.ndarray
    t0_s: np.ndarray

    @property
    def n_trajectories(self) -> int:
        return len(self.traj_id)

    @property
    def n_points(self) -> int:
        return int(self.valid.sum())

    def subset(self, index) -> "Trajectories":
        index = np.asarray(index)
        ids = tuple(self.traj_id[i] for i in index)
        return dataclasses.replace(self, traj_id=ids, t_s=self.t_s[index], pos_m=self.pos_m[index],
                                   valid=self.valid[index], line=self.line[index], t0_s=self.t0_s[index])

    @classmethod
    def pack(cls, source: str, ids, t_s, pos_m, line, t0_s) -> "Trajectories":
        """Padded arrays from per-trajectory lists: t_s[i] (k_i,) seconds from its first detection,
        pos_m[i] (k_i, 3), line[i] (k_i,) CSV lines; t0_s (N,) the dropped time origins."""
        n, length = len(ids), max(len(t) for t in t_s)
        t_out, p_out = np.zeros((n, length)), np.zeros((n, length, 3))
        valid, l_out = np.zeros((n, length), bool), np.zeros((n, length), np.int64)
        for i, (t, p, ln) in enumerate(zip(t_s, pos_m, line)):   # host-side, once per data set
            k = len(t)
            t_out[i, :k], p_out[i, :k], valid[i, :k], l_out[i, :k] = t, p, True, ln
        return cls(source, tuple(ids), t_out, p_out, valid, l_out, np.asarray(t0_s, np.float64))

    def pieces(self, parts) -> "Trajectories":
        """Trajectories made of parts of these: `parts` is (row, point mask, id) per part; each
        part's time runs from its own first detection (its origin moves into t0_s)."""
        start = [self.t_s[i][mask][0] for i, mask, _ in parts]
        return Trajectories.pack(self.source, [tid for _, _, tid in parts],
                                 [self.t_s[i][mask] - t for (i, mask, _), t in zip(parts, start)],
                                 [self.pos_m[i][mask] for i, mask, _ in parts], [self.line[i][mask] for i, mask, _ in parts],
                                 [self.t0_s[i] + t for (i, _, _), t in zip(parts, start)])

    def transformed(self, rot: np.ndarray, offset_m: np.ndarray) -> "Trajectories":
        """Positions mapped p -> rot @ p + offset_m (rigid data-frame -> world-frame change)."""
        pos = np.einsum("ij,nlj->nli", rot, self.pos_m) + offset_m
        pos = np.where(self.valid[..., None], pos, 0.0)
        return dataclasses.replace(self, pos_m=pos)


def _number(text: str, file: str, line: int, field: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise InputError(f"not a number: {text!r}", file=file, line=line, field=field) from None
    if not math.isfinite(value):
        raise InputError(f"value is {text.strip()} (NaN/inf not allowed)", file=file, line=line, field=field)
    return value


TIMESTAMP_POLICIES = ("strict", "repair")
SAME_TIME_POLICIES = ("drop", "average")
# Repair sorts a few frames a logger wrote late; more than this share of one trajectory's rows out
# of time order is not a late frame but another mix-up (two throws under one id), so it is refused.
MAX_OUT_OF_ORDER_SHARE = 0.05


def load_csv(path: str | Path, min_points: int = MIN_POINTS_PER_TRAJECTORY) -> Trajectories:
    """Parse and validate a detections CSV; every problem is one InputError naming file and line.
    Times must increase within each trajectory (read_detections repairs what they may not)."""
    return read_detections(path, min_points=min_points, timestamps="strict")[0]


def read_detections(path: str | Path, *, timestamps: str = "repair", same_time: str = "drop",
                    min_points: int = MIN_POINTS_PER_TRAJECTORY) -> tuple[Trajectories, dict]:
    """(Trajectories, counts of what was repaired) of a detections CSV.

    timestamps="strict" refuses a trajectory whose times do not increase. "repair" mends what
    camera logs hold: frames out of time order (at most MAX_OUT_OF_ORDER_SHARE of a trajectory) are
    sorted in, exact duplicates (same t and position) are dropped, and rows at one time with
    different positions are dropped (same_time="drop") or replaced by their mean ("average").
    """
    if timestamps not in TIMESTAMP_POLICIES:
        raise InputError(f"must be one of {', '.join(TIMESTAMP_POLICIES)}, got {timestamps!r}", field="--timestamps")
    if same_time not in SAME_TIME_POLICIES:
        raise InputError(f"must be one of {', '.join(SAME_TIME_POLICIES)}, got {same_time!r}", field="--same-time")
    path = Path(path)
    file = str(path)
    if not path.is_file():
        raise InputError("no such file", file=file)
    rows_by_traj: dict[str, list[tuple[int, float, float, float, float]]] = {}
    try:
        fh = io.StringIO(read_text(path, what="detections CSV"), newline="")
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise InputError("empty file (expected a header traj_id,t,x,y,z)", file=file, line=1) from None
        header = [h.strip().lstrip("\ufeff") for h in header]
        missing = [c for c in REQUIRED_COLUMNS if c not in header]
        if missing:
            raise InputError(f"missing column(s) {', '.join(missing)} in header {','.join(header)!r} "
                             f"(need {','.join(REQUIRED_COLUMNS)})", file=file, line=1)
        col = {c: header.index(c) for c in REQUIRED_COLUMNS}
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) < len(header):
                raise InputError(f"{len(row)} fields, header has {len(header)}", file=file, line=line_no)
            tid = row[col["traj_id"]].strip()
            if not tid:
                raise InputError("empty traj_id", file=file, line=line_no, field="traj_id")
            vals = tuple(_number(row[col[c]], file, line_no, c) for c in ("t", "x", "y", "z"))
            rows_by_traj.setdefault(tid, []).append((line_no,) + vals)
    except csv.Error as err:
        raise InputError(f"not a readable CSV ({err})", file=file, line=reader.line_num or None) from None
    if not rows_by_traj:
        raise InputError("no data rows after the header", file=file, line=2)

    info = {"timestamps": timestamps, "same_time": same_time, "frames_reordered": 0, "exact_duplicates_dropped": 0,
            "same_time_groups": 0, "same_time_rows_dropped": 0, "same_time_rows_averaged": 0,
            "trajectories_repaired": 0}
    for tid in rows_by_traj:
        rows = rows_by_traj[tid]
        if timestamps == "strict":
            for prev, cur in zip(rows, rows[1:]):
                if cur[1] <= prev[1]:
                    raise InputError(f"time not increasing within trajectory {tid}: t={cur[1]:g} after "
                                     f"t={prev[1]:g} (line {prev[0]}); --timestamps repair mends repeated "
                                     "and out-of-order frames", file=file, line=cur[0], field="t")
        else:
            fixed, counts = _repair_times(rows, tid, file, same_time)
            if any(counts.values()):
                info["trajectories_repaired"] += 1
                for k, v in counts.items():
                    info[k] += v
            rows_by_traj[tid] = fixed
    for tid, rows in rows_by_traj.items():
        if len(rows) < min_points:
            raise InputError(f"trajectory {tid} has {len(rows)} points, need at least {min_points}",
                             file=file, line=rows[0][0] if rows else None, field="traj_id")

    arrays = [np.asarray(rows_by_traj[tid], dtype=np.float64) for tid in rows_by_traj]
    traj = Trajectories.pack(file, tuple(rows_by_traj), [a[:, 1] - a[0, 1] for a in arrays], [a[:, 2:5] for a in arrays],
                             [a[:, 0].astype(np.int64) for a in arrays], [a[0, 1] for a in arrays])
    _check_units(file, traj.t_s, traj.pos_m, traj.valid, traj.line)
    return traj, info


def _repair_times(rows, tid, file, same_time):
    """One trajectory's rows (line, t, x, y, z) in time order with one row per time, and the counts."""
    counts = {"frames_reordered": 0, "exact_duplicates_dropped": 0, "same_time_groups": 0,
              "same_time_rows_dropped": 0, "same_time_rows_averaged": 0}
    latest = -math.inf
    first_late = None
    for r in rows:
        if r[1] < latest:
            counts["frames_reordered"] += 1
            first_late = first_late or r[0]
        latest = max(latest, r[1])
    if counts["frames_reordered"] > max(1, MAX_OUT_OF_ORDER_SHARE * len(rows)):
        raise InputError(f"{counts['frames_reordered']} of {len(rows)} rows of trajectory {tid} are out of time "
                         f"order (repair sorts at most {MAX_OUT_OF_ORDER_SHARE:.0%}: two throws under one id?)",
                         file=file, line=first_late, field="t")
    rows = sorted(rows, key=lambda r: r[1])            # stable: rows of one time keep file order
    out = []
    i = 0
    while i < len(rows):
        j = i
        while j + 1 < len(rows) and rows[j + 1][1] == rows[i][1]:
            j += 1
        group = rows[i:j + 1]
        distinct = list(dict.fromkeys(r[2:] for r in group))
        counts["exact_duplicates_dropped"] += len(group) - len(distinct)
        if len(distinct) == 1:
            out.append(group[0])
        else:
            counts["same_time_groups"] += 1
            if same_time == "drop":
                counts["same_time_rows_dropped"] += len(distinct)
            else:
                counts["same_time_rows_averaged"] += len(distinct)
                mean = np.mean(np.asarray(distinct), axis=0)
                out.append((group[0][0], group[0][1], *map(float, mean)))
        i = j + 1
    return out, counts


def split_at_gaps(traj: Trajectories, max_gap_s: float = FLIGHT_GAP_S,
                  min_points: int = MIN_POINTS_PER_TRAJECTORY) -> tuple[Trajectories, dict]:
    """Cut each trajectory where no detection came for more than `max_gap_s`: each part becomes a
    trajectory of its own (id "<id>/g<k>", time from its own first detection); parts with fewer
    than `min_points` detections are dropped. Returns (traj, info dict of counts)."""
    gap = np.zeros(traj.valid.shape, bool)
    gap[:, 1:] = traj.valid[:, 1:] & (np.diff(traj.t_s, axis=1) > max_gap_s)
    info = {"gaps": int(gap.sum()), "trajectories_cut": int(gap.any(1).sum()), "pieces": traj.n_trajectories,
            "pieces_dropped": 0, "points_dropped": 0}
    if not gap.any():
        return traj, info
    parts = []
    for i in range(traj.n_trajectories):          # host-side bookkeeping, once per data set
        piece = np.cumsum(gap[i])
        for k in range(int(piece[traj.valid[i]].max()) + 1):
            mask = traj.valid[i] & (piece == k)
            if mask.sum() < min_points:
                info["pieces_dropped"] += int(mask.any())
                info["points_dropped"] += int(mask.sum())
                continue
            parts.append((i, mask, f"{traj.traj_id[i]}/g{k}" if gap[i].any() else traj.traj_id[i]))
    if not parts:
        raise InputError(f"no part of any trajectory between gaps of more than {max_gap_s:g} s has "
                         f"{min_points} detections", file=traj.source)
    info["pieces"] = len(parts)
    return traj.pieces(parts), info


def _check_units(file: str, t_s, pos, valid, lines) -> None:
    pair = valid[:, 1:] & valid[:, :-1]
    dt = np.diff(t_s, axis=1)[pair]
    step = np.linalg.norm(np.diff(pos, axis=1), axis=-1)[pair]
    median_dt = float(np.median(dt))
    if median_dt > MAX_PLAUSIBLE_MEDIAN_DT_S:
        # A camera frame is 1-40 ms: which unit gives that?
        unit = min(((1e3, "milliseconds"), (1e6, "microseconds"), (1e9, "nanoseconds")),
                   key=lambda u: abs(math.log10(median_dt / u[0] / 0.008)))
        raise InputError(f"median time between detections is {median_dt:g}: t looks like {unit[1]}, "
                         f"expected seconds (divide t by {unit[0]:g})", file=file, line=int(lines[0, 1]), field="t")
    speed = float(np.median(step / dt))
    coords = pos[valid]
    extent = float(np.max(np.abs(coords)))
    if speed > MAX_PLAUSIBLE_MEDIAN_SPEED_MPS or extent > MAX_PLAUSIBLE_EXTENT_M:
        worst = np.unravel_index(np.argmax(np.where(valid, np.abs(pos).max(-1), -1)), valid.shape)
        raise InputError(f"positions look like millimetres, expected metres (median speed {speed:.4g} "
                         f"units/s, largest |coordinate| {extent:.4g}): divide x,y,z by 1000",
                         file=file, line=int(lines[worst]), field="x")
