"""Per-step impact and crossing events of the ball, and the host-side summary of a rollout's
events (table bounces, net crossings, landing side, how the flight ended) for the CLI."""

from __future__ import annotations


import jax.numpy as jnp
import numpy as np
from flax import struct

from ttjax import constants as C


@struct.dataclass
class StepEvents:
    """What happened inside one step. Times are offsets from the start of the step (s).

    table_bounce / table_bounce_pos (3,) / table_bounce_time_s: a bounce on the table top
      (the last one if the step held two).
    net_hit / net_hit_time_s: the ball struck the net (and was reflected with net_restitution).
    net_cross / net_cross_height_m / net_cross_time_s: the ball centre crossed y = 0 without
      striking the net; height of the centre above the net top at the crossing.
    floor_hit / floor_hit_time_s, paddle_hit / paddle_hit_pos (3,) / paddle_hit_time_s.
    unresolved_contact: the step held more contacts than `BallModel.max_impacts_per_step`
      (a ball resting or rattling on a surface) and the contact-free rest of the step went
      into the table, floor, net or paddle; a ball in the table or floor is pushed back out.
    nonfinite: the state became NaN/inf (blown-up physics): count it, never train on it.
    """

    table_bounce: jnp.ndarray
    table_bounce_pos: jnp.ndarray
    table_bounce_time_s: jnp.ndarray
    net_hit: jnp.ndarray
    net_hit_time_s: jnp.ndarray
    net_cross: jnp.ndarray
    net_cross_height_m: jnp.ndarray
    net_cross_time_s: jnp.ndarray
    floor_hit: jnp.ndarray
    floor_hit_time_s: jnp.ndarray
    paddle_hit: jnp.ndarray
    paddle_hit_pos: jnp.ndarray
    paddle_hit_time_s: jnp.ndarray
    unresolved_contact: jnp.ndarray
    nonfinite: jnp.ndarray

    @classmethod
    def none(cls) -> "StepEvents":
        f, z, z3 = jnp.bool_(False), jnp.float32(0.0), jnp.zeros(3, jnp.float32)
        return cls(table_bounce=f, table_bounce_pos=z3, table_bounce_time_s=z, net_hit=f,
                   net_hit_time_s=z, net_cross=f, net_cross_height_m=z, net_cross_time_s=z,
                   floor_hit=f, floor_hit_time_s=z, paddle_hit=f, paddle_hit_pos=z3,
                   paddle_hit_time_s=z, unresolved_contact=f, nonfinite=f)


def _side(y: float) -> str:
    return "robot" if y < 0 else "opponent"


def summarize_rollout(states, events: StepEvents, dt_s: float, t0_s: float = 0.0) -> dict:
    """Events of one ball's rollout (`states` with n + 1 rows, `events` with n) as plain
    Python: bounces, net crossings, landing side (of the first table bounce: robot y < 0,
    opponent y > 0, or off_table), and the end (first floor or net hit, else duration).
    `end.step` is the index in `states` of the last state of the flight (the state at the end
    of the step with the floor or net hit)."""
    ev = {k: np.asarray(v) for k, v in vars(events).items()}
    n = ev["table_bounce"].shape[0]
    step_t = t0_s + dt_s * np.arange(n)
    ended = np.flatnonzero(ev["floor_hit"] | ev["net_hit"] | ev["nonfinite"])
    last = int(ended[0]) if ended.size else n - 1

    def times(kind):
        idx = np.flatnonzero(ev[kind][: last + 1])
        return idx, step_t[idx] + ev[f"{kind}_time_s"][idx]

    idx, t = times("table_bounce")
    bounces = [{"t_s": float(ti), "pos_m": ev["table_bounce_pos"][i].tolist(),
                "side": _side(float(ev["table_bounce_pos"][i][1]))} for i, ti in zip(idx, t)]
    idx, t = times("net_cross")
    crossings = [{"t_s": float(ti), "height_above_net_m": float(ev["net_cross_height_m"][i])}
                 for i, ti in zip(idx, t)]
    idx, t = times("paddle_hit")
    paddle_hits = [{"t_s": float(ti), "pos_m": ev["paddle_hit_pos"][i].tolist()} for i, ti in zip(idx, t)]

    pos, vel, spin = (np.asarray(a)[last + 1] for a in (states.pos, states.vel, states.spin))
    if ended.size:
        kind = "nonfinite" if ev["nonfinite"][last] else ("net" if ev["net_hit"][last] else "floor")
        t_end = step_t[last] + (dt_s if kind == "nonfinite" else ev[f"{kind}_hit_time_s"][last])
    else:
        kind, t_end = "duration", t0_s + dt_s * n
    return {
        "table_bounces": bounces,
        "net_crossings": crossings,
        "paddle_hits": paddle_hits,
        "landing_side": bounces[0]["side"] if bounces else "off_table",
        "end": {"reason": kind, "t_s": float(t_end), "step": last + 1,
                "state": {"pos_m": pos.tolist(), "vel_mps": vel.tolist(), "spin_radps": spin.tolist()}},
        "counts": {"unresolved_contact": int(ev["unresolved_contact"][: last + 1].sum()),
                   "nonfinite": int(ev["nonfinite"][: last + 1].sum())},
        "net_height_m": C.NET_HEIGHT_M,
    }


def count_faults(events: StepEvents) -> dict:
    """Totals of the fault flags over any batch/time axes (jit-friendly)."""
    return {"unresolved_contact": jnp.sum(events.unresolved_contact),
            "nonfinite": jnp.sum(events.nonfinite)}


