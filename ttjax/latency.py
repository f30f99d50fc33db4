"""Sensor and actuator latency: per-episode delay draws (seed 000 Table 4) and delay lines.

Delays are drawn once per episode and held; delay lines are shift registers read at a
fractional lag by linear interpolation, so any delay (not just whole physics steps) is exact.

Conventions. A delay line holds the newest sample at row 0 and older ones below; a sample
pushed every `hold` physics steps is a held (zero-order) signal, e.g. the 75 Hz policy command
seen by a 225 Hz physics loop. `read(line, delay_steps, since_push, hold)` returns the value
the signal had `delay_steps` physics steps before "now", where now is `since_push` physics
steps after the newest push, with linear interpolation between the physics-rate samples of
the held signal (so a physics-rate ring buffer and a policy-rate one give identical reads).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import yaml
from flax import struct

from ttjax.errors import InputError

TABLE_PATH = Path(__file__).resolve().parent / "data" / "latency.yaml"

# Order of the five components everywhere (draws, arrays, metrics).
COMPONENTS = ("ball_observation", "abb_observation", "festo_observation", "abb_action",
              "festo_action")
BALL_OBS, ABB_OBS, FESTO_OBS, ABB_ACT, FESTO_ACT = range(5)
# Joint order of ttjax.robot.JOINT_NAMES: gantry_x, gantry_y (Festo), j1..j6 (ABB).
N_FESTO_JOINTS, N_ABB_JOINTS = 2, 6


@struct.dataclass
class LatencyParams:
    """Per-component normal (mean, std) in seconds, in the order of `COMPONENTS` (5,)."""

    mean_s: jax.Array
    std_s: jax.Array


def load_table(path: str | Path | None = None) -> LatencyParams:
    """Table 4 as `LatencyParams` (the variance column in ms^2 becomes a std in s)."""
    path = Path(path) if path is not None else TABLE_PATH
    if not path.is_file():
        raise InputError("latency table not found", file=str(path))
    data = yaml.safe_load(path.read_text()) or {}
    comps = data.get("components")
    if not isinstance(comps, dict):
        raise InputError("missing mapping 'components'", file=str(path), field="components")
    mean, std = [], []
    for name in COMPONENTS:
        row = comps.get(name)
        if not isinstance(row, dict) or "mean_ms" not in row or "variance_ms2" not in row:
            raise InputError("needs mean_ms and variance_ms2", file=str(path),
                             field=f"components.{name}")
        m, v = row["mean_ms"], row["variance_ms2"]
        if not isinstance(m, (int, float)) or m < 0:
            raise InputError(f"must be a number >= 0, got {m!r}", file=str(path),
                             field=f"components.{name}.mean_ms")
        if not isinstance(v, (int, float)) or v < 0:
            raise InputError(f"must be a number >= 0, got {v!r}", file=str(path),
                             field=f"components.{name}.variance_ms2")
        mean.append(m * 1e-3)
        std.append(np.sqrt(v) * 1e-3)
    return LatencyParams(mean_s=jnp.asarray(mean, jnp.float32), std_s=jnp.asarray(std, jnp.float32))


def sample_delays_s(key: jax.Array, params: LatencyParams, enabled=True) -> jax.Array:
    """One episode's delays (5,) in s: normal draws truncated at 0; all zero when disabled."""
    draw = params.mean_s + params.std_s * jax.random.normal(key, params.mean_s.shape, jnp.float32)
    return jnp.maximum(draw, 0.0) * jnp.asarray(enabled, jnp.float32)


def observation_delays(delays_s: jax.Array) -> jax.Array:
    """Per-channel delays (11,) of one observation frame [ball xyz, 8 joints] in s."""
    return jnp.concatenate([jnp.full((3,), delays_s[BALL_OBS]),
                            jnp.full((N_FESTO_JOINTS,), delays_s[FESTO_OBS]),
                            jnp.full((N_ABB_JOINTS,), delays_s[ABB_OBS])])


def action_delays(delays_s: jax.Array) -> jax.Array:
    """Per-joint command delays (8,) in s: Festo for the gantry, ABB for the arm."""
    return jnp.concatenate([jnp.full((N_FESTO_JOINTS,), delays_s[FESTO_ACT]),
                            jnp.full((N_ABB_JOINTS,), delays_s[ABB_ACT])])


def line_length(max_delay_s: float, dt_s: float, hold: int = 1) -> int:
    """Rows a delay line needs to serve delays up to `max_delay_s` (plus interpolation)."""
    return int(np.ceil(max_delay_s / (dt_s * hold))) + 2


def max_delay_s(params: LatencyParams, n_std: float = 4.0) -> float:
    """A delay no draw exceeds in practice (mean + n_std std); reads beyond it clamp."""
    return float(jnp.max(params.mean_s + n_std * params.std_s))


def init_line(n_rows: int, value: jax.Array) -> jax.Array:
    """A delay line (n_rows, C) that has held `value` forever."""
    return jnp.broadcast_to(value, (n_rows,) + value.shape).astype(jnp.float32)


def push(line: jax.Array, value: jax.Array) -> jax.Array:
    """Shift in the newest sample (row 0); static slicing, so it fuses under vmap."""
    return jnp.concatenate([value[None].astype(line.dtype), line[:-1]], axis=0)


def read(line: jax.Array, delay_steps: jax.Array, since_push=0, hold: int = 1) -> jax.Array:
    """The signal `delay_steps` (C,) physics steps ago, interpolated per channel (C,).

    Weights are built as one-hot rows rather than gathered, so the read is elementwise
    (no dynamic-index gather) and fuses with the rest of the step on an accelerator.
    Delays longer than the line clamp to its oldest sample.
    """
    n_rows = line.shape[0]
    rel = jnp.asarray(since_push, jnp.float32) - delay_steps
    i0 = jnp.floor(rel)
    frac = rel - i0
    i0 = i0.astype(jnp.int32)
    lag_old = jnp.clip(-jnp.floor_divide(i0, hold), 0, n_rows - 1)
    lag_new = jnp.clip(-jnp.floor_divide(i0 + 1, hold), 0, n_rows - 1)
    rows = jnp.arange(n_rows, dtype=jnp.int32)[:, None]
    weights = ((rows == lag_old[None]) * (1.0 - frac)[None]
               + (rows == lag_new[None]) * frac[None])
    return jnp.sum(weights * line, axis=0)
