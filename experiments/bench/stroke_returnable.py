"""Are the stroke task's incoming balls returnable at all? An action grid search per ball.

    python experiments/bench/stroke_returnable.py [--balls 32] [--grid 15] [--incoming launched]
        [--racket-friction 1.0] [--json]

For each of `--balls` evaluation balls, every action of a grid^3 lattice over [-1, 1]^3 (racket
speed, beta, gamma) is struck through envs.stroke; prints the fraction of balls with at least
one successful action, the best-action Eq. 17 distance (cm), and how many grid actions succeed.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--balls", type=int, default=32)
    p.add_argument("--grid", type=int, default=15)
    p.add_argument("--incoming", choices=("launched", "uniform"), default="launched")
    p.add_argument("--racket-friction", type=float, default=None)
    p.add_argument("--racket-restitution", type=float, default=None)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    from envs import stroke as S

    over = {"ranges": "evaluation", "incoming": args.incoming}
    if args.racket_friction is not None:
        over["racket_friction"] = args.racket_friction
    if args.racket_restitution is not None:
        over["racket_restitution"] = args.racket_restitution
    env = S.make_env(**over)
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1000), args.balls))
    g = jnp.linspace(-1.0, 1.0, args.grid)
    grid = jnp.stack(jnp.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)

    @jax.jit
    def per_ball(st):
        out = jax.vmap(lambda a: env.step(st, a))(grid)
        m = out.metrics
        ok = m["success"] > 0
        dist = jnp.where(ok, m["distance_m"], jnp.inf)
        return jnp.any(ok), jnp.min(dist), jnp.mean(ok), jnp.mean(m["long_or_wide"]), jnp.mean(m["net_hit"])

    t = time.perf_counter()
    res = jax.lax.map(per_ball, states)
    res = [np.asarray(r) for r in res]
    wall = time.perf_counter() - t
    any_ok, best, frac, long_, net = res
    out = {"device": f"{jax.devices()[0].platform}, {os.cpu_count()} cores (shared)",
           "incoming": args.incoming, "balls": args.balls, "grid": args.grid,
           "racket_friction": float(env.config.racket_friction),
           "racket_restitution": float(env.config.racket_restitution),
           "returnable_fraction": float(any_ok.mean()),
           "best_distance_cm_median": float(np.median(best[any_ok]) * 100) if any_ok.any() else None,
           "best_distance_cm_mean": float(np.mean(best[any_ok]) * 100) if any_ok.any() else None,
           "successful_actions_fraction_mean": float(frac.mean()),
           "long_or_wide_fraction": float(long_.mean()), "net_fraction": float(net.mean()),
           "wall_s": wall,
           "unreturnable_balls_seed_state": np.asarray(states.info["true_seed"])[~any_ok][:, 1:9].round(2).tolist()}
    print(json.dumps(out))
    if args.json:
        path = Path(__file__).with_name(f"stroke_returnable_{args.incoming}.json")
        path.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
