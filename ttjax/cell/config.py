"""The cell file: one YAML that describes the stand-in for the real robot cell (its robot's hidden
actuator values and their stated ranges, its ball, its sensing and recorders). Read only by the
cell (`ttjax.cell`), never by the training side.

A bad file is one InputError naming the field and the file (the CLI prints it and exits 2).
Hidden values are drawn once, with the file's `seed`, uniformly from the stated ranges, unless
the file writes them out under `robot.hidden` (they must then lie inside the ranges).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ttjax import config as cfgmod
from ttjax.config import bounded, choice, nested
from ttjax.errors import InputError
from ttjax.latency import COMPONENTS
from ttjax.robot.limits import JOINT_NAMES

DEFAULT_CELL = Path(__file__).resolve().parent.parent.parent / "experiments" / "cells" / "default.yaml"
N_J = len(JOINT_NAMES)
N_LAT = len(COMPONENTS)

# Hidden per-joint (or per-latency-component) values: name -> (length, unit, doc).
HIDDEN = {
    "kp_scale": (N_J, "x MJCF kp", "actuator position gain (intvelocity kp) as a factor of the MJCF's"),
    "kv_scale": (N_J, "x MJCF kv", "actuator velocity gain (intvelocity kv) as a factor of the MJCF's"),
    "damping_frac_kv": (N_J, "x MJCF kv", "joint viscous damping (dof_damping) as a fraction of the MJCF's kv"),
    "frictionloss": (N_J, "N or N m", "joint dry friction (dof_frictionloss)"),
    "delay_ms": (N_J, "ms", "command-to-motion delay of the joint's controller"),
    "qd_limit_frac": (N_J, "x qd_max", "the controller's own speed limit as a fraction of the robot's (the MJCF's ctrlrange)"),
    "qdd_limit_frac": (N_J, "x qdd_max", "the controller's own acceleration limit as a fraction of the robot's (robot_limits.yaml)"),
    "latency_offset_ms": (N_LAT, "ms", "the cell's offset of each Table 4 latency component's mean"),
}


def _pairs(n, lo, hi):
    return tuple((float(lo), float(hi)) for _ in range(n))


@dataclasses.dataclass(frozen=True)
class HiddenRanges:
    """Stated ranges [lo, hi] of the hidden robot values, one pair per joint (JOINT_NAMES order) or
    per Table 4 component (ttjax.latency.COMPONENTS order). experiments/cells/README.md says why."""

    kp_scale: tuple[tuple[float, float], ...] = _pairs(N_J, 0.7, 1.4)
    kv_scale: tuple[tuple[float, float], ...] = _pairs(N_J, 0.7, 1.4)
    damping_frac_kv: tuple[tuple[float, float], ...] = _pairs(N_J, 0.0, 0.5)
    frictionloss: tuple[tuple[float, float], ...] = (_pairs(2, 0.0, 40.0) + _pairs(3, 0.0, 2.0)
                                                     + _pairs(3, 0.0, 0.2))
    delay_ms: tuple[tuple[float, float], ...] = _pairs(N_J, 5.0, 25.0)
    qd_limit_frac: tuple[tuple[float, float], ...] = _pairs(N_J, 0.85, 1.0)
    qdd_limit_frac: tuple[tuple[float, float], ...] = _pairs(N_J, 0.85, 1.0)
    latency_offset_ms: tuple[tuple[float, float], ...] = _pairs(N_LAT, -8.0, 8.0)


@dataclasses.dataclass(frozen=True)
class HiddenValues:
    """Hidden values written out in the cell file (each optional: None = drawn from its range)."""

    kp_scale: tuple[float, ...] | None = None
    kv_scale: tuple[float, ...] | None = None
    damping_frac_kv: tuple[float, ...] | None = None
    frictionloss: tuple[float, ...] | None = None
    delay_ms: tuple[float, ...] | None = None
    qd_limit_frac: tuple[float, ...] | None = None
    qdd_limit_frac: tuple[float, ...] | None = None
    latency_offset_ms: tuple[float, ...] | None = None


@dataclasses.dataclass(frozen=True)
class CellRobotConfig:
    dt_s: float = bounded(1.0 / 750.0, lo=2e-4, hi=2e-3,
                          doc="mjx.step of the robot; the policy period must be a whole number of them")
    ranges: HiddenRanges = nested(HiddenRanges)
    hidden: HiddenValues = nested(HiddenValues)


@dataclasses.dataclass(frozen=True)
class CellBallConfig:
    model: str = choice("mjx", "mjx", "analytic",
                        doc="mjx: a MuJoCo ball (ttjax.cell.ball_mjx) whose contacts are MuJoCo's; "
                            "analytic: ttjax.ball with `analytic_model`")
    analytic_model: str = dataclasses.field(default="gao", metadata={
        "doc": "with model: analytic, 'isr', 'gao' or a ball-model JSON (ttjax sysid output)"})
    mjx: dict = dataclasses.field(default_factory=dict, metadata={
        "doc": "fields of ttjax.cell.ball_mjx.MjxBallParams (empty: its defaults)"})


@dataclasses.dataclass(frozen=True)
class CellThrowConfig:
    distribution: str = dataclasses.field(default="s2r_oracle", metadata={
        "doc": "a name of ttjax/data/ball_tables.yaml, 'file:<player model>' (ttjax.samplers) or "
               "'recorded:<ball-state JSON or folder>' (recorded states as they were, spin included)"})
    solve_model: str = dataclasses.field(default="gao", metadata={
        "doc": "ball model the player aims with (the launch solve): 'isr', 'gao' or a JSON"})
    spin: str = dataclasses.field(default="player", metadata={
        "doc": "the throws' spin: 'player' (the distribution's, ball_tables.yaml spin:), a name of "
               "ttjax/data/spin_tables.yaml, or 'none'"})
    candidates: int = bounded(16, lo=1, hi=256)


@dataclasses.dataclass(frozen=True)
class CellSensingConfig:
    latency: bool = dataclasses.field(default=True, metadata={"doc": "Table 4 delays (with the cell's offsets) on"})
    obs_noise_ball_m: float = bounded(0.002, lo=0.0, hi=0.1, doc="std of the observed ball position")
    obs_noise_joint: float = bounded(0.0005, lo=0.0, hi=0.1, doc="std of observed joints (m, rad)")


@dataclasses.dataclass(frozen=True)
class CellRecorderConfig:
    camera_hz: float = bounded(125.0, lo=10.0, hi=1000.0)
    camera_noise_m: float = bounded(0.002, lo=0.0, hi=0.05, doc="std per axis of a detection")
    false_detection_rate: float = bounded(0.01, lo=0.0, hi=0.5, doc="false detections per frame")
    dropout_rate: float = bounded(0.03, lo=0.0, hi=0.9, doc="share of frames with no detection")
    view_lo_m: tuple[float, float, float] = (-1.6, -2.6, 0.0)
    view_hi_m: tuple[float, float, float] = (1.6, 2.6, 1.8)
    joint_log_dt_s: float = bounded(0.004, lo=1e-4, hi=0.1, doc="robot control tick (EGM ~250 Hz)")
    joint_noise: float = bounded(0.0, lo=0.0, hi=0.01, doc="std of logged q (m, rad); encoders are exact by default")


@dataclasses.dataclass(frozen=True)
class CellConfig:
    """The whole cell file."""

    seed: int = bounded(0, lo=0, doc="draws the hidden values not written out under robot.hidden")
    policy_hz: float = bounded(75.0, lo=1.0, hi=1000.0, doc="seed 000 D.2")
    episode_steps: int = bounded(200, lo=1, hi=100000)
    reward_weights: str = choice("real", "sim", "real", doc="seed 000 Table 5 column")
    robot: CellRobotConfig = nested(CellRobotConfig)
    ball: CellBallConfig = nested(CellBallConfig)
    throws: CellThrowConfig = nested(CellThrowConfig)
    sensing: CellSensingConfig = nested(CellSensingConfig)
    recorder: CellRecorderConfig = nested(CellRecorderConfig)

    @property
    def substeps(self) -> int:
        return int(round(1.0 / (self.policy_hz * self.robot.dt_s)))

    @property
    def log_every_steps(self) -> int:
        return int(round(self.recorder.joint_log_dt_s / self.robot.dt_s))

    @property
    def camera_every_steps(self) -> int:
        return int(round(1.0 / (self.recorder.camera_hz * self.robot.dt_s)))


def _whole(ratio: float, what: str, file, field) -> None:
    if abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio) or round(ratio) < 1:
        raise InputError(f"{what} must be a whole number (>= 1) of robot steps, got {ratio:.6g}", file=file,
                         field=field)


def validate(cfg: CellConfig, file: str | None = None) -> CellConfig:
    """Checks across fields that the dataclass schema cannot state; one InputError each."""
    dt = cfg.robot.dt_s
    _whole(1.0 / (cfg.policy_hz * dt), "the policy period", file, "robot.dt_s")
    _whole(cfg.recorder.joint_log_dt_s / dt, "recorder.joint_log_dt_s", file, "recorder.joint_log_dt_s")
    _whole(1.0 / (cfg.recorder.camera_hz * dt), "the camera period", file, "recorder.camera_hz")
    for name, (n, _, _) in HIDDEN.items():
        rng = getattr(cfg.robot.ranges, name)
        field = f"robot.ranges.{name}"
        if len(rng) != n:
            raise InputError(f"needs {n} [lo, hi] pairs, got {len(rng)}", file=file, field=field)
        for i, (lo, hi) in enumerate(rng):
            if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi:
                raise InputError(f"entry {i} [{lo}, {hi}] is not a finite range with lo <= hi", file=file, field=field)
        val = getattr(cfg.robot.hidden, name)
        if val is None:
            continue
        field = f"robot.hidden.{name}"
        if len(val) != n:
            raise InputError(f"needs {n} values, got {len(val)}", file=file, field=field)
        for i, (v, (lo, hi)) in enumerate(zip(val, rng)):
            if not lo <= v <= hi:
                raise InputError(f"entry {i} = {v} lies outside the stated range [{lo}, {hi}]", file=file, field=field)
    for name in ("kp_scale", "kv_scale"):
        if min(lo for lo, _ in getattr(cfg.robot.ranges, name)) <= 0:
            raise InputError("gains must stay > 0", file=file, field=f"robot.ranges.{name}")
    for name in ("damping_frac_kv", "frictionloss", "delay_ms"):
        if min(lo for lo, _ in getattr(cfg.robot.ranges, name)) < 0:
            raise InputError("must stay >= 0", file=file, field=f"robot.ranges.{name}")
    for name in ("qd_limit_frac", "qdd_limit_frac"):
        r = getattr(cfg.robot.ranges, name)
        if min(lo for lo, _ in r) <= 0 or max(hi for _, hi in r) > 1.0:
            raise InputError("fractions must lie in (0, 1]: the cell's limits are within the robot's published ones",
                             file=file, field=f"robot.ranges.{name}")
    if any(lo >= hi for lo, hi in zip(cfg.recorder.view_lo_m, cfg.recorder.view_hi_m)):
        raise InputError("view_lo_m must be below view_hi_m on every axis", file=file, field="recorder.view_lo_m")
    if cfg.ball.model == "mjx":
        from ttjax.cell import ball_backend

        ball_backend.mjx_params(cfg.ball.mjx, file)
    return cfg


def load(path: str | Path | None = None, overrides: list[str] | None = None) -> CellConfig:
    """The cell file at `path` (default experiments/cells/default.yaml), validated."""
    path = Path(path) if path is not None else DEFAULT_CELL
    cfg = cfgmod.load(CellConfig, path, overrides)
    return validate(cfg, str(path))


def hidden_values(cfg: CellConfig) -> dict[str, np.ndarray]:
    """Every hidden value (float64 arrays in JOINT_NAMES / COMPONENTS order): the ones the file
    writes out, the others drawn uniformly from their stated range with the file's seed. The
    draw of each name has its own stream, so writing one out does not change the others."""
    out = {}
    for k, name in enumerate(HIDDEN):
        rng = np.asarray(getattr(cfg.robot.ranges, name), np.float64)
        given = getattr(cfg.robot.hidden, name)
        if given is not None:
            out[name] = np.asarray(given, np.float64)
        else:
            u = np.random.default_rng([cfg.seed, k]).uniform(size=len(rng))
            out[name] = rng[:, 0] + u * (rng[:, 1] - rng[:, 0])
    return out


def hidden_report(cfg: CellConfig) -> dict:
    """The hidden values and their ranges as plain lists (for reports, never for the training side)."""
    vals = hidden_values(cfg)
    given = {n for n in HIDDEN if getattr(cfg.robot.hidden, n) is not None}
    return {name: {"values": np.round(vals[name], 6).tolist(), "unit": HIDDEN[name][1],
                   "range": [list(p) for p in getattr(cfg.robot.ranges, name)],
                   "source": "cell file" if name in given else f"drawn (seed {cfg.seed})",
                   "order": list(COMPONENTS if HIDDEN[name][0] == N_LAT and name.startswith("latency")
                                 else JOINT_NAMES)}
            for name in HIDDEN}
