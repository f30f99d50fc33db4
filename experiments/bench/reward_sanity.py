"""Reward sanity check: does the shaped rally reward (seed 000 Table 5) pay a hitter more than idling?

Rolls one episode per env on the same throws (S2R-Oracle by default) for three policies - zero
action, a random smooth policy, the scripted IK hitter of ttjax/scripted.py - and prints each
policy's mean total shaped reward, each term's mean episode sum (State.metrics `r_<term>`, unweighted
and weighted), mean C.1 sparse reward, hit and return rates.

Usage: python experiments/bench/reward_sanity.py --json [--envs 96] [--weights sim|real]
   [--distribution s2r_oracle] [--kinematics chain|mjx] [--gains 0.25,0.5,0.75] [--seed 0] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from envs import rewards  # noqa: E402
from envs.rally import RallyConfig, RallyEnv  # noqa: E402
from ttjax import scripted  # noqa: E402
from ttjax.cli.bench import device_name  # noqa: E402
from ttjax.runs import write_json  # noqa: E402

SMOOTH_SPEED_SHARE = 0.3   # random smooth policy: amplitude as a share of each joint's speed limit
SMOOTH_HZ = (0.3, 2.0)     # its per-joint sinusoid frequencies are drawn in this band


def _smooth_params(key):
    k_f, k_p, k_a = jax.random.split(key, 3)
    freq = jax.random.uniform(k_f, (8,), minval=SMOOTH_HZ[0], maxval=SMOOTH_HZ[1])
    phase = jax.random.uniform(k_p, (8,), maxval=2 * jnp.pi)
    amp = jax.random.uniform(k_a, (8,), minval=0.5, maxval=1.0)
    return freq, phase, amp


def rollout(env, policy: str, keys, gain=1.0):
    """Per-env episode sums of reward, sparse reward, each term, hit and land flags.

    `gain` scales the scripted command (0: idle, 1: the scripted hitter): the reward along that line
    shows whether a learner starting still finds an uphill path toward hitting."""
    T = env.config.episode_steps

    def episode(k, gain):
        k_env, k_pol = jax.random.split(k)
        s = env.reset(k_env)
        plan = scripted.plan(env, s.info["throw"])
        freq, phase, amp = _smooth_params(k_pol)

        def act(s):
            if policy == "zero":
                return jnp.zeros(8, jnp.float32)
            if policy == "smooth":
                t = s.info["step"].astype(jnp.float32) * env.dt
                return SMOOTH_SPEED_SHARE * env.limits.qd_max * amp * jnp.sin(2 * jnp.pi * freq * t + phase)
            return gain * scripted.action(env, s, plan)

        def body(carry, _):
            s, tot = carry
            s = env.step(s, act(s))   # finished episodes are absorbing: they pay 0 from then on
            m = s.metrics
            row = jnp.stack([s.reward, m["sparse_reward"], m["hit"], m["land_opponent"], m["physics_fault"],
                             *[m[f"r_{t}"] for t in rewards.TERMS]])
            return (s, tot + row), None

        (s, tot), _ = jax.lax.scan(body, (s, jnp.zeros(5 + len(rewards.TERMS))), None, length=T)
        return tot, s.info["throw"].valid

    return _compiled(env, policy, episode)(keys, jnp.asarray(gain, jnp.float32))


_CACHE = {}


def _compiled(env, policy, episode):
    if (id(env), policy) not in _CACHE:
        _CACHE[(id(env), policy)] = jax.jit(jax.vmap(episode, in_axes=(0, None)))
    return _CACHE[(id(env), policy)]


def summarize(env, tot, valid) -> dict:
    v = valid.astype(jnp.float32)
    n = jnp.maximum(v.sum(), 1.0)
    mean = lambda x: float((x * v).sum() / n)  # noqa: E731
    w = env.reward_spec.weights
    terms = {t: {"mean_sum": mean(tot[:, 5 + i]), "weighted": mean(tot[:, 5 + i]) * float(w[i])}
             for i, t in enumerate(rewards.TERMS)}
    return {"total_reward": mean(tot[:, 0]), "sparse_reward": mean(tot[:, 1]),
            "hit_rate": mean(tot[:, 2] > 0), "return_rate": mean(tot[:, 3] > 0),
            "physics_faults": int(tot[:, 4].sum()), "terms": terms}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, default=96)
    p.add_argument("--weights", default="sim", choices=["sim", "real"])
    p.add_argument("--distribution", default="s2r_oracle")
    p.add_argument("--kinematics", default="chain", choices=["chain", "mjx"])
    p.add_argument("--policies", default="zero,smooth,scripted")
    p.add_argument("--gains", default="", help="also the scripted command scaled by each gain, e.g. 0.25,0.5,0.75")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    env = RallyEnv(RallyConfig(kinematics=a.kinematics, ball_distribution=a.distribution,
                               reward_weights=a.weights))
    keys = jax.random.split(jax.random.key(a.seed), a.envs)   # the same throws for every policy
    t0 = time.perf_counter()
    res = {"policies": {}}
    for name in a.policies.split(","):
        tot, valid = rollout(env, name, keys)
        res["policies"][name] = summarize(env, tot, valid)
    for g in [float(x) for x in a.gains.split(",") if x]:
        tot, valid = rollout(env, "scripted", keys, g)
        res["policies"][f"scripted_x{g:g}"] = summarize(env, tot, valid)
    res.update({"envs": a.envs, "weights": a.weights, "distribution": a.distribution, "kinematics": a.kinematics,
                "seed": a.seed, "episode_steps": env.config.episode_steps, "device": device_name(),
                "wall_s": time.perf_counter() - t0})
    if a.out:
        write_json(a.out, res)
    if a.json:
        print(json.dumps(res))
    else:
        for name, r in res["policies"].items():
            terms = " ".join(f"{t}={d['weighted']:+.2f}" for t, d in r["terms"].items())
            print(f"{name:9s} total {r['total_reward']:+.3f} sparse {r['sparse_reward']:+.3f} "
                  f"hit {r['hit_rate']:.1%} return {r['return_rate']:.1%} | {terms}")
        print(f"({a.envs} envs, {a.weights} weights, {res['device']}, {res['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
