"""Presets of the ball model built from the seed constants in ttjax/data/ball_presets.json,
and `validate`, which refuses physically impossible parameter values with an InputError."""

from __future__ import annotations

import functools
import json
import math
from importlib import resources

import numpy as np

from ttjax.ball.state import PARAM_RULES, BallModel, BallParams
from ttjax.errors import InputError

PRESETS_FILE = "ball_presets.json"


@functools.lru_cache(maxsize=None)
def _presets() -> dict:
    return json.loads(resources.files("ttjax.data").joinpath(PRESETS_FILE).read_text())


def _value(entry):
    return entry["value"]


def shell_inertia_factor() -> float:
    """k in I = k m r^2 for the thin-shell ball."""
    return float(_value(_presets()["ball_shell_inertia_factor"]))


def paddle_dimensions() -> tuple[float, float]:
    """(radius_m, half_thickness_m) of the blade disc the ball collides with: the MJCF blade's
    equal-area disc (ttjax.robot.blade_disc, the one paddle geometry; 0.0770 m, 5 mm)."""
    from ttjax.robot.model import blade_disc

    return blade_disc()


def _preset(name: str) -> tuple[BallModel, BallParams]:
    spec = _presets()[name]
    c = {k: _value(v) for k, v in spec["coefficients"].items()}
    m = spec["model"]
    rho, mass, radius = c["air_density_kgpm3"], c["mass_kg"], c["radius_m"]
    area = c.get("cross_section_m2", math.pi * radius ** 2)
    # Both seeds write drag as F = 1/2 Cd rho A |v| v, so Kd = Cd rho A / (2 m) (seed 000 C.4).
    kd = c["drag_coefficient"] * rho * area / (2.0 * mass)
    # Seed 001 Eq. 3: F_m = 1/2 C_M rho A r (w x v), so k_M = C_M rho A r / (2 m).
    km = c["magnus_coefficient"] * rho * area * radius / (2.0 * mass)
    model = BallModel(flight_terms=tuple(m["flight_terms"]), table_impact=m["table_impact"],
                      integrator=m["integrator"], dt_s=float(_value(m["dt_s"])))
    params = BallParams.make(
        gravity_mps2=c["gravity_mps2"], mass_kg=mass, radius_m=radius, drag_kd_per_m=kd,
        magnus_km=km, spin_decay_per_s=c["spin_decay_per_s"], wind_mps=(0.0, 0.0, 0.0),
        **{k: c[k] for k in ("table_restitution", "table_friction", "net_restitution",
                              "floor_restitution", "floor_friction", "paddle_restitution",
                              "paddle_friction")})
    return model, params


def isr_model() -> tuple[BallModel, BallParams]:
    """i-Sim2Real ball (seed 000 C.4): gravity + drag Kd = 0.141 1/m, its explicit
    integrator, restitution-only table bounce (ITTF e = 0.876)."""
    return _preset("isr")


def gao_model() -> tuple[BallModel, BallParams]:
    """Gao, Tebbe, Zell ball (seed 001 Eq. 1-3, Table 1): gravity, drag Cd 0.4, Magnus
    C_M 0.6, Coulomb table bounce 0.97 / 0.05, racket 0.9 / 1.0; RK4."""
    return _preset("gao")


def preset_source(name: str) -> str:
    return _presets()[name]["source"]


_RULE_TEXT = {"pos": "must be > 0", "nonneg": "must be >= 0", "unit": "must be in [0, 1]",
              "any": "must be finite"}


def _check(name: str, value, rule: str, file: str | None, line_of) -> None:
    arr = np.asarray(value, dtype=np.float64)
    bad = not np.all(np.isfinite(arr))
    if not bad and rule == "pos":
        bad = bool(np.any(arr <= 0))
    elif not bad and rule == "nonneg":
        bad = bool(np.any(arr < 0))
    elif not bad and rule == "unit":
        bad = bool(np.any((arr < 0) | (arr > 1)))
    if bad:
        shown = arr.tolist()
        raise InputError(f"{_RULE_TEXT[rule]} (and finite), got {shown}", file=file,
                         line=line_of(name) if line_of else None, field=name)


def validate(params: BallParams, *, file: str | None = None, line_of=None) -> BallParams:
    """Refuse impossible values: mass or radius <= 0, restitution outside [0, 1], negative
    friction, drag, gravity or spin decay, anything non-finite. Returns `params` unchanged.

    Call it on concrete values (outside jit). `file`/`line_of(field) -> int | None` let a
    loader name where the value came from."""
    for name, rule in PARAM_RULES.items():
        _check(name, getattr(params, name), rule, file, line_of)
    if np.asarray(params.wind_mps).shape[-1:] != (3,):
        raise InputError(f"must have 3 components, got shape {np.asarray(params.wind_mps).shape}",
                         file=file, line=line_of("wind_mps") if line_of else None, field="wind_mps")
    for name, value in params.extra.items():
        _check(f"extra.{name}", value, "any", file, line_of)
    return params
