"""The cell's ball: a MuJoCo body in its own small MJX model, its contacts MuJoCo's.

Why a separate model (REFERENCE.md, "Why the ball is not an MJX contact body"): a 40 mm ball meets a
10 mm blade at up to 25 m/s, so at the robot's 1-2 ms physics step a soft contact lets it pass
through. Here the ball lives in a model of its own (ball, table, net, floor, paddle), stepped at
`MjxBallParams.dt_s`, well below the robot's step, and the robot's paddle pose is handed in at
the start and end of each robot step.

The model
- ball: free joint, sphere of `ball_radius_m` (40 mm ITTF), `ball_mass_kg` (2.7 g), thin-shell
  inertia (2/3) m r^2 (REFERENCE.md). Gravity is MuJoCo's.
- table: a box whose top face is the world's z = 0 plane (origin at the table-surface centre, z up,
  +y toward the opponent, robot at y < 0; ttjax.constants), 2.74 x 1.525 m.
- net: a thin box (`net_half_thickness_m`) on y = 0, 15.25 cm high, overhanging 15.25 cm per side.
- floor: a plane at z = -0.76 m.
- paddle: the disc of ttjax.ball.paddle_dimensions() radius and half-thickness (one paddle geometry
  for the analytic and the MuJoCo ball), its axis (local z) the face normal `rot[:, 2]` as in
  ttjax.ball.Paddle, collided as a convex 20-gon prism of the disc's area (`_blade_vertices`: MJX's
  sphere-cylinder contact is an iterative SDF fit whose normal flips to the rim on deep hits). It hangs on a **free joint** (6 DOF: 3 translations and a
  ball-joint rotation, the "3 slide + 3 hinge" of the design without the Euler-angle singularity)
  whose qpos and qvel are overwritten at the start of every ball substep with the pose and the
  true linear and angular velocity of the robot's paddle (pose0 -> pose1 at constant linear and
  body-frame angular velocity over the robot step). A mocap body would contact with zero
  velocity; a jointed body carries its velocity into the contact. `paddle_mass_kg` (50 kg,
  inertia `paddle_inertia_kgm2` 1 kg m^2, gravity compensated) makes the ball barely move it:
  a 50 m/s change of the ball's velocity moves the paddle by 2.7 mm/s within one substep, and the
  next substep resets it anyway. The robot is position-controlled, so from the ball's side the
  blade is close to immovable; this is the limit the mass stands for.
- contacts: one explicit `<pair>` per surface (ball-table, ball-paddle, ball-net, ball-floor), every
  other collision off, so MJX evaluates four pairs. Each surface has its own solref
  (`*_timeconst_s`, `*_dampratio`: MuJoCo's spring-damper of the contact), solimp and friction
  (sliding, torsional m, rolling m), elliptic cones. Table and paddle are condim 4: sliding friction
  couples spin and tangential velocity; torsional friction (1 mm table, 5 mm rubber: mu times a
  contact-patch radius) slows the spin about the normal a little; rolling resistance is left at 0
  (it acts over a ball rolling for a while, not over a ~1 ms bounce). The defaults were tuned by measurement
  (experiments/bench/cell_ball_convergence.py): table normal restitution 0.89-0.90 at 2-12 m/s for a
  ball dropped square on without spin (the ITTF drop rule gives 0.876, Gao's table 0.97, Nakashima
  0.93; REFERENCE.md "Bounce"); it is lower where friction acts in the contact: 0.84 at 45 deg
  without spin, 0.80-0.89 with 150 rad/s spin (convergence.json's physics_at_finest_dt), median 0.857
  over the play set's bounces (ttjax.cell.play_synth, docs/sysid.md), so the soft contact's normal
  and tangential responses are coupled as the impulse model's are not; contact
  ~1.1 ms long, friction 0.25 (Nakashima); paddle restitution ~0.81 (inverted rubber 0.69-0.77 by
  Gossard 2026, Gao's racket 0.9) with friction 1.0 (Gao's racket) and a ~1.3 ms contact;
  net nearly dead and floor hard (by the spring-damper's e = exp(-zeta pi / sqrt(1 - zeta^2)):
  0.09 and 0.83, as ttjax.ball's assumptions 0.1 and 0.8; not measured by the bench). Friction rows
  damp slip at 2 / (0.99 * 1 ms) = 2020 1/s (`*_friction_timeconst_s`): close to Coulomb sliding (a
  6 m/s 45 deg bounce with 150 rad/s backspin leaves with -2.31 m/s and -8.5 rad/s; Nakashima's rule
  with e 0.9, mu 0.25 gives -2.23 and ~0); 3 ms converged faster but gave a weaker grip (-2.86,
  -49 rad/s).
- air: drag and Magnus are applied through `xfrc_applied` at the start of every substep,
  F = m (-drag_kd_per_m |v| v + magnus_km (w x v)), w the world-frame spin in rad/s. Defaults are
  ttjax.ball.gao_model()'s (seed 001 Eq. 2-3: Cd 0.4 -> Kd = 0.1201 1/m, C_M 0.6 -> k_M = 0.003602),
  computed from the preset, not typed in. MJX's own fluid model is not used: it is the inertia-box
  one (no Magnus, wrong Cd). No spin decay (Gao's model has none).

Events (`BallEvents`) come from MuJoCo's contacts: a contact of a pair is on when its `dist` < 0
in a substep's collision pass; `table_bounce`, `paddle_hit`, `net_hit`, `floor_hit` fire at the
onset of contact (off in the substep before, carried across robot steps in the state, so one
bounce is one event). `net_cross` (centre crossing y = 0 without a net contact in the step) and
`pass_through` are geometric: a pass-through is the ball centre's signed distance to the blade's
mid-plane changing sign inside the blade's disc within a substep. The centre of a ball that
really bounced never comes nearer the mid-plane than its radius plus the half thickness, so a
crossing is counted whether or not a paddle contact fired in that step (a contact that let the
ball through failed as well). `MjxBallState.n_pass_throughs` counts them over the episode.

Ball step (issue 33's bar: exit velocity and spin of paddle and table impacts within 1 % of a dt/4
run, no pass-through at 25 m/s relative). experiments/bench/cell_ball_convergence.py runs 36 table
impacts (2, 6, 12 m/s; 90, 45, 20 deg; no, top, back, side spin of 150 rad/s) and 36 paddle impacts
(5, 15, 25 m/s relative; face tilt 0, 30, 60 deg; no or top spin; no swing or 30 rad/s about z with
a 3 cm off-centre hit) through `step` at 1 ms robot steps, and compares the state 6 ms on with the
dt/4 run (spin error relative to max(|w_out|, |w_in|, 10 rad/s)). On the CPU, 2026-12-24
(experiments/results/cell_ball/convergence.json):

    dt      vs     table vel  table spin  paddle vel  paddle spin  max |dw|    pass-throughs
    50 us   12.5   1.97 %     1.62 %      1.40 %      0.92 %       2.4 rad/s   0
    25 us   6.25   1.80 %     0.74 %      0.41 %      0.61 %       1.8 rad/s   0
    12.5 us 3.125  0.91 %     0.39 %      0.37 %      0.24 %       1.3 rad/s   0
    6.25 us 1.5625 0.45 %     0.18 %      0.14 %      0.21 %       0.6 rad/s   0

so `dt_s` defaults to 12.5 us, the largest step that meets the bar (a 2 ms robot step is 160 ball
substeps). The convergence is first order; the worst cases are slow (2 m/s) oblique table bounces
with backspin, where the soft friction sets the exit velocity. No pass-through at any dt from 50 us
down, 25 m/s included. At 1.5625 us the normal restitution is 0.893-0.896 on the table (2-12 m/s)
and 0.805-0.809 on the paddle (5-25 m/s relative).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import unittest.mock
from typing import Literal

import jax
import jax.numpy as jnp
import mujoco
from flax import struct
from mujoco import mjx

from ttjax import constants as C
from ttjax import rotation
from ttjax.errors import InputError

def _gao_air() -> tuple[float, float]:
    from ttjax.ball import gao_model

    _, p = gao_model()
    return float(p.drag_kd_per_m), float(p.magnus_km)


def _paddle_dims() -> tuple[float, float]:
    from ttjax.ball import paddle_dimensions

    return paddle_dimensions()


_GAO_KD, _GAO_KM = _gao_air()
_PADDLE_R, _PADDLE_H = _paddle_dims()


@dataclasses.dataclass(frozen=True)
class MjxBallParams:
    """Every physical number of the cell's ball model (units in the names).

    dt_s: the ball substep upper bound; a robot step of `duration_s` runs ceil(duration_s / dt_s)
      equal substeps. 12.5 us: the largest step within issue 33's 1 % convergence bar (module
      docstring). MuJoCo raises any time constant below 2 dt to 2 dt (refsafe), so a dt above
      0.5 ms changes the friction rows' physics, not only their accuracy.
    *_timeconst_s, *_dampratio: MuJoCo solref (time constant, damping ratio) of a surface's
      contact with the ball; *_solimp: MuJoCo solimp (dmin, dmax, width_m, mid, power);
      *_friction: (sliding, torsional_m, rolling_m); *_friction_timeconst_s: MuJoCo solreffriction
      time constant (the friction rows' damping 2 / (dmax tc) 1/s: it must be short against the ~1 ms
      contact, or the soft friction cannot bring the slip to rest and spin barely couples);
      *_condim: MuJoCo contact dimensionality.
    drag_kd_per_m, magnus_km: a = -Kd |v| v + k_M (w x v) (ttjax.ball.gao_model()'s values).
    paddle_mass_kg, paddle_inertia_kgm2: the jointed paddle body (heavy: see the module docstring).
    The contact springs: omega = 1 / (timeconst dampratio dmax), half period pi / omega, normal
    restitution exp(-dampratio pi / sqrt(1 - dampratio^2)): table 2886 1/s, 1.1 ms, 0.90; paddle
    2405 1/s, 1.3 ms, 0.80, so a 25 m/s face-on hit presses ~10 mm into the 25 mm between the ball
    centre and the blade's mid-plane.
    solver_iterations, ls_iterations: MuJoCo Newton solver; solver_unrolled: its iterations as a
      fixed sequence, no while loop (MjxBall.mjx_step). 2 unrolled iterations of 4 line-search
      iterations stay within the convergence bar against the dt/4 run of 4 iterations of 8 under
      mjx's loop (cell_ball_gated.py: table velocity / spin, paddle velocity / spin 0.90 / 0.63 /
      0.16 / 0.25 %); 3 line-search iterations miss it (table spin 2.0 %), 1 Newton iteration too
      (3.3 %). On an H100 at 16,384 envs, 4 line-search iterations instead of 8: 85,021 -> 96,775
      policy steps/s (both unrolled).
    ls_unrolled, chunk_unrolled: the line search's scan (mjx's `_while_loop_scan`, ls_iterations
      trips of a cond, a select under vmap; MjxBall.mjx_step) and the gated window's chunk of
      substeps (ball_gated) as straight-line code: the same arithmetic with no XLA while loop, whose
      every trip costs a GPU a host round trip. Only speed and compile time change (float rounding:
      4.8e-7 m/s after 60 substeps in contact on the CPU). ls_unrolled "auto": on a GPU or TPU, where
      it took the cell from 73,746 to 85,021 policy steps/s at 16,384 envs (H100), not on the CPU,
      where a loop trip is free and the unrolled line search doubles the compile time. A chunk
      unrolled compiles for minutes (486 s on the 2-core CPU): off.
    gated: step the ball finely only near a surface (ttjax.cell.ball_gated, the default) or at dt_s
      all the time (this module's `MjxBall.step`, the reference). The rest are the gating's knobs
      (speed and bookkeeping, not physics): gate_margin_m, the gap to a surface (m) at which free
      flight hands over to mjx.step (0.05 mm: the 72 impacts of cell_ball_gated.py stay within the
      bar, as at 0.5 mm; the approach and the departure through it are fine substeps too: 0.5 mm
      cost ~18 % more of them on the CPU bench); window_s, the longest window (a window ends
      once none of its envs needs MuJoCo's step; a contact lasts 1.1 ms on the table, 1.3 on the
      paddle; a longer one goes on in the next round);
      window_capacity_fraction / window_capacity_min, how many envs one round of
      windows carries (a fraction of the batch, at least the minimum; 1/32: a window's substep
      costs less on fewer envs, and ~340 windows per policy step at 16,384 envs need no more
      rounds: 96,775 -> 102,452 policy steps/s against 1/16 on an H100); max_windows, windows one env
      may take in a policy step before its ball counts as unresolved (a fault); and
      free_flight_iterations, conservative-advancement steps per round before an env is handed
      to a window anyway; window_chunk_substeps, the substeps between a window's checks whether
      any of its envs still needs MuJoCo's step (a window ends once none is in contact or within
      the margin, so its length is its slowest contact's, not window_s).
    stop_surfaces: surfaces whose first contact ends the ball's policy step (the ball is held where
      that contact began, its positions after it are not camera frames): a net or floor touch ends
      a cell episode (envs.rally.finish_step's dead ball), so MuJoCo need not resolve it, and the
      floor's 1.9 ms contact set the windows in sequence per policy step. Empty: every contact is
      stepped through (the reference stepping, `gated: false`, always does).
    """

    dt_s: float = 1.25e-5
    gravity_mps2: float = C.GRAVITY_MPS2
    ball_radius_m: float = C.BALL_RADIUS_M
    ball_mass_kg: float = C.BALL_MASS_KG
    ball_inertia_factor: float = 2.0 / 3.0
    drag_kd_per_m: float = _GAO_KD
    magnus_km: float = _GAO_KM
    # table
    table_timeconst_s: float = 0.01
    table_dampratio: float = 0.035
    table_solimp: tuple[float, float, float, float, float] = (0.99, 0.99, 0.001, 0.5, 2.0)
    table_friction: tuple[float, float, float] = (0.25, 0.001, 0.0)
    table_friction_timeconst_s: float = 1e-3
    table_condim: int = 4
    # paddle
    paddle_radius_m: float = _PADDLE_R
    paddle_half_thickness_m: float = _PADDLE_H
    paddle_timeconst_s: float = 0.006
    paddle_dampratio: float = 0.07
    paddle_solimp: tuple[float, float, float, float, float] = (0.99, 0.99, 0.001, 0.5, 2.0)
    paddle_friction: tuple[float, float, float] = (1.0, 0.005, 0.0)
    paddle_friction_timeconst_s: float = 1e-3
    paddle_condim: int = 4
    paddle_mass_kg: float = 50.0
    paddle_inertia_kgm2: float = 1.0
    # net
    net_height_m: float = C.NET_HEIGHT_M
    net_half_span_m: float = C.NET_HALF_SPAN_M
    net_half_thickness_m: float = 0.002
    net_timeconst_s: float = 0.002
    net_dampratio: float = 0.6
    net_solimp: tuple[float, float, float, float, float] = (0.99, 0.99, 0.001, 0.5, 2.0)
    net_friction: tuple[float, float, float] = (0.1, 0.0, 0.0)
    net_friction_timeconst_s: float = 1e-3
    net_condim: int = 3
    # floor
    floor_timeconst_s: float = 0.01
    floor_dampratio: float = 0.06
    floor_solimp: tuple[float, float, float, float, float] = (0.99, 0.99, 0.001, 0.5, 2.0)
    floor_friction: tuple[float, float, float] = (0.25, 0.001, 0.0)
    floor_friction_timeconst_s: float = 1e-3
    floor_condim: int = 3
    # solver
    solver_iterations: int = 2
    ls_iterations: int = 4
    solver_unrolled: bool = True
    ls_unrolled: bool | Literal["auto"] = "auto"
    chunk_unrolled: bool = False
    # contact-gated stepping (ttjax.cell.ball_gated)
    gated: bool = True
    gate_margin_m: float = 5e-5
    window_s: float = 1.6e-3
    window_capacity_fraction: float = 0.03125
    window_capacity_min: int = 32
    max_windows: int = 6
    free_flight_iterations: int = 64
    window_chunk_substeps: int = 8
    stop_surfaces: tuple[str, ...] = ("net", "floor")

    def replace(self, **kw) -> "MjxBallParams":
        return dataclasses.replace(self, **kw)


SURFACES = ("table", "paddle", "net", "floor")


def validate(p: MjxBallParams, file: str | None = None, prefix: str = "") -> None:
    """InputError naming the field (`prefix` + name, e.g. 'ball.mjx.') and `file` for an impossible value."""
    def bad(field, why):
        raise InputError(why, file=file, field=prefix + field)

    for f in dataclasses.fields(p):
        if f.name in ("stop_surfaces", "ls_unrolled"):
            continue
        v = getattr(p, f.name)
        vals = v if isinstance(v, tuple) else (v,)
        if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in vals):
            bad(f.name, f"must be finite numbers, got {v!r}")
    for name in ("dt_s", "ball_radius_m", "ball_mass_kg", "ball_inertia_factor", "paddle_radius_m",
                 "paddle_half_thickness_m", "paddle_mass_kg", "paddle_inertia_kgm2", "net_height_m",
                 "net_half_span_m", "net_half_thickness_m") + tuple(f"{s}_timeconst_s" for s in SURFACES) \
            + tuple(f"{s}_dampratio" for s in SURFACES) \
            + tuple(f"{s}_friction_timeconst_s" for s in SURFACES):
        if getattr(p, name) <= 0:
            bad(name, f"must be > 0, got {getattr(p, name)}")
    for name in ("drag_kd_per_m", "gravity_mps2"):
        if getattr(p, name) < 0:
            bad(name, f"must be >= 0, got {getattr(p, name)}")
    for s in SURFACES:
        sol, fr, cd = getattr(p, f"{s}_solimp"), getattr(p, f"{s}_friction"), getattr(p, f"{s}_condim")
        if len(sol) != 5 or not (0 < sol[0] < 1 and 0 < sol[1] < 1 and sol[2] > 0):
            bad(f"{s}_solimp", f"must be (dmin, dmax in (0, 1), width_m > 0, mid, power), got {sol}")
        if len(fr) != 3 or min(fr) < 0:
            bad(f"{s}_friction", f"must be (sliding, torsional_m, rolling_m) >= 0, got {fr}")
        if cd not in (1, 3, 4, 6):
            bad(f"{s}_condim", f"must be 1, 3, 4 or 6, got {cd}")
    if p.solver_iterations < 1 or p.ls_iterations < 1:
        bad("solver_iterations", "solver and line-search iterations must be >= 1")
    for name in ("gate_margin_m", "window_s"):
        if getattr(p, name) <= 0:
            bad(name, f"must be > 0, got {getattr(p, name)}")
    if not 0 < p.window_capacity_fraction <= 1:
        bad("window_capacity_fraction", f"must be in (0, 1], got {p.window_capacity_fraction}")
    if not isinstance(p.stop_surfaces, tuple) or any(x not in SURFACES for x in p.stop_surfaces):
        bad("stop_surfaces", f"must be a list of {', '.join(SURFACES)}, got {p.stop_surfaces!r}")
    for name in ("window_capacity_min", "max_windows", "free_flight_iterations", "window_chunk_substeps"):
        v = getattr(p, name)
        if isinstance(v, bool) or int(v) != v or v < 1:
            bad(name, f"must be an integer >= 1, got {v!r}")
    if p.ls_unrolled not in (True, False, "auto"):
        bad("ls_unrolled", f"must be true, false or auto, got {p.ls_unrolled!r}")
    for name in ("gated", "solver_unrolled", "chunk_unrolled"):
        if not isinstance(getattr(p, name), bool):
            bad(name, f"must be true or false, got {getattr(p, name)!r}")


def _fmt(x) -> str:
    return " ".join(repr(float(v)) for v in (x if isinstance(x, tuple) else (x,)))


BLADE_SIDES = 20   # MJX warns above 20 vertices on a face (slower, less accurate collisions)


def _blade_vertices(p: MjxBallParams) -> str:
    """The blade disc as a convex prism: a regular BLADE_SIDES-gon of the disc's area (circumradius
    0.8 % over `paddle_radius_m`: corners 0.6 mm outside the disc, flats 0.3 mm inside), +-half thickness.
    MJX's sphere-cylinder contact is an iterative SDF fit that flips its normal to the rim once the
    ball is pressed in deeper than the half thickness (measured: 25 m/s face-on hits came out with a
    spurious 17 rad/s); sphere-convex is analytic and keeps the face normal until the ball centre
    crosses the blade's mid-plane, i.e. until a real pass-through."""
    a = [2 * math.pi * k / BLADE_SIDES for k in range(BLADE_SIDES)]
    rc = p.paddle_radius_m * math.sqrt(2 * math.pi / (BLADE_SIDES * math.sin(2 * math.pi / BLADE_SIDES)))
    v = [(rc * math.cos(t), rc * math.sin(t), z)
         for z in (-p.paddle_half_thickness_m, p.paddle_half_thickness_m) for t in a]
    return " ".join(f"{x:.7g} {y:.7g} {z:.7g}" for x, y, z in v)


def mjcf(p: MjxBallParams) -> str:
    """The ball model's MJCF (the table top at z = 0, world frame of ttjax.constants)."""
    r, m = p.ball_radius_m, p.ball_mass_kg
    i_ball = p.ball_inertia_factor * m * r * r
    hx, hy, hz = C.TABLE_HALF_WIDTH_M, C.TABLE_HALF_LENGTH_M, 0.0125
    nh = p.net_height_m / 2

    def pair(s):
        fr = getattr(p, f"{s}_friction")
        return (f'<pair name="ball_{s}" geom1="ball" geom2="{s}" condim="{getattr(p, f"{s}_condim")}" '
                f'friction="{_fmt((fr[0], fr[0], fr[1], fr[2], fr[2]))}" '
                f'solref="{_fmt((getattr(p, f"{s}_timeconst_s"), getattr(p, f"{s}_dampratio")))}" '
                f'solreffriction="{_fmt((getattr(p, f"{s}_friction_timeconst_s"), 1.0))}" '
                f'solimp="{_fmt(getattr(p, f"{s}_solimp"))}"/>')

    return f"""<mujoco model="ttjax_cell_ball">
  <compiler angle="radian"/>
  <option timestep="{p.dt_s!r}" gravity="0 0 {-p.gravity_mps2!r}" integrator="Euler" cone="elliptic"
          solver="Newton" iterations="{p.solver_iterations}" ls_iterations="{p.ls_iterations}">
    <flag eulerdamp="disable"/>
  </option>
  <default><geom contype="0" conaffinity="0"/></default>
  <asset><mesh name="blade" vertex="{_blade_vertices(p)}"/></asset>
  <worldbody>
    <geom name="table" type="box" pos="0 0 {-hz!r}" size="{hx!r} {hy!r} {hz!r}"/>
    <geom name="net" type="box" pos="0 0 {nh!r}" size="{p.net_half_span_m!r} {p.net_half_thickness_m!r} {nh!r}"/>
    <geom name="floor" type="plane" pos="0 0 {C.FLOOR_Z_M!r}" size="0 0 1"/>
    <body name="ball" pos="0 0 0.5">
      <freejoint name="ball"/>
      <inertial pos="0 0 0" mass="{m!r}" diaginertia="{i_ball!r} {i_ball!r} {i_ball!r}"/>
      <geom name="ball" type="sphere" size="{r!r}"/>
    </body>
    <body name="paddle" pos="0 -1.5 0.3" gravcomp="1">
      <freejoint name="paddle"/>
      <inertial pos="0 0 0" mass="{p.paddle_mass_kg!r}" diaginertia="{_fmt((p.paddle_inertia_kgm2,) * 3)}"/>
      <geom name="paddle" type="mesh" mesh="blade"/>
    </body>
  </worldbody>
  <contact>
    {pair("table")}
    {pair("paddle")}
    {pair("net")}
    {pair("floor")}
  </contact>
</mujoco>"""


# ------------------------------------------------------------------ state and events
@struct.dataclass
class MjxBallState:
    """data: the ball model's mjx.Data; in_contact (4,) bool: each surface of SURFACES touched in
    the last substep (so a contact that spans robot steps is one event); n_pass_throughs int32:
    counted over the episode."""

    data: mjx.Data
    in_contact: jnp.ndarray
    n_pass_throughs: jnp.ndarray


@struct.dataclass
class BallEvents:
    """What happened in one robot step (all from MuJoCo's contacts but net_cross and pass_through).

    paddle_hit / table_bounce / net_hit / floor_hit (bool): a contact with that surface began.
    table_bounce_pos (3,) m: ball centre at the (last) table contact onset.
    n_table_bounces (int32): table contact onsets in the step.
    net_cross (bool) / net_cross_height_m: the centre crossed y = 0 with no net contact in the step;
      the centre's height above the net top at the crossing (as ttjax.ball.StepEvents).
    pass_through (bool) / n_pass_throughs (int32): the centre crossed the blade's mid-plane inside its disc.
    nonfinite (bool): the ball's state is NaN/inf.
    """

    paddle_hit: jnp.ndarray
    table_bounce: jnp.ndarray
    table_bounce_pos: jnp.ndarray
    n_table_bounces: jnp.ndarray
    net_hit: jnp.ndarray
    net_cross: jnp.ndarray
    net_cross_height_m: jnp.ndarray
    floor_hit: jnp.ndarray
    pass_through: jnp.ndarray
    n_pass_throughs: jnp.ndarray
    nonfinite: jnp.ndarray


def air_accel(p: MjxBallParams, v, w_world):
    """Drag and Magnus acceleration of the ball (m/s^2, world): -Kd |v| v + k_M w x v (w in rad/s)."""
    return -p.drag_kd_per_m * jnp.linalg.norm(v) * v + p.magnus_km * jnp.cross(w_world, v)


def air_force(p: MjxBallParams, v, w_world):
    """The same as a force (N, world), what the model gets through xfrc_applied."""
    return p.ball_mass_kg * air_accel(p, v, w_world)


def passes_through_blade(p: MjxBallParams, x0, x1, pos_a, quat_a, pos_b, quat_b):
    """Did the ball centre, from x0 (paddle at pos_a, wxyz quat_a) to x1 (paddle at pos_b, quat_b),
    cross the blade's mid-plane within its radius? (A soft contact too slow for the substep.)"""
    b0 = rotation.quat_to_mat(quat_a).T @ (x0 - pos_a)                  # ball centre, paddle frame
    b1 = rotation.quat_to_mat(quat_b).T @ (x1 - pos_b)
    crossed = (b0[2] * b1[2] < 0) | ((b0[2] != 0) & (b1[2] == 0))
    frac = b0[2] / jnp.where(crossed, b0[2] - b1[2], 1.0)
    at = b0 + frac * (b1 - b0)
    return crossed & (jnp.hypot(at[0], at[1]) < p.paddle_radius_m)


def centre_line_crossing(x0, x1):
    """(crossed the y = 0 plane between x0 and x1, the height z (m) where it did)."""
    y_cross = (x0[1] * x1[1] < 0) | ((x0[1] != 0) & (x1[1] == 0))
    fy = x0[1] / jnp.where(y_cross, x0[1] - x1[1], 1.0)
    return y_cross, x0[2] + fy * (x1[2] - x0[2])


def _while_loop_unrolled(cond_fun, body_fun, init_val, max_iter):
    """mjx.solver._while_loop_scan (the line search's loop: `max_iter` trips, each a cond that turns
    into a no-op once `cond_fun` fails) with its scan unrolled into straight-line code."""
    def _iter(val):
        next_val = body_fun(val)
        return next_val, cond_fun(next_val)

    def _fun(tup, it):
        val, cond = tup
        return jax.lax.cond(cond, _iter, lambda x: (x, False), val), it

    init = (init_val, cond_fun(init_val))
    return jax.lax.scan(_fun, init, None, length=max_iter, unroll=True)[0][0]


@contextlib.contextmanager
def _line_search_unrolled(on: bool):
    """While tracing: mjx's line search loop unrolled (`_while_loop_unrolled`) when `on`."""
    if not on:
        yield
        return
    from mujoco.mjx._src import solver

    if not callable(getattr(solver, "_while_loop_scan", None)):
        raise RuntimeError("ball.mjx.ls_unrolled: this mujoco-mjx has no solver._while_loop_scan "
                           "(the pinned 3.17.0 has); set ls_unrolled: false")
    with unittest.mock.patch.object(solver, "_while_loop_scan", _while_loop_unrolled):
        yield


class MjxBall:
    """The cell's MuJoCo-contact ball. `init` and `step` are pure functions of arrays (jit / vmap
    them; `duration_s` is a Python float and static)."""

    def __init__(self, params: MjxBallParams = MjxBallParams()):
        validate(params)
        self.params = params
        self.mj_model = mujoco.MjModel.from_xml_string(mjcf(params))
        self.model = mjx.put_model(self.mj_model)
        ids = lambda kind, name: mujoco.mj_name2id(self.mj_model, kind, name)  # noqa: E731
        self._ball_geom = ids(mujoco.mjtObj.mjOBJ_GEOM, "ball")
        self._surface_geoms = tuple(ids(mujoco.mjtObj.mjOBJ_GEOM, s) for s in SURFACES)
        self._ball_body = ids(mujoco.mjtObj.mjOBJ_BODY, "ball")
        # qpos/qvel layout: ball free joint then paddle free joint.
        assert self.mj_model.nq == 14 and self.mj_model.nv == 12

    def mjx_step(self, model, d):
        """One mjx.step of `model` (this ball's, its timestep set by the caller). With
        `solver_unrolled`, the Newton solver's iterations run as a fixed sequence: mjx.forward with
        one iteration, then mjx.solve warm-started from its result for each further one, then
        mjx.euler. No while loop (on a GPU each trip of mjx's loop is a host round trip) and no early
        exit, so never fewer iterations than the loop would run."""
        unroll = self.params.ls_unrolled
        with _line_search_unrolled(jax.default_backend() != "cpu" if unroll == "auto" else unroll):
            if not self.params.solver_unrolled:
                return mjx.step(model, d)
            m1 = model.replace(opt=model.opt.replace(iterations=1))
            d = mjx.forward(m1, d)
            for _ in range(self.params.solver_iterations - 1):
                d = mjx.solve(m1, d.replace(qacc_warmstart=d.qacc))
            return mjx.euler(m1, d)

    # ----------------------------------------------------------- state I/O
    def _set_paddle(self, d, pos, quat, vel, ang_vel_local):
        return d.replace(qpos=d.qpos.at[7:10].set(pos).at[10:14].set(quat),
                         qvel=d.qvel.at[6:9].set(vel).at[9:12].set(ang_vel_local))

    def init(self, pos, vel, spin, paddle_pos, paddle_rot) -> MjxBallState:
        """A ball at `pos` (3,) m with `vel` (3,) m/s and world-frame `spin` (3,) rad/s; the paddle
        at rest at `paddle_pos` (3,) m, `paddle_rot` (3, 3) (columns: paddle axes, normal rot[:, 2])."""
        f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        d = mjx.make_data(self.model)
        qb = jnp.asarray([1.0, 0.0, 0.0, 0.0], jnp.float32)
        d = d.replace(qpos=d.qpos.at[0:3].set(f(pos)).at[3:7].set(qb),
                      qvel=d.qvel.at[0:3].set(f(vel)).at[3:6].set(f(spin)))  # identity quat: local = world
        d = self._set_paddle(d, f(paddle_pos), rotation.mat_to_quat(f(paddle_rot)), jnp.zeros(3), jnp.zeros(3))
        return MjxBallState(data=d, in_contact=jnp.zeros(len(SURFACES), bool),
                            n_pass_throughs=jnp.zeros((), jnp.int32))

    @staticmethod
    def ball(st: MjxBallState):
        """(pos (3,) m, vel (3,) m/s, world-frame spin (3,) rad/s) of the ball."""
        q = st.data.qpos
        rot = rotation.quat_to_mat(q[3:7])
        return q[0:3], st.data.qvel[0:3], rot @ st.data.qvel[3:6]

    # ----------------------------------------------------------- stepping
    def _contacts(self, d):
        """(4,) bool: a ball contact with each surface is on (dist < 0) in this collision pass."""
        c = d._impl.contact
        on = c.dist < 0
        g = c.geom
        return jnp.stack([jnp.any(on & (((g[:, 0] == self._ball_geom) & (g[:, 1] == s))
                                        | ((g[:, 1] == self._ball_geom) & (g[:, 0] == s))))
                          for s in self._surface_geoms])

    def step(self, st: MjxBallState, paddle_pos0, paddle_rot0, paddle_pos1, paddle_rot1,
             duration_s: float):
        """Advance `duration_s` (s, a Python float: the robot's physics step) in
        n = ceil(duration_s / dt_s) equal substeps (lax.scan), the paddle moving from pose0 to pose1
        at constant linear velocity and constant body-frame angular velocity.
        Returns (state, BallEvents of the step)."""
        p = self.params
        n = max(1, int(math.ceil(duration_s / p.dt_s - 1e-9)))
        h = duration_s / n
        model = self.model.replace(opt=self.model.opt.replace(timestep=jnp.float32(h)))
        f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        p0, p1 = f(paddle_pos0), f(paddle_pos1)
        q0 = rotation.mat_to_quat(f(paddle_rot0))
        q1 = rotation.mat_to_quat(f(paddle_rot1))
        q1 = q1 * jnp.where(jnp.dot(q0, q1) < 0, -1.0, 1.0)
        q_rel = rotation.quat_mul(q0 * jnp.asarray([1.0, -1.0, -1.0, -1.0]), q1)  # q0^-1 q1 (body frame)
        q_rel = q_rel * jnp.where(q_rel[0] < 0, -1.0, 1.0)
        w_local = rotation.quat_log(q_rel) / duration_s                     # rad/s, paddle frame
        v_pad = (p1 - p0) / duration_s
        ball_body = self._ball_body

        def pose(t):
            return p0 + v_pad * t, rotation.quat_mul(q0, rotation.quat_exp(w_local * t))

        def substep(carry, i):
            d, prev_on = carry
            t0 = i * h
            pos_a, quat_a = pose(t0)
            d = self._set_paddle(d, pos_a, quat_a, v_pad, w_local)
            x0 = d.qpos[0:3]
            v = d.qvel[0:3]
            w = rotation.quat_to_mat(d.qpos[3:7]) @ d.qvel[3:6]
            d = d.replace(xfrc_applied=d.xfrc_applied.at[ball_body, 0:3].set(air_force(p, v, w)))
            d = self.mjx_step(model, d)
            on = self._contacts(d)                                           # from this substep's collision pass
            onset = on & ~prev_on
            x1 = d.qpos[0:3]
            pos_b, quat_b = pose(t0 + h)
            through = passes_through_blade(p, x0, x1, pos_a, quat_a, pos_b, quat_b)
            y_cross, z_cross = centre_line_crossing(x0, x1)
            out = dict(onset=onset, on=on, through=through, y_cross=y_cross, z_cross=z_cross, x_at=x0)
            return (d, on), out

        (d, on), o = jax.lax.scan(substep, (st.data, st.in_contact), jnp.arange(n, dtype=jnp.float32))
        # Leave the paddle at pose1 with its velocity (what the next step starts from).
        d = self._set_paddle(d, p1, q1, v_pad, w_local)
        table, paddle, net, floor = (o["onset"][:, k] for k in range(4))
        n_tb = jnp.sum(table).astype(jnp.int32)
        last_tb = jnp.argmax(jnp.where(table, jnp.arange(n), -1))
        net_any = jnp.any(o["on"][:, 2])
        cross = jnp.any(o["y_cross"]) & ~net_any
        last_c = jnp.argmax(jnp.where(o["y_cross"], jnp.arange(n), -1))
        n_pt = jnp.sum(o["through"]).astype(jnp.int32)
        finite = jnp.all(jnp.isfinite(d.qpos[0:7])) & jnp.all(jnp.isfinite(d.qvel[0:6]))
        ev = BallEvents(
            paddle_hit=jnp.any(paddle), table_bounce=n_tb > 0,
            table_bounce_pos=jnp.where(n_tb > 0, o["x_at"][last_tb], jnp.zeros(3)),
            n_table_bounces=n_tb, net_hit=jnp.any(net), net_cross=cross,
            net_cross_height_m=jnp.where(cross, o["z_cross"][last_c] - p.net_height_m, 0.0),
            floor_hit=jnp.any(floor), pass_through=n_pt > 0, n_pass_throughs=n_pt, nonfinite=~finite)
        return MjxBallState(data=d, in_contact=on, n_pass_throughs=st.n_pass_throughs + n_pt), ev
