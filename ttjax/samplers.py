"""Ball throw samplers: the seed 000 Table 1 / Table 9 distributions, their mixtures, and recorded throws.

A throw draws a start point, a landing point on the robot half and a y speed, then solves the
launch velocity under the current ball model (`ttjax.ball`) so that the ball lands there.

How a table throw is drawn (vectorized, fixed shapes):
1. K candidates: start uniform in the start box, landing uniform in the landing box (kept
   `LAND_MARGIN_M` inside it and the table), the speed
   toward the robot uniform in [min, max y velocity] (a distribution that is a mixture first
   picks its component per candidate, with equal weight per round, seed 000 Fig. 13).
2. A cheap screen (drag along the track, no drag vertically) predicts vx, vz and the height at
   the net; candidates outside the velocity ranges, into the net, or starting inside the table
   are dropped. The first `n_solve` survivors are solved exactly.
3. Solve: unknowns (vx, vz, time of flight T) with vy fixed to the drawn speed; the flight is
   `N_FLIGHT_STEPS` steps of T/N of `ttjax.ball.fly` (the model's own flight terms and
   integrator, no contacts), Newton on the landing residual with a 3x3 Jacobian (`jax.jacfwd`).
4. Check the solved throw: finite, converged, vx and vz inside the ranges, no bounce or net hit
   before the landing. The first valid one is the throw; `rejected` counts the candidates passed
   over, and `valid` is False only when all K failed (then the env treats it as a dead episode).

Spin: the seed's tables give none, and a throw carries none unless `sample_throw` gets a
`SpinDistribution` (then each candidate draws its spin from it before the solve, so a model with
Magnus aims the spinning ball). The distributions are in `ttjax/data/spin_tables.yaml`, drawn from
DeepMind's recorded ball states (experiments/human_models/spin_from_deepmind.py), not from the
players; `ball_tables.yaml`'s `spin:` section says which one each throw distribution carries
(`player_spin`), 'none' turns spin off.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np
import yaml
from flax import struct

from ttjax import constants
from ttjax.config import load_yaml
from ttjax.errors import InputError

TABLES_PATH = Path(__file__).resolve().parent / "data" / "ball_tables.yaml"
SPIN_TABLES_PATH = Path(__file__).resolve().parent / "data" / "spin_tables.yaml"
NO_SPIN = "none"

# Rows of seed 000 Table 1 / Table 9 (the keys of ball_tables.yaml and ttjax.human_models).
ROWS = ("min_z_velocity_mps", "max_z_velocity_mps", "max_x_velocity_mps",
        "min_y_velocity_mps", "max_y_velocity_mps",
        "x_start_min_m", "x_start_max_m", "y_start_min_m", "y_start_max_m",
        "z_start_min_m", "z_start_max_m",
        "x_land_min_m", "x_land_max_m", "y_land_min_m", "y_land_max_m")

N_FLIGHT_STEPS = 48        # steps of T/N in the launch solve (landing error vs. the env step: see tests)
NEWTON_ITERS = 4           # from the screen's guess, the residual is < 0.1 mm after 3
LAND_HEIGHT_M = constants.BALL_RADIUS_M  # ball centre at contact height: the landing point
CONVERGED_M = 2e-3
# Aim points keep this far inside the landing box (and the table): the solve's step (T/N) and
# the env's physics step integrate a few mm apart, which must not carry a landing outside.
LAND_MARGIN_M = 0.01


@struct.dataclass
class ThrowBoxes:
    """One or more Table-1-form boxes stacked on a leading axis (M,), equal weight each."""

    start_lo_m: jax.Array   # (M, 3)
    start_hi_m: jax.Array   # (M, 3)
    land_lo_m: jax.Array    # (M, 2) x, y on the robot half
    land_hi_m: jax.Array    # (M, 2)
    speed_y_lo_mps: jax.Array   # (M,) speed toward the robot (world vel_y = -speed)
    speed_y_hi_mps: jax.Array   # (M,)
    vx_max_mps: jax.Array   # (M,) |vx| <= max
    vz_lo_mps: jax.Array    # (M,)
    vz_hi_mps: jax.Array    # (M,)

    @property
    def n_components(self) -> int:
        return self.start_lo_m.shape[0]


@struct.dataclass
class Throw:
    """A solved throw: the ball's launch state and what was aimed at."""

    pos_m: jax.Array        # (3,)
    vel_mps: jax.Array      # (3,)
    spin_radps: jax.Array   # (3,)
    land_target_m: jax.Array  # (2,) x, y aimed at (NaN-free; recorded throws give their start x, y)
    valid: jax.Array        # bool: solved, inside the ranges, clears the net
    rejected: jax.Array     # int32: candidates passed over before this one
    component: jax.Array    # int32: mixture component (round) it was drawn from


@struct.dataclass
class SpinDistribution:
    """A spin distribution of spin_tables.yaml: per-component quantiles joined by a Gaussian copula.
    A draw: z ~ N(0, R) (R = chol chol^T), u = Phi(z), w_i = Q_i(u_i), piecewise linear in the levels."""

    levels: jax.Array            # (L,) increasing probabilities from 0 to 1
    quantiles_radps: jax.Array   # (L, 3) world-frame spin quantiles per component
    chol: jax.Array              # (3, 3) lower Cholesky factor of the normal-score correlation


@struct.dataclass
class RecordedThrows:
    """Recorded ball states coming to the robot (vel_y < 0), drawn uniformly."""

    pos_m: jax.Array        # (N, 3)
    vel_mps: jax.Array      # (N, 3)
    spin_radps: jax.Array   # (N, 3)


# ------------------------------------------------------------------ tables as data
def load_tables(path: str | Path | None = None) -> dict:
    """The raw `ball_tables.yaml`: {'distributions': {name: {row: value}}, 'mixtures': {...}, 'spin': {...}}."""
    path = Path(path) if path is not None else TABLES_PATH
    if not path.is_file():
        raise InputError("ball table file not found", file=str(path))
    data = yaml.safe_load(path.read_text()) or {}
    dists = data.get("distributions")
    if not isinstance(dists, dict) or not dists:
        raise InputError("missing mapping 'distributions'", file=str(path), field="distributions")
    for name, row in dists.items():
        _check_ranges(row, file=str(path), field=f"distributions.{name}")
    return {"distributions": dists, "mixtures": data.get("mixtures") or {}, "spin": data.get("spin") or {}}


def names(path: str | Path | None = None) -> list[str]:
    """Every distribution and mixture name the tables define."""
    t = load_tables(path)
    return sorted(t["distributions"]) + sorted(t["mixtures"])


def _check_ranges(row, *, file=None, field=None):
    if not isinstance(row, Mapping):
        raise InputError("must be a mapping of the 15 Table 1 rows", file=file, field=field)
    missing = [r for r in ROWS if r not in row]
    if missing:
        raise InputError(f"missing rows {missing}", file=file, field=field)
    for r in ROWS:
        if not isinstance(row[r], (int, float)) or not np.isfinite(row[r]):
            raise InputError(f"must be a finite number, got {row[r]!r}", file=file, field=f"{field}.{r}")
    for lo, hi in (("min_z_velocity_mps", "max_z_velocity_mps"), ("min_y_velocity_mps", "max_y_velocity_mps"),
                   ("x_start_min_m", "x_start_max_m"), ("y_start_min_m", "y_start_max_m"),
                   ("z_start_min_m", "z_start_max_m"), ("x_land_min_m", "x_land_max_m"),
                   ("y_land_min_m", "y_land_max_m")):
        if row[lo] > row[hi]:
            raise InputError(f"{lo} {row[lo]} > {hi} {row[hi]}", file=file, field=field)
    if row["min_y_velocity_mps"] <= 0:
        raise InputError("min_y_velocity_mps must be > 0 (speed toward the robot)", file=file, field=field)
    if row["y_land_max_m"] >= 0 or row["y_start_min_m"] <= 0:
        raise InputError("starts need y > 0 and landings y < 0", file=file, field=field)


def boxes_from_ranges(rows: list[Mapping[str, float]]) -> ThrowBoxes:
    """Stack Table-1-form range dicts (one per mixture component) into `ThrowBoxes`."""
    for i, r in enumerate(rows):
        _check_ranges(r, field=f"component {i}")
    a = lambda key: jnp.asarray([float(r[key]) for r in rows], jnp.float32)  # noqa: E731
    return ThrowBoxes(
        start_lo_m=jnp.stack([a("x_start_min_m"), a("y_start_min_m"), a("z_start_min_m")], -1),
        start_hi_m=jnp.stack([a("x_start_max_m"), a("y_start_max_m"), a("z_start_max_m")], -1),
        land_lo_m=jnp.stack([a("x_land_min_m"), a("y_land_min_m")], -1),
        land_hi_m=jnp.stack([a("x_land_max_m"), a("y_land_max_m")], -1),
        speed_y_lo_mps=a("min_y_velocity_mps"), speed_y_hi_mps=a("max_y_velocity_mps"),
        vx_max_mps=a("max_x_velocity_mps"),
        vz_lo_mps=a("min_z_velocity_mps"), vz_hi_mps=a("max_z_velocity_mps"))


def distribution(name: str | list[str], path: str | Path | None = None) -> ThrowBoxes:
    """A named Table 1 / Table 9 distribution, a named mixture, or a list of names (a mixture).

    Mixtures follow seed 000 Fig. 13: D_i = D_0 + dD_1 + ... + dD_i, one component per round,
    equal weight per round.
    """
    tables = load_tables(path)
    dists, mixes = tables["distributions"], tables["mixtures"]
    parts = [name] if isinstance(name, str) else list(name)
    expanded: list[str] = []
    for p in parts:
        if p in mixes:
            expanded.extend(mixes[p])
        elif p in dists:
            expanded.append(p)
        else:
            raise InputError(f"unknown ball distribution {p!r} (known: {', '.join(sorted(dists) + sorted(mixes))})",
                             file=str(path or TABLES_PATH), field="ball_distribution")
    for p in expanded:
        if p not in dists:
            raise InputError(f"mixture names unknown distribution {p!r}", file=str(path or TABLES_PATH),
                             field="mixtures")
    return boxes_from_ranges([dists[p] for p in expanded])


def distribution_from_file(path: str | Path) -> ThrowBoxes:
    """A player model written by `ttjax.human_models` (JSON or YAML of the 15 rows, or a list of them)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("ball distribution file not found", file=str(path))
    text = path.read_text()
    try:
        data = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as err:
        raise InputError(f"cannot parse ({err.__class__.__name__})", file=str(path)) from None
    if isinstance(data, Mapping) and "components" in data:
        data = data["components"]
    if isinstance(data, Mapping) and "ranges" in data:
        data = data["ranges"]
    rows = data if isinstance(data, list) else [data]
    for i, r in enumerate(rows):
        _check_ranges(r, file=str(path), field=f"components[{i}]" if len(rows) > 1 else None)
    return boxes_from_ranges(rows)


# ------------------------------------------------------------------ spin
def load_spin_tables(path: str | Path | None = None) -> dict:
    """The raw `spin_tables.yaml` (its `levels` and `distributions`), checked."""
    path = Path(path) if path is not None else SPIN_TABLES_PATH
    data = load_yaml(path)
    levels = data.get("levels")
    if not isinstance(levels, list) or len(levels) < 2 or levels[0] != 0 or levels[-1] != 1 \
            or any(not isinstance(x, (int, float)) for x in levels) or np.any(np.diff(levels) <= 0):
        raise InputError("must be increasing probabilities from 0 to 1", file=str(path), field="levels")
    dists = data.get("distributions")
    if not isinstance(dists, dict) or not dists:
        raise InputError("missing mapping 'distributions'", file=str(path), field="distributions")
    for name, d in dists.items():
        where = f"distributions.{name}"
        q = d.get("quantiles_radps") if isinstance(d, Mapping) else None
        if not isinstance(q, Mapping) or any(not isinstance(q.get(c), list) or len(q[c]) != len(levels)
                                             or np.any(np.diff(np.asarray(q[c], float)) < 0) for c in "xyz"):
            raise InputError(f"needs x, y, z lists of {len(levels)} non-decreasing quantiles", file=str(path),
                             field=f"{where}.quantiles_radps")
        corr = np.asarray(d.get("normal_score_correlation", np.eye(3)), float)
        if corr.shape != (3, 3) or not np.allclose(corr, corr.T) or np.any(np.linalg.eigvalsh(corr) <= 0):
            raise InputError("must be a symmetric positive-definite 3x3 matrix", file=str(path),
                             field=f"{where}.normal_score_correlation")
    return {"levels": levels, "distributions": dists}


def spin_names(path: str | Path | None = None) -> list[str]:
    """Every spin distribution name (plus 'none')."""
    return [NO_SPIN] + sorted(load_spin_tables(path)["distributions"])


def spin_distribution(name: str, path: str | Path | None = None) -> SpinDistribution | None:
    """A named spin distribution of spin_tables.yaml; None for 'none' (no spin)."""
    if name == NO_SPIN:
        return None
    t = load_spin_tables(path)
    if name not in t["distributions"]:
        raise InputError(f"unknown spin distribution {name!r} (known: {', '.join(spin_names(path))})",
                         file=str(path or SPIN_TABLES_PATH), field="spin")
    d = t["distributions"][name]
    q = np.stack([np.asarray(d["quantiles_radps"][c], np.float64) for c in "xyz"], -1)
    corr = np.asarray(d.get("normal_score_correlation", np.eye(3)), np.float64)
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return SpinDistribution(levels=f(t["levels"]), quantiles_radps=f(q), chol=f(np.linalg.cholesky(corr)))


def player_model_spin(path: str | Path) -> SpinDistribution | None:
    """The spin a player-model file carries under `spin_distribution:` (spin_tables.yaml's form at its
    `levels`: per-component quantiles, the normal scores' correlation; `ttjax isr2` writes it from the
    spins its ball identification fitted to the throws seen); None where the file has none."""
    path = Path(path)
    data = load_yaml(path)
    d = data.get("spin_distribution")
    if d is None:
        return None
    levels = load_spin_tables()["levels"]
    q = d.get("quantiles_radps") if isinstance(d, Mapping) else None
    if not isinstance(q, Mapping) or any(not isinstance(q.get(c), list) or len(q[c]) != len(levels)
                                         or np.any(np.diff(np.asarray(q[c], float)) < 0) for c in "xyz"):
        raise InputError(f"needs x, y, z lists of {len(levels)} non-decreasing quantiles", file=str(path),
                         field="spin_distribution.quantiles_radps")
    corr = np.asarray(d.get("normal_score_correlation", np.eye(3)), float)
    if corr.shape != (3, 3) or not np.allclose(corr, corr.T) or np.any(np.linalg.eigvalsh(corr) <= 0):
        raise InputError("must be a symmetric positive-definite 3x3 matrix", file=str(path),
                         field="spin_distribution.normal_score_correlation")
    qs = np.stack([np.asarray(q[c], np.float64) for c in "xyz"], -1)
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return SpinDistribution(levels=f(levels), quantiles_radps=f(qs), chol=f(np.linalg.cholesky(corr)))


def player_spin(name: str | list[str], path: str | Path | None = None) -> str:
    """The spin distribution name `ball_tables.yaml`'s `spin:` section gives the throw distribution
    `name` (a distribution or mixture; a list: its first entry), else that section's `default`, else 'none'."""
    path = Path(path) if path is not None else TABLES_PATH
    section = load_tables(path)["spin"]
    if not isinstance(section, Mapping):
        raise InputError("must be a mapping of distribution name to spin distribution", file=str(path), field="spin")
    first = name if isinstance(name, str) else (list(name) or [""])[0]
    value = section.get(first, section.get("default", NO_SPIN))
    if not isinstance(value, str):
        raise InputError(f"must be a spin distribution name, got {value!r}", file=str(path), field=f"spin.{first}")
    return value


def sample_spin(key, dist: SpinDistribution, shape: tuple = ()) -> jax.Array:
    """Spins (*shape, 3) rad/s drawn from `dist` (see SpinDistribution)."""
    z = jax.random.normal(key, shape + (3,), jnp.float32) @ dist.chol.T
    u = jax.scipy.stats.norm.cdf(z)
    return jnp.stack([jnp.interp(u[..., i], dist.levels, dist.quantiles_radps[:, i]) for i in range(3)], -1)


# ------------------------------------------------------------------ the launch solve
def _drag_kd(params) -> jax.Array:
    return jnp.asarray(getattr(params, "drag_kd_per_m", 0.0), jnp.float32)


def _gravity(params) -> jax.Array:
    return jnp.asarray(getattr(params, "gravity_mps2", constants.GRAVITY_MPS2), jnp.float32)


def _screen(params, start, land_xy, speed_y):
    """Drag-along-track guess of (vx, vz, T) and the height at the net plane (closed form)."""
    kd = jnp.maximum(_drag_kd(params), 1e-6)
    g = _gravity(params)
    dx, dy = land_xy[0] - start[0], start[1] - land_xy[1]
    dist = jnp.sqrt(dx * dx + dy * dy)
    v_track = speed_y * dist / jnp.maximum(dy, 1e-3)
    time_to = lambda s: jnp.expm1(kd * s) / (kd * v_track)  # noqa: E731  (1-D quadratic drag)
    t_land = time_to(dist)
    vx = v_track * dx / jnp.maximum(dist, 1e-6)
    vz = (LAND_HEIGHT_M - start[2] + 0.5 * g * t_land ** 2) / t_land
    t_net = time_to(dist * start[1] / jnp.maximum(dy, 1e-3))
    z_net = start[2] + vz * t_net - 0.5 * g * t_net ** 2
    return vx, vz, t_land, z_net


def _flight(ball, model, params, start, vel, spin, t_flight):
    """N contact-free steps of T/N (`ttjax.ball.fly`: the model's flight terms and integrator).

    Returns the end state and whether the path met the table or the net before the end: a
    point inside the table slab over the table, or the crossing of y = 0 below the net top.
    """
    dt = t_flight / N_FLIGHT_STEPS
    s0 = ball.BallState(pos=start, vel=vel, spin=spin)
    r = params.radius_m

    def body(carry, _):
        s, hit = carry
        s2 = ball.fly(model, params, s, dt)
        over = (jnp.abs(s2.pos[0]) <= constants.TABLE_HALF_WIDTH_M) & \
            (jnp.abs(s2.pos[1]) <= constants.TABLE_HALF_LENGTH_M)
        crosses = (s.pos[1] > 0) & (s2.pos[1] <= 0)
        w = s.pos[1] / jnp.where(crosses, s.pos[1] - s2.pos[1], 1.0)
        z_net = s.pos[2] + w * (s2.pos[2] - s.pos[2])
        x_net = s.pos[0] + w * (s2.pos[0] - s.pos[0])
        net = crosses & (jnp.abs(x_net) <= constants.NET_HALF_SPAN_M + r) & \
            (z_net < constants.NET_HEIGHT_M + r)
        hit = hit | net | (over & (s2.pos[2] < r) & (s2.pos[2] > -constants.BALL_RADIUS_M * 5))
        return (s2, hit), None

    # The last step ends at the aimed landing height: only steps before it may not touch.
    (s, hit), _ = jax.lax.scan(body, (s0, jnp.asarray(False)), None, length=N_FLIGHT_STEPS - 1)
    s = ball.fly(model, params, s, dt)
    return s, hit


def solve_launch(model, params, start_m, land_xy_m, speed_y_mps, spin_radps=None):
    """Launch velocity (3,) from `start_m` landing at `land_xy_m` with world vel_y = -speed_y.

    Returns (vel_mps, t_flight_s, residual_m, touched) where `touched` is True if the solved
    flight bounced, hit the net or the floor before the landing point.
    """
    from ttjax import ball

    spin = jnp.zeros(3, jnp.float32) if spin_radps is None else spin_radps
    vx0, vz0, t0, _ = _screen(params, start_m, land_xy_m, speed_y_mps)
    target = jnp.stack([land_xy_m[0], land_xy_m[1], jnp.asarray(LAND_HEIGHT_M, jnp.float32)])

    def vel_of(u):
        return jnp.stack([u[0], -speed_y_mps, u[1]])

    def residual(u):
        s, _ = _flight(ball, model, params, start_m, vel_of(u), spin, u[2])
        return s.pos - target

    def newton(u, _):
        r = residual(u)
        jac = jax.jacfwd(residual)(u)
        du = jnp.linalg.solve(jac + 1e-6 * jnp.eye(3), r)
        u = u - du
        return u.at[2].set(jnp.maximum(u[2], 1e-2)), None

    u, _ = jax.lax.scan(newton, jnp.stack([vx0, vz0, t0]), None, length=NEWTON_ITERS)
    s, touched = _flight(ball, model, params, start_m, vel_of(u), spin, u[2])
    return vel_of(u), u[2], jnp.linalg.norm(s.pos - target), touched


def _inside_table(p):
    return ((jnp.abs(p[0]) <= constants.TABLE_HALF_WIDTH_M)
            & (jnp.abs(p[1]) <= constants.TABLE_HALF_LENGTH_M)
            & (p[2] < constants.BALL_RADIUS_M))


def sample_throw(key, boxes: ThrowBoxes, model, params, n_candidates: int = 16,
                 n_solve: int = 2, margin: float = 0.03, spin: SpinDistribution | None = None) -> Throw:
    """One throw from `boxes` under the ball model (vmap for many). See the module docstring.

    `margin` shrinks the velocity ranges in the screen only (its drag guess is a few % off), so
    nearly every screened candidate also passes the exact check. `spin`: each candidate's spin is
    drawn from it (from its own key, so the rest of the draw is what it is without spin) and the
    launch is solved with it; None: no spin.
    """
    k_comp, k_u = jax.random.split(key)
    comp = jax.random.randint(k_comp, (n_candidates,), 0, boxes.n_components)
    b = jax.tree_util.tree_map(lambda a: a[comp], boxes)
    u = jax.random.uniform(k_u, (n_candidates, 6), jnp.float32)
    start = b.start_lo_m + u[:, :3] * (b.start_hi_m - b.start_lo_m)
    half_table = jnp.asarray([constants.TABLE_HALF_WIDTH_M, constants.TABLE_HALF_LENGTH_M]) - LAND_MARGIN_M
    land_lo = jnp.clip(b.land_lo_m + LAND_MARGIN_M, -half_table, half_table)
    land_hi = jnp.maximum(jnp.clip(b.land_hi_m - LAND_MARGIN_M, -half_table, half_table), land_lo)
    land = land_lo + u[:, 3:5] * (land_hi - land_lo)
    speed = b.speed_y_lo_mps + u[:, 5] * (b.speed_y_hi_mps - b.speed_y_lo_mps)

    vx, vz, _, z_net = jax.vmap(lambda s, l, v: _screen(params, s, l, v))(start, land, speed)
    span = b.vz_hi_mps - b.vz_lo_mps
    net_top = constants.NET_HEIGHT_M + constants.BALL_RADIUS_M
    screened = ((jnp.abs(vx) <= b.vx_max_mps * (1 - margin))
                & (vz >= b.vz_lo_mps + margin * span) & (vz <= b.vz_hi_mps - margin * span)
                & (z_net > net_top + 0.02)
                & ~jax.vmap(_inside_table)(start))
    # Indices of the first n_solve screened candidates (fixed shape; unscreened ones pad the tail).
    order = jnp.argsort(jnp.where(screened, 0, 1) * n_candidates + jnp.arange(n_candidates))
    pick = order[:n_solve]

    if spin is None:
        spins = jnp.zeros((n_solve, 3), jnp.float32)
    else:
        spins = sample_spin(jax.random.fold_in(key, 1), spin, (n_candidates,))[pick]
    vel, _, resid, touched = jax.vmap(lambda s, l, v, w: solve_launch(model, params, s, l, v, w))(
        start[pick], land[pick], speed[pick], spins)
    bp = jax.tree_util.tree_map(lambda a: a[pick], b)
    ok = (screened[pick] & (resid < CONVERGED_M) & ~touched & jnp.all(jnp.isfinite(vel), -1)
          & (jnp.abs(vel[:, 0]) <= bp.vx_max_mps)
          & (vel[:, 2] >= bp.vz_lo_mps) & (vel[:, 2] <= bp.vz_hi_mps))
    first = jnp.argmax(ok)
    chosen = pick[first]
    n_screened_out = jnp.sum(~screened & (jnp.arange(n_candidates) < chosen))
    return Throw(pos_m=start[chosen], vel_mps=vel[first], spin_radps=spins[first],
                 land_target_m=land[chosen], valid=ok[first],
                 rejected=(n_screened_out + first).astype(jnp.int32), component=comp[chosen])


# ------------------------------------------------------------------ recorded throws
def load_recorded(paths) -> RecordedThrows:
    """Recorded ball states (deepmind_ball_states JSON: id, pos_*, vel_*, w_vel_*) with vel_y < 0."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    pos, vel, spin = [], [], []
    for path in paths:
        path = Path(path)
        if path.is_dir():
            files = sorted(path.glob("*.json"))
            if not files:
                raise InputError("no *.json ball-state files in folder", file=str(path))
            r = load_recorded(files)
            pos.append(np.asarray(r.pos_m)); vel.append(np.asarray(r.vel_mps)); spin.append(np.asarray(r.spin_radps))
            continue
        if not path.is_file():
            raise InputError("recorded ball-state file not found", file=str(path))
        try:
            rows = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise InputError(f"not valid JSON ({err.msg})", file=str(path), line=err.lineno) from None
        if isinstance(rows, Mapping):
            rows = next((v for v in rows.values() if isinstance(v, list)), None)
        if not isinstance(rows, list):
            raise InputError("expected a list of ball states", file=str(path))
        keys = ("pos_x", "pos_y", "pos_z", "vel_x", "vel_y", "vel_z", "w_vel_x", "w_vel_y", "w_vel_z")
        arr = np.empty((len(rows), 9), np.float64)
        for i, r in enumerate(rows):
            try:
                arr[i] = [float(r[k]) for k in keys]
            except (KeyError, TypeError, ValueError):
                missing = [k for k in keys if not isinstance(r, Mapping) or k not in r]
                raise InputError(f"ball state {i} (id {r.get('id') if isinstance(r, Mapping) else '?'}) "
                                 f"lacks or mangles {missing or keys}", file=str(path)) from None
        keep = np.isfinite(arr).all(1) & (arr[:, 4] < 0)
        pos.append(arr[keep, 0:3]); vel.append(arr[keep, 3:6]); spin.append(arr[keep, 6:9])
    pos, vel, spin = (np.concatenate(x) for x in (pos, vel, spin))
    if len(pos) == 0:
        raise InputError("no recorded ball state comes to the robot (vel_y < 0)", file=str(paths[0]))
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return RecordedThrows(pos_m=f(pos), vel_mps=f(vel), spin_radps=f(spin))


def sample_recorded(key, recorded: RecordedThrows) -> Throw:
    """One recorded throw, uniformly (the state as recorded: position, velocity, spin)."""
    i = jax.random.randint(key, (), 0, recorded.pos_m.shape[0])
    return Throw(pos_m=recorded.pos_m[i], vel_mps=recorded.vel_mps[i], spin_radps=recorded.spin_radps[i],
                 land_target_m=recorded.pos_m[i, :2], valid=jnp.asarray(True),
                 rejected=jnp.asarray(0, jnp.int32), component=jnp.asarray(0, jnp.int32))
