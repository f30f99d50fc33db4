"""Human behaviour models from data: a player's throw distribution in seed 000 Table 1 form.

Estimates the Table 1 ranges (velocity, start and landing boxes) from recorded trajectories
(the `traj_id,t,x,y,z` CSV) or recorded ball states (`deepmind_ball_states`), merges rounds as
D_i = D_0 + dD_1 + ... (seed 000 C.3, Fig. 13), writes the result as a player model the throw
samplers load, and compares recorded states with Table 1's players and Table 9's distributions.
"""

from __future__ import annotations

import csv
import io
import dataclasses
import json
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from ttjax import constants
from ttjax.errors import InputError, read_json, read_text

# The 15 rows of seed 000 Table 1 / Table 9, in the table's order. Velocities are speeds toward
# the robot end as positive y (REFERENCE.md, "Ball tables"); x velocity is symmetric, |vx| <= max.
TABLE1_ROWS: tuple[str, ...] = (
    "min_z_velocity_mps", "max_z_velocity_mps", "max_x_velocity_mps",
    "min_y_velocity_mps", "max_y_velocity_mps",
    "x_start_min_m", "x_start_max_m", "y_start_min_m", "y_start_max_m",
    "z_start_min_m", "z_start_max_m",
    "x_land_min_m", "x_land_max_m", "y_land_min_m", "y_land_max_m",
)


# ------------------------------------------------------------------ the recorded throws
@dataclasses.dataclass(frozen=True)
class Throws:
    """Recorded throws toward the robot, one row each (world frame, REFERENCE.md).

    start_pos_m (N, 3): where the throw starts (just after the hit / first detection);
    start_vel_mps (N, 3): its velocity there (vel_y < 0 toward the robot);
    land_pos_m (N, 2): x, y of the first bounce on the robot half (NaN when it never lands there);
    round_index (N,): which D_i round each row came from (0 for D_0).
    """

    start_pos_m: np.ndarray
    start_vel_mps: np.ndarray
    land_pos_m: np.ndarray
    round_index: np.ndarray
    source: str = ""

    def __len__(self) -> int:
        return int(self.start_pos_m.shape[0])

    @property
    def lands_on_robot_half(self) -> np.ndarray:
        x, y = self.land_pos_m[:, 0], self.land_pos_m[:, 1]
        return (np.isfinite(x) & (np.abs(x) <= constants.TABLE_HALF_WIDTH_M)
                & (y <= 0.0) & (y >= -constants.TABLE_HALF_LENGTH_M))

    def subset(self, mask: np.ndarray) -> "Throws":
        return Throws(self.start_pos_m[mask], self.start_vel_mps[mask], self.land_pos_m[mask],
                      self.round_index[mask], self.source)

    def table1_features(self) -> np.ndarray:
        """(N, 7): vz, |vx|, speed toward the robot (-vy), start x, y, z, landing x, y."""
        v, p, l = self.start_vel_mps, self.start_pos_m, self.land_pos_m
        return np.column_stack([v[:, 2], np.abs(v[:, 0]), -v[:, 1], p[:, 0], p[:, 1], p[:, 2],
                                l[:, 0], l[:, 1]])


def merge(*rounds: Throws) -> Throws:
    """D_i = D_0 + dD_1 + ... + dD_i: the union of the rounds, each row tagged with its round."""
    if not rounds:
        raise InputError("merge needs at least one set of throws")
    tagged = [dataclasses.replace(r, round_index=np.full(len(r), i, np.int32)) for i, r in enumerate(rounds)]
    return Throws(np.concatenate([r.start_pos_m for r in tagged]),
                  np.concatenate([r.start_vel_mps for r in tagged]),
                  np.concatenate([r.land_pos_m for r in tagged]),
                  np.concatenate([r.round_index for r in tagged]),
                  source=" + ".join(r.source or f"D{i}" for i, r in enumerate(rounds)))


# ------------------------------------------------------------------ recorded ball states
_STATE_FIELDS = ("pos_x", "pos_y", "pos_z", "vel_x", "vel_y", "vel_z", "w_vel_x", "w_vel_y", "w_vel_z")


def load_ball_states(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a `deepmind_ball_states` JSON (a list of records) -> pos (N,3), vel (N,3), spin (N,3)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("ball-state file not found", file=str(path))
    records = read_json(path, what="ball-state file")
    if not isinstance(records, list):
        raise InputError("expected a JSON list of ball states", file=str(path), line=1)
    rows = np.empty((len(records), len(_STATE_FIELDS)), np.float64)
    for i, rec in enumerate(records):
        for j, key in enumerate(_STATE_FIELDS):
            value = rec.get(key) if isinstance(rec, dict) else None
            if not isinstance(value, (int, float)) or not np.isfinite(value):
                raise InputError(f"record {i} has no finite number", file=str(path), field=key)
            rows[i, j] = value
    return rows[:, 0:3], rows[:, 3:6], rows[:, 6:9]


def landing_points(pos_m, vel_mps, spin_radps, ball_model=None, horizon_s: float = 1.5,
                   dt_s: float = 0.002) -> np.ndarray:
    """First bounce on the robot half (x, y) of each state, flown with `ttjax.ball`; NaN if none.

    A serve bounces on the server's half first: the table impact model carries it on, so its
    landing is the first bounce at y < 0. `ball_model` is a `(BallModel, BallParams)` pair (for
    example `ttjax.ball.load_model` of the file `ttjax sysid` writes); default: seed 000 C.4.
    """
    import jax
    import jax.numpy as jnp

    from ttjax import ball

    model, params = ball_model if ball_model is not None else ball.isr_model()
    n_steps = int(round(horizon_s / dt_s))

    @jax.jit
    def first_robot_bounce(pos, vel, spin):
        def one(p, v, w):
            _, events = ball.rollout(model, params, ball.BallState(p, v, w), n_steps, dt_s)
            on_robot_half = events.table_bounce & (events.table_bounce_pos[:, 1] < 0.0)
            idx = jnp.argmax(on_robot_half)
            hit = on_robot_half[idx]
            return jnp.where(hit, events.table_bounce_pos[idx, :2], jnp.nan)
        return jax.vmap(one)(pos, vel, spin)

    # Pad to a power of two so batches of varying size reuse a few compiled shapes.
    n = len(pos_m)
    size = max(64, 1 << max(n - 1, 0).bit_length())
    pad = lambda a: jnp.asarray(np.concatenate([np.asarray(a, np.float32),  # noqa: E731
                                                np.tile(np.asarray(a, np.float32)[:1], (size - n, 1))]))
    if n == 0:
        return np.zeros((0, 2))
    return np.asarray(first_robot_bounce(pad(pos_m), pad(vel_mps), pad(spin_radps)), np.float64)[:n]


def throws_from_ball_states(path: str | Path, ball_model=None, source: str | None = None) -> Throws:
    """The incoming balls (vel_y < 0) of a ball-state file as throws, landings flown by `ttjax.ball`."""
    pos, vel, spin = load_ball_states(path)
    incoming = vel[:, 1] < 0.0
    pos, vel, spin = pos[incoming], vel[incoming], spin[incoming]
    land = landing_points(pos, vel, spin, ball_model)
    return Throws(pos, vel, land, np.zeros(len(pos), np.int32), source or Path(path).stem)


# ------------------------------------------------------------------ recorded trajectories
def read_trajectories(path: str | Path) -> dict[int, np.ndarray]:
    """The `traj_id,t,x,y,z` CSV -> {traj_id: (n, 4) array of t, x, y, z}, rows in time order."""
    path = Path(path)
    if not path.is_file():
        raise InputError("trajectory file not found", file=str(path))
    out: dict[int, list] = {}
    with io.StringIO(read_text(path, what="trajectory CSV"), newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None or [h.strip() for h in header] != ["traj_id", "t", "x", "y", "z"]:
            raise InputError("header must be traj_id,t,x,y,z", file=str(path), line=1)
        for line_no, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != 5:
                raise InputError(f"expected 5 columns, got {len(row)}", file=str(path), line=line_no)
            try:
                tid = int(row[0])
                vals = [float(v) for v in row[1:]]
            except ValueError:
                raise InputError(f"not a number in {row!r}", file=str(path), line=line_no) from None
            if not all(np.isfinite(vals)):
                raise InputError("non-finite value", file=str(path), line=line_no)
            out.setdefault(tid, []).append(vals)
    if not out:
        raise InputError("no trajectories", file=str(path))
    arrays = {}
    for tid, rows in out.items():
        a = np.asarray(rows, np.float64)
        if np.any(np.diff(a[:, 0]) <= 0):
            raise InputError(f"trajectory {tid}: times not increasing", file=str(path), field="t")
        arrays[tid] = a
    return arrays


def _robust_polyfit(t, y, degree, threshold_m, iterations=4):
    """Least-squares polynomial that ignores detections far off it (a detector's false hits)."""
    keep = np.ones(len(t), bool)
    coef = np.polyfit(t, y, degree)
    for _ in range(iterations):
        res = np.abs(np.polyval(coef, t) - y)
        new_keep = res < max(threshold_m, 3.0 * np.median(res[keep]) * 1.4826)
        if new_keep.sum() <= degree + 2 or np.array_equal(new_keep, keep):
            break
        keep = new_keep
        coef = np.polyfit(t[keep], y[keep], degree)
    return coef, keep


def _isolated_outliers(t, xyz, threshold_m):
    """Detections far from the line through their neighbours (a false hit between true ones).

    The worst point is dropped first and the test repeated, since a false hit also pulls its
    neighbours' chords off; the ends are tested against the line through the next two points.
    """
    keep = np.arange(len(t))
    while len(keep) > 4:
        tk, pk = t[keep], xyz[keep]
        w_mid = (tk[1:-1] - tk[:-2]) / (tk[2:] - tk[:-2])
        mid = pk[:-2] + w_mid[:, None] * (pk[2:] - pk[:-2])
        first = pk[1] + (tk[0] - tk[1]) / (tk[2] - tk[1]) * (pk[2] - pk[1])
        last = pk[-2] + (tk[-1] - tk[-2]) / (tk[-2] - tk[-3]) * (pk[-2] - pk[-3])
        err = np.linalg.norm(np.vstack([first, mid, last]) - pk, axis=1)
        worst = int(np.argmax(err))
        if err[worst] <= threshold_m:
            break
        keep = np.delete(keep, worst)
    bad = np.ones(len(t), bool)
    bad[keep] = False
    return bad


def throw_from_trajectory(traj: np.ndarray, outlier_m: float = 0.03) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(start_pos (3,), start_vel (3,), landing (2,)) of one trajectory, or None if it has no bounce.

    The flight before the first bounce on the robot half is fitted per axis by a robust cubic
    (drag makes the deceleration vary along the flight; a cubic follows it to well under a
    millimetre over 0.5 s); the start is that fit at the first detection, the landing the fit
    where the ball's centre comes down to one radius above the table.
    """
    t, xyz = traj[:, 0] - traj[0, 0], traj[:, 1:4]
    z = xyz[:, 2]
    near_table = (z < 0.15) & (xyz[:, 1] < 0.0)
    if not near_table.any() or len(t) < 8:
        return None
    # The bounce is the lowest point of the first dip on the robot half; a false detection can
    # also sit low, so take the dip that the following detections climb out of.
    candidates = np.flatnonzero(near_table)
    bounce_idx = None
    for i in candidates:
        after = z[i + 1:i + 4]
        before = z[max(i - 3, 0):i]
        if len(after) >= 2 and len(before) >= 2 and np.median(after) > z[i] and np.median(before) > z[i]:
            bounce_idx = i
            break
    if bounce_idx is None or bounce_idx < 6:
        return None
    pre = np.arange(bounce_idx - 1)
    pre = pre[~_isolated_outliers(t[pre], xyz[pre], outlier_m)]
    pre = np.append(pre, [bounce_idx - 1, bounce_idx])
    fits = []
    for axis in range(3):
        coef, _ = _robust_polyfit(t[pre], xyz[pre, axis], 3, outlier_m)
        fits.append(coef)
    # Contact: ball centre at one radius above the surface; root nearest the dip.
    zc = fits[2].copy()
    zc[-1] -= constants.BALL_RADIUS_M
    roots = np.roots(zc)
    real = roots[np.abs(roots.imag) < 1e-9].real
    if real.size == 0:
        return None
    t_land = real[np.argmin(np.abs(real - t[bounce_idx]))]
    if abs(t_land - t[bounce_idx]) > 0.05:
        return None
    start = np.array([np.polyval(c, 0.0) for c in fits])
    vel = np.array([np.polyval(np.polyder(c), 0.0) for c in fits])
    land = np.array([np.polyval(fits[0], t_land), np.polyval(fits[1], t_land)])
    return start, vel, land


def throws_from_trajectories(path: str | Path, source: str | None = None) -> Throws:
    """Every trajectory of a CSV with a bounce on the robot half, as a throw (others skipped)."""
    starts, vels, lands = [], [], []
    for _, traj in sorted(read_trajectories(path).items()):
        got = throw_from_trajectory(traj)
        if got is None:
            continue
        s, v, l = got
        starts.append(s)
        vels.append(v)
        lands.append(l)
    if not starts:
        raise InputError("no trajectory has a bounce on the robot half", file=str(path))
    return Throws(np.array(starts), np.array(vels), np.array(lands), np.zeros(len(starts), np.int32),
                  source or Path(path).stem)


# ------------------------------------------------------------------ Table 1 estimate
def estimate(throws: Throws, coverage: float = 0.98) -> dict[str, float]:
    """Seed 000 Table 1 ranges of the throws that land on the robot half.

    `coverage` is the central fraction each range keeps (0.98: 1st to 99th percentile), so a few
    mistracked balls do not set the box; 1.0 gives the plain min and max.
    """
    if not 0.0 < coverage <= 1.0:
        raise InputError(f"must be in (0, 1], got {coverage}", field="coverage")
    good = throws.subset(throws.lands_on_robot_half)
    if len(good) < 2:
        raise InputError(f"{len(good)} throws land on the robot half; need at least 2", field="throws")
    lo_q, hi_q = 50.0 * (1.0 - coverage), 100.0 - 50.0 * (1.0 - coverage)
    f = good.table1_features()
    lo = np.percentile(f, lo_q, axis=0)
    hi = np.percentile(f, hi_q, axis=0)
    vz, vx_abs, vy, sx, sy, sz, lx, ly = range(8)
    ranges = {
        "min_z_velocity_mps": lo[vz], "max_z_velocity_mps": hi[vz],
        "max_x_velocity_mps": hi[vx_abs],
        "min_y_velocity_mps": lo[vy], "max_y_velocity_mps": hi[vy],
        "x_start_min_m": lo[sx], "x_start_max_m": hi[sx],
        "y_start_min_m": lo[sy], "y_start_max_m": hi[sy],
        "z_start_min_m": lo[sz], "z_start_max_m": hi[sz],
        "x_land_min_m": lo[lx], "x_land_max_m": hi[lx],
        "y_land_min_m": lo[ly], "y_land_max_m": hi[ly],
    }
    return {k: float(v) for k, v in ranges.items()}


def inside(throws: Throws, ranges: Mapping[str, float]) -> np.ndarray:
    """(N,) bool: the throw lies inside every range of a Table 1-form distribution."""
    f = throws.table1_features()
    r = ranges
    checks = [
        (f[:, 0] >= r["min_z_velocity_mps"]) & (f[:, 0] <= r["max_z_velocity_mps"]),
        f[:, 1] <= r["max_x_velocity_mps"],
        (f[:, 2] >= r["min_y_velocity_mps"]) & (f[:, 2] <= r["max_y_velocity_mps"]),
        (f[:, 3] >= r["x_start_min_m"]) & (f[:, 3] <= r["x_start_max_m"]),
        (f[:, 4] >= r["y_start_min_m"]) & (f[:, 4] <= r["y_start_max_m"]),
        (f[:, 5] >= r["z_start_min_m"]) & (f[:, 5] <= r["z_start_max_m"]),
        (f[:, 6] >= r["x_land_min_m"]) & (f[:, 6] <= r["x_land_max_m"]),
        (f[:, 7] >= r["y_land_min_m"]) & (f[:, 7] <= r["y_land_max_m"]),
    ]
    with np.errstate(invalid="ignore"):
        return np.logical_and.reduce(checks)


# ------------------------------------------------------------------ player model files
def player_model_document(player: str, rounds: Sequence[Mapping[str, float]],
                          provenance: Sequence[str] = ()) -> dict:
    """A ball-tables document (the layout of `ttjax/data/ball_tables.yaml`) for one player.

    Round i's model is `<player>_M<i>`, estimated from that round's throws dD_i; the mixture
    `<player>_D<i>` is M_0 .. M_i with equal weight per round (seed 000 Fig. 13), so the
    throw samplers load it the same way as the seed's own players.
    """
    if not rounds:
        raise InputError("a player model needs at least one round", field="rounds")
    dists = {}
    for i, r in enumerate(rounds):
        missing = [k for k in TABLE1_ROWS if k not in r]
        if missing:
            raise InputError(f"round {i} lacks {missing[0]}", field=f"{player}_M{i}")
        dists[f"{player}_M{i}"] = {k: round(float(r[k]), 4) for k in TABLE1_ROWS}
    mixtures = {f"{player}_D{i}": [f"{player}_M{j}" for j in range(i + 1)] for i in range(1, len(rounds))}
    # `components` is the current model D_n (every round, equal weight) for
    # `samplers.distribution_from_file`; `distributions`/`mixtures` name each round for
    # `samplers.distribution(name, path)`, as in the seed's table file.
    doc = {"rows": list(TABLE1_ROWS), "components": [dict(d) for d in dists.values()], "distributions": dists}
    if mixtures:
        doc["mixtures"] = mixtures
    if provenance:
        doc["provenance"] = list(provenance)
    return doc


def write_player_model(path: str | Path, player: str, rounds: Sequence[Mapping[str, float]],
                       provenance: Sequence[str] = ()) -> Path:
    """Write `player_model_document(...)` as YAML (atomically); returns the path."""
    import yaml

    from ttjax.runs import atomic_write_text

    doc = player_model_document(player, rounds, provenance)
    header = ("# Player model estimated from recorded data by ttjax.human_models (seed 000 Table 1\n"
              "# form; velocities toward the robot positive for y, |vx| <= max, m and m/s).\n")
    atomic_write_text(path, header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=200))
    return Path(path)


def read_player_model(path: str | Path) -> dict:
    """A ball-tables YAML -> {name: ranges} of its distributions (each with all 15 Table 1 rows)."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise InputError("player model not found", file=str(path))
    try:
        doc = yaml.safe_load(read_text(path, what="player model")) or {}
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        raise InputError(f"not valid YAML ({getattr(err, 'problem', err)})", file=str(path),
                         line=(mark.line + 1) if mark else None) from None
    dists = doc.get("distributions") if isinstance(doc, dict) else None
    if not isinstance(dists, dict) or not dists:
        raise InputError("no 'distributions' mapping", file=str(path), field="distributions")
    for name, r in dists.items():
        if not isinstance(r, dict):
            raise InputError("must be a mapping of Table 1 rows", file=str(path), field=f"distributions.{name}")
        for k in TABLE1_ROWS:
            if not isinstance(r.get(k), (int, float)):
                raise InputError("missing or not a number", file=str(path), field=f"distributions.{name}.{k}")
    return {name: {k: float(r[k]) for k in TABLE1_ROWS} for name, r in dists.items()}


def seed_tables() -> dict:
    """Seed 000 Table 1 (five players, M0-M2) and Table 9 distributions from the project's table file."""
    return read_player_model(Path(__file__).parent / "data" / "ball_tables.yaml")


# ------------------------------------------------------------------ comparison with the seed
_FEATURES = (  # (label, feature column of Throws.table1_features, Table 1 lo row, hi row)
    ("z velocity (m/s)", 0, "min_z_velocity_mps", "max_z_velocity_mps"),
    ("|x velocity| (m/s)", 1, None, "max_x_velocity_mps"),
    ("y speed toward robot (m/s)", 2, "min_y_velocity_mps", "max_y_velocity_mps"),
    ("x start (m)", 3, "x_start_min_m", "x_start_max_m"),
    ("y start (m)", 4, "y_start_min_m", "y_start_max_m"),
    ("z start (m)", 5, "z_start_min_m", "z_start_max_m"),
    ("x land (m)", 6, "x_land_min_m", "x_land_max_m"),
    ("y land (m)", 7, "y_land_min_m", "y_land_max_m"),
)


def compare(datasets: Mapping[str, Throws], tables: Mapping[str, Mapping[str, float]] | None = None,
            coverage: float = 0.98) -> dict:
    """How recorded throws compare with seed distributions.

    Returns {"estimates": {dataset: Table 1 ranges}, "inside": {dataset: {distribution: share
    of the dataset's throws inside the whole box}}, "inside_by_feature": {dataset:
    {distribution: {feature: share}}}, "n": {dataset: (all, landing on robot half)}}.
    """
    tables = dict(seed_tables() if tables is None else tables)
    out = {"coverage": coverage, "estimates": {}, "inside": {}, "inside_by_feature": {}, "n": {}}
    for name, throws in datasets.items():
        good = throws.subset(throws.lands_on_robot_half)
        out["n"][name] = [len(throws), len(good)]
        out["estimates"][name] = estimate(throws, coverage)
        # Shares are of all incoming throws: a throw that misses the robot half is outside
        # every Table 1 box, which is itself part of how a real player differs.
        f = throws.table1_features()
        out["inside"][name] = {d: float(inside(throws, r).mean()) for d, r in tables.items()}
        by_feat = {}
        for d, r in tables.items():
            shares = {}
            with np.errstate(invalid="ignore"):
                for label, col, lo, hi in _FEATURES:
                    ok = f[:, col] <= r[hi]
                    if lo is not None:
                        ok &= f[:, col] >= r[lo]
                    shares[label] = float(ok.mean())
            by_feat[d] = shares
        out["inside_by_feature"][name] = by_feat
    return out


def comparison_markdown(result: Mapping) -> str:
    """Two tables: the recorded data in Table 1 form beside S2R-Oracle, and box coverage."""
    tables = seed_tables()
    names = list(result["estimates"])
    lines = [f"## Recorded throws in seed 000 Table 1 form ({100 * result['coverage']:.0f}% central range)",
             "", "| row | " + " | ".join(names) + " | S2R-Oracle (Table 9) |",
             "|---|" + "---|" * (len(names) + 1)]
    for row in TABLE1_ROWS:
        vals = [f"{result['estimates'][n][row]:.2f}" for n in names]
        lines.append(f"| {row} | " + " | ".join(vals) + f" | {tables['s2r_oracle'][row]:.2f} |")
    lines += ["", "throws (incoming / landing on the robot half): "
              + ", ".join(f"{n} {a}/{b}" for n, (a, b) in result["n"].items()), ""]
    lines += ["## Share of recorded incoming throws inside each distribution's box (all 15 ranges)",
              "", "| distribution | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for d in result["inside"][names[0]]:
        lines.append(f"| {d} | " + " | ".join(f"{100 * result['inside'][n][d]:.1f}%" for n in names) + " |")
    lines += ["", "## Per-feature share inside the range (first dataset: " + names[0] + ")", "",
              "| distribution | " + " | ".join(lbl for lbl, *_ in _FEATURES) + " |",
              "|---|" + "---|" * len(_FEATURES)]
    for d, shares in result["inside_by_feature"][names[0]].items():
        lines.append(f"| {d} | " + " | ".join(f"{100 * shares[lbl]:.0f}%" for lbl, *_ in _FEATURES) + " |")
    return "\n".join(lines) + "\n"


def comparison_figure(datasets: Mapping[str, Throws], path: str | Path,
                      tables: Mapping[str, Mapping[str, float]] | None = None) -> Path:
    """PNG: per Table 1 quantity, the recorded data's histogram over every distribution's range."""
    from ttjax.runs import plt, save_figure

    pyplot = plt()
    tables = dict(seed_tables() if tables is None else tables)
    fig, axes = pyplot.subplots(2, 4, figsize=(18, 9))
    colors = pyplot.rcParams["axes.prop_cycle"].by_key()["color"]
    names = list(tables)
    for ax, (label, col, lo, hi) in zip(axes.ravel(), _FEATURES):
        top = 0.0
        for k, (dname, throws) in enumerate(datasets.items()):
            v = throws.table1_features()[:, col]
            v = v[np.isfinite(v)]
            dens, edges = np.histogram(v, bins=50, density=True)
            ax.stairs(dens, edges, label=f"{dname} (n={len(v)})", color=colors[k % len(colors)], lw=1.5)
            top = max(top, dens.max())
        # Each distribution's range as a bar under the histograms, one row each.
        for j, dname in enumerate(names):
            r = tables[dname]
            a = r[lo] if lo is not None else 0.0
            b = r[hi]
            y = -(j + 1) * top / (len(names) + 1) * 0.9
            ax.plot([a, b], [y, y], color="0.35" if "_M" in dname else "tab:red", lw=2)
            ax.text(b, y, f" {dname}", fontsize=5, va="center")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_title(label, fontsize=10)
        ax.set_yticks([])
    axes[0, 0].legend(fontsize=7, loc="upper left")
    fig.suptitle("Recorded throws vs seed 000 Table 1 (grey: players' M0-M2) and Table 9 (red)")
    fig.tight_layout()
    save_figure(fig, path)
    return Path(path)
