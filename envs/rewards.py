"""Rewards of the i-S2R rally task: the 11 terms of seed 000 Table 5 and the sparse reward of C.1.

Table 5 names the terms and their ranges only; each term's exact definition is ours and is
written here and next to its code. Weights (sim and real sets) and shape parameters:
ttjax/data/rewards.yaml (the weights and ranges are Table 5's; the shape parameters are ours).

Ball phases, reached in order within an episode: 0 incoming, 1 hit by the paddle, 2 crossed the
net toward the opponent above it, 3 landed on the opponent half. Terms are paid as increments when
they happen, so an episode's sum of each term lies in the Table 5 range.

The approach score a in [0, 1]: before the hit, a = s_a * max(0, 1 - d_min / R_a), d_min the closest
paddle-centre to ball-centre distance so far in the episode (checked at every physics substep),
R_a `approach_radius_m`, s_a `approach_share` (the share of the hit unit a near miss can earn);
a = 1 from the hit on. It is a running best, so it never decreases.
The ladder progress p = (a + [crossed the net] + [landed on the opponent half]) / 3 in [0, 1].
 (1) state_transition [0, 5]: the increments of a (the "hit" unit of the phase ladder paid as the
     paddle closes in on the ball, and its remainder at the hit), +1 for crossing the net, +1 for
     landing plus a bonus 2 * max(0, 1 - d / R) with d the distance of the landing point to the
     target (centre of the opponent half) and R `landing_bonus_radius_m`.
 (2) net_clearance [0, 1]: at the crossing of a hit ball, max(0, 1 - |h - h*| / h*), h the height
     above the net top, h* `net_target_height_m`.
 (3) hit_and_land [0, 1]: +1 when a hit ball lands on the opponent half.
 (4) real_fault {-2, 0}: -2 once if the episode faults (physics fault, or the paddle strikes the
     table); only the real weight set uses it (the real robot's fault signal).
 (5)-(8) episodic, paid once at the episode's end, each p * (1 - mean over its policy steps of a
     per-step cost in [0, 1]) (so in [0, 1]): the smoothness of the stroke, worth as much as the
     ball got up the ladder (a return earns the full value; a near miss at most s_a / 3), so
     smoothness can never pay more than getting the ball further:
     (5) jerk: max_j min(1, |jerk_j| / (qdd_max_j / jerk_ref_s)), jerk from commanded velocities;
     (6) acceleration: max_j min(1, relu(|qdd_j| / qdd_max_j - f) / (1 - f)), f soft_limit_fraction;
     (7) velocity: the same with |qd_j| / qd_max_j;
     (8) joint angle: max_j min(1, relu(|q_j - c_j| / h_j - m) / (1 - m)), c, h the centre and half
         range of joint j, m `joint_margin_fraction`.
 (9) collision [-T, 0]: -1 per step in which the paddle blade reaches below the table surface over
     the table (the only collision pair the env models: robot geoms collide with nothing in MJX).
 (10) paddle_height [-T, 0]: -min(1, (z_min - z) / z_min) per step over the table when the paddle
     centre is below z_min = `paddle_min_height_m`.
 (11) style [-T, 0]: once the ball has been out of play for the robot (hit, or past it) for more than
     `home_return_s`, -min(1, ||q - q_home|| / home_scale) per step: be back at the home pose before
     the next ball, as the real robot is between balls (seed 000 D.1), but follow through freely.

Changed (after experiments/bench/reward_sanity.py, CPU 2 cores shared, 64 S2R-Oracle throws, sim
weights: idle +2.02, random smooth +0.66, the scripted hitter of ttjax/scripted.py -10.10 although it
hits 77 %): (1) paid nothing before a hit, so learning saw no signal toward hitting; now the hit unit is
paid by the approach score. (5)-(8) paid 1 each to a robot that does nothing (2.0 weighted: what BGS
found); now they are scaled by a. (11) charged every step from the hit on (-12.9 for the hitter:
the follow-through and the way home); now only after the return time. The landing bonus, the
ranges and the weights are as before.
Changed again (after 1500 BGS updates on an H100 from the imitation warm start: the shaped return
rose 2.07 -> 2.11 while the hit rate fell 47 -> 33 % and the return rate 14 -> 4 %): a near miss
earned the whole hit unit but for a sliver (a -> 1 as d -> 0) and, with (5)-(8) scaled by a, almost
all of their 2.0, so a smooth stroke that misses beat a fast one that hits. Now a near miss earns
at most s_a of the hit unit, and (5)-(8) scale with the ladder progress p instead of a.
Sparse (C.1): +1 at the hit, +1 more when it lands on the opponent half; a fault sets the
episode's total to -2 (the step pays -2 minus what was already paid).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import yaml
from flax import struct

from ttjax import constants
from ttjax.errors import InputError

WEIGHTS_PATH = Path(__file__).resolve().parent.parent / "ttjax" / "data" / "rewards.yaml"

TERMS = ("state_transition", "net_clearance", "hit_and_land", "real_fault", "episodic_jerk",
         "episodic_accel", "episodic_velocity", "episodic_joint_angle", "collision",
         "paddle_height", "style")
INCOMING, HIT, CROSSED, LANDED = 0, 1, 2, 3


@struct.dataclass
class RewardSpec:
    """Weights (11,) of one set and the shape parameters of the term definitions."""

    weights: jax.Array
    landing_target_m: jax.Array
    landing_bonus_radius_m: float = struct.field(pytree_node=False, default=0.685)
    net_target_height_m: float = struct.field(pytree_node=False, default=0.15)
    soft_limit_fraction: float = struct.field(pytree_node=False, default=0.8)
    jerk_ref_s: float = struct.field(pytree_node=False, default=0.05)
    joint_margin_fraction: float = struct.field(pytree_node=False, default=0.9)
    paddle_min_height_m: float = struct.field(pytree_node=False, default=0.15)
    home_scale_rad: float = struct.field(pytree_node=False, default=1.0)
    approach_radius_m: float = struct.field(pytree_node=False, default=0.5)
    approach_share: float = struct.field(pytree_node=False, default=0.5)
    home_return_s: float = struct.field(pytree_node=False, default=0.6)
    sparse_hit: float = struct.field(pytree_node=False, default=1.0)
    sparse_land: float = struct.field(pytree_node=False, default=1.0)
    sparse_fault: float = struct.field(pytree_node=False, default=-2.0)


def load_spec(weight_set: str = "sim", path: str | Path | None = None) -> RewardSpec:
    """Table 5's `sim` or `real` weight column and our shape parameters."""
    path = Path(path) if path is not None else WEIGHTS_PATH
    if not path.is_file():
        raise InputError("reward table not found", file=str(path))
    data = yaml.safe_load(path.read_text()) or {}
    if weight_set not in ("sim", "real"):
        raise InputError(f"must be 'sim' or 'real', got {weight_set!r}", field="reward_weights")
    terms = data.get("terms") or {}
    missing = [t for t in TERMS if t not in terms or weight_set not in terms[t]]
    if missing:
        raise InputError(f"terms {missing} lack a '{weight_set}' weight", file=str(path), field="terms")
    shape = dict(data.get("shape") or {})
    sparse = data.get("sparse_eval") or {}
    target = shape.pop("landing_target_m", [0.0, constants.TABLE_HALF_LENGTH_M / 2])
    return RewardSpec(weights=jnp.asarray([float(terms[t][weight_set]) for t in TERMS], jnp.float32),
                      landing_target_m=jnp.asarray(target, jnp.float32),
                      sparse_hit=float(sparse.get("hit", 1.0)), sparse_land=float(sparse.get("land_opponent", 1.0)),
                      sparse_fault=float(sparse.get("fault", -2.0)),
                      **{k: float(v) for k, v in shape.items()})


@struct.dataclass
class RewardAccum:
    """Per-episode reward state: the ball phase and running sums of the episodic costs."""

    phase: jax.Array          # int32
    out_of_play: jax.Array    # bool: the robot's part of the play is over (hit or missed)
    faulted: jax.Array        # bool
    sparse_paid: jax.Array    # float32
    steps: jax.Array          # float32 policy steps so far
    approach: jax.Array       # float32 approach score a in [0, 1] (running best; 1 after the hit)
    out_of_play_s: jax.Array  # float32 time since the ball went out of play for the robot
    cost_jerk: jax.Array
    cost_accel: jax.Array
    cost_velocity: jax.Array
    cost_joint_angle: jax.Array

    @classmethod
    def zeros(cls) -> "RewardAccum":
        z = jnp.zeros((), jnp.float32)
        return cls(jnp.zeros((), jnp.int32), jnp.zeros((), bool), jnp.zeros((), bool), z, z, z, z, z, z, z, z)


@struct.dataclass
class StepFacts:
    """What happened in one policy step, for the rewards (all scalars unless noted)."""

    paddle_hit: jax.Array
    net_cross_out: jax.Array       # crossed y = 0 above the net, moving toward the opponent
    net_cross_height_m: jax.Array
    bounce_opponent: jax.Array     # a table bounce at y > 0
    bounce_pos_m: jax.Array        # (3,)
    ball_past_robot: jax.Array     # the incoming ball can no longer be hit
    paddle_into_table: jax.Array
    paddle_over_table: jax.Array
    paddle_height_m: jax.Array
    paddle_ball_dist_m: jax.Array  # closest paddle-centre to ball-centre distance over the step's substeps
    fault: jax.Array               # physics fault this step
    q: jax.Array                   # (8,) joint positions after the step
    qd_cmd: jax.Array              # (8,) safe command of this step
    qd_cmd_prev: jax.Array         # (8,)
    qd_cmd_prev2: jax.Array        # (8,)


def _soft(x, f):
    return jnp.minimum(1.0, jax.nn.relu(x - f) / (1.0 - f))


def step_rewards(spec: RewardSpec, acc: RewardAccum, facts: StepFacts, done: jax.Array,
                 q_mid, q_half, q_home, qd_max, qdd_max, dt_s: float):
    """(reward, terms (11,) unweighted, sparse, new accum) for one policy step.

    `done` is whether this step ends the episode (the episodic terms are paid then).
    """
    f32 = lambda b: jnp.asarray(b, jnp.float32)  # noqa: E731
    hit = (acc.phase == INCOMING) & facts.paddle_hit
    phase = jnp.where(hit, HIT, acc.phase)
    crossed = (phase == HIT) & facts.net_cross_out
    phase = jnp.where(crossed, CROSSED, phase)
    landed = (phase == CROSSED) & facts.bounce_opponent
    phase = jnp.where(landed, LANDED, phase)

    # The approach score: the hit unit of the phase ladder, paid as the paddle closes in.
    d_ball = jnp.where(jnp.isfinite(facts.paddle_ball_dist_m), facts.paddle_ball_dist_m, jnp.inf)
    closeness = spec.approach_share * jnp.maximum(0.0, 1.0 - d_ball / spec.approach_radius_m)
    approach = jnp.where(phase >= HIT, 1.0,
                         jnp.where(acc.phase == INCOMING, jnp.maximum(acc.approach, closeness), acc.approach))
    dist = jnp.linalg.norm(facts.bounce_pos_m[:2] - spec.landing_target_m)
    bonus = 2.0 * jnp.maximum(0.0, 1.0 - dist / spec.landing_bonus_radius_m)
    r_transition = (approach - acc.approach) + f32(crossed) + f32(landed) * (1.0 + bonus)
    h_err = jnp.abs(facts.net_cross_height_m - spec.net_target_height_m) / spec.net_target_height_m
    r_net = f32(crossed) * jnp.maximum(0.0, 1.0 - h_err)
    r_hit_land = f32(landed)

    collision = facts.paddle_into_table & facts.paddle_over_table
    fault_now = (facts.fault | collision) & ~acc.faulted
    r_fault = f32(fault_now) * spec.sparse_fault

    # Per-step costs of the episodic terms (5)-(8), averaged at the end.
    qdd = (facts.qd_cmd - facts.qd_cmd_prev) / dt_s
    jerk = (facts.qd_cmd - 2.0 * facts.qd_cmd_prev + facts.qd_cmd_prev2) / (dt_s * dt_s)
    c_jerk = jnp.max(jnp.minimum(1.0, jnp.abs(jerk) * spec.jerk_ref_s / qdd_max))
    c_acc = jnp.max(_soft(jnp.abs(qdd) / qdd_max, spec.soft_limit_fraction))
    c_vel = jnp.max(_soft(jnp.abs(facts.qd_cmd) / qd_max, spec.soft_limit_fraction))
    c_ang = jnp.max(_soft(jnp.abs(facts.q - q_mid) / q_half, spec.joint_margin_fraction))
    steps = acc.steps + 1.0
    sums = (acc.cost_jerk + c_jerk, acc.cost_accel + c_acc, acc.cost_velocity + c_vel,
            acc.cost_joint_angle + c_ang)
    progress = (approach + f32(phase >= CROSSED) + f32(phase >= LANDED)) / 3.0
    episodic = [f32(done) * progress * (1.0 - s / steps) for s in sums]

    r_collision = -f32(collision)
    low = jnp.minimum(1.0, jax.nn.relu(spec.paddle_min_height_m - facts.paddle_height_m)
                      / spec.paddle_min_height_m)
    r_height = -f32(facts.paddle_over_table) * low
    out_of_play = acc.out_of_play | hit | facts.ball_past_robot
    out_s = jnp.where(out_of_play, acc.out_of_play_s + dt_s, 0.0)
    r_style = -f32(out_s > spec.home_return_s) * jnp.minimum(1.0, jnp.linalg.norm(facts.q - q_home)
                                                               / spec.home_scale_rad)

    terms = jnp.stack([r_transition, r_net, r_hit_land, r_fault, *episodic, r_collision, r_height, r_style])
    reward = jnp.dot(spec.weights, terms)

    faulted = acc.faulted | fault_now
    sparse_normal = f32(hit) * spec.sparse_hit + f32(landed) * spec.sparse_land
    sparse = jnp.where(fault_now, spec.sparse_fault - acc.sparse_paid,
                       jnp.where(faulted, 0.0, sparse_normal))
    new = RewardAccum(phase=phase, out_of_play=out_of_play, faulted=faulted,
                      sparse_paid=acc.sparse_paid + sparse, steps=steps, cost_jerk=sums[0],
                      cost_accel=sums[1], cost_velocity=sums[2], cost_joint_angle=sums[3],
                      approach=approach, out_of_play_s=out_s)
    return reward, terms, sparse, new
