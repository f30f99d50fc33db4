"""Where a trained rally policy misses: its hit and return rates per cell of where the incoming
ball bounces on the robot's half (3 x 3, rows from the net outward, as Figures 16/17), and by the
throw's speed, on one player's throws; a heatmap PNG and a JSON beside it.

    python experiments/bench/miss_map.py experiments/results/h200_bgs_warm_24700 --turns 1024 \
        --out experiments/results/h200_bgs_warm_24700/miss_map

Reads the run folder's policy (`ttjax train` output); the throws are the run's player's unless
--player says otherwise. Every robot turn is one episode of the rally env (make_turn_runner).
--scripted plays the scripted controller (the warm start's teacher) on the same throws instead.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from ttjax import constants  # noqa: E402
from ttjax import eval as ev  # noqa: E402
from ttjax import policies  # noqa: E402
from ttjax.cli.bench import device_name  # noqa: E402
from ttjax.runs import plt, save_figure, write_json  # noqa: E402
from ttjax.trainers import rally  # noqa: E402


def load(run_dir, player=None):
    """(config, theta, normaliser, rally env, player) of a run folder, on `player`'s throws."""
    cfg, theta, norm, _ = ev.load_run(run_dir)
    player = player or cfg.player
    cfg = dataclasses.replace(cfg, player=player, env={**dict(cfg.env), "ball_distribution": player})
    return cfg, theta, norm, rally.make_env(cfg, player), player


def turn_keys(seed: int, turns: int, batch: int) -> list:
    """The episode keys, one (batch, 2) array per batch: the same throws for every script that asks."""
    key, out = jax.random.PRNGKey(seed), []
    for _ in range(-(-turns // batch)):
        key, k = jax.random.split(key)
        out.append(jax.random.split(k, batch))
    return out


def scripted_controller(env):
    """ttjax.scripted as make_turn_runner's (plan, act) controller."""
    from ttjax import scripted

    return (lambda s: scripted.plan(env, s.info["throw"]), lambda s, plan: scripted.action(env, s, plan))


def play(env, cfg, theta, norm, key_batches, controller=None) -> ev.Outcomes:
    """One robot turn per key (eval.make_turn_runner): the run's policy, or `controller`."""
    es_cfg = cfg.learner.resolved()
    pol = policies.make(cfg.policy, tuple(env.observation_size), int(env.action_size))
    flat = policies.flat(pol, jax.random.PRNGKey(0))
    run = ev.make_turn_runner(env, flat, es_cfg.horizon, rally.action_scale(env), cfg.policy.obs_clip,
                              es_cfg.obs_norm, cfg.fault_metric, cfg.sparse_metric, controller=controller)
    return ev.Outcomes.concat([ev.Outcomes(**{n: np.asarray(v) for n, v in jax.device_get(run(theta, norm, k)).items()})
                               for k in key_batches])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="rally run folder")
    p.add_argument("--player", default=None, help="throw distribution (default: the run's player)")
    p.add_argument("--turns", type=int, default=1024)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default=None, help="folder for miss_map.json and miss_map.png")
    p.add_argument("--scripted", action="store_true",
                   help="play the scripted controller (ttjax.scripted, the imitation's teacher) instead of the policy")
    a = p.parse_args(argv)
    cfg, theta, norm, env, player = load(a.run, a.player)
    t0 = time.perf_counter()
    t = play(env, cfg, theta, norm, turn_keys(a.seed, a.turns, a.batch),
             scripted_controller(env) if a.scripted else None)
    wall = time.perf_counter() - t0
    valid = t.valid
    cell = ev._cell(t.in_land_xy_m, 0.0, constants.TABLE_HALF_LENGTH_M)
    grid = ev.GRID
    hit = np.full(grid * grid, np.nan)
    ret = np.full(grid * grid, np.nan)
    share = np.zeros(grid * grid)
    for c in range(grid * grid):
        m = valid & (cell == c)
        share[c] = 100.0 * m.sum() / max(valid.sum(), 1)
        if m.any():
            hit[c], ret[c] = t.hit[m].mean(), t.returned[m].mean()
    no_bounce = valid & (cell < 0)
    out = {"run": str(a.run), "controller": "scripted" if a.scripted else "policy", "player": player, "turns": int(len(t)), "valid": int(valid.sum()),
           "hit_rate": float(t.hit[valid].mean()), "return_rate": float(t.returned[valid].mean()),
           "hit_rate_ci95": ev.wilson_interval(int(t.hit[valid].sum()), int(valid.sum())),
           "return_rate_ci95": ev.wilson_interval(int(t.returned[valid].sum()), int(valid.sum())),
           "fault_rate": float(t.fault.mean()),
           "no_bounce_on_robot_half": {"share_pct": float(100 * no_bounce.sum() / max(valid.sum(), 1)),
                                       "hit_rate": float(t.hit[no_bounce].mean()) if no_bounce.any() else None},
           "cells": {"rows": "from the net outward", "cols": "x from -w to +w",
                     "share_pct": share.reshape(grid, grid).tolist(), "hit_rate": hit.reshape(grid, grid).tolist(),
                     "return_rate": ret.reshape(grid, grid).tolist()},
           "misses_by_cell_pct": (100 * np.array([(valid & ~t.hit & (cell == c)).sum() for c in range(grid * grid)])
                                  / max((valid & ~t.hit).sum(), 1)).reshape(grid, grid).tolist(),
           "device": device_name(), "wall_s": wall}
    print(json.dumps({k: v for k, v in out.items() if k != "cells"}, indent=1))
    for name in ("share_pct", "hit_rate", "return_rate"):
        print(name, np.round(np.asarray(out["cells"][name]), 3).tolist())
    if a.out:
        d = Path(a.out)
        d.mkdir(parents=True, exist_ok=True)
        write_json(d / "miss_map.json", out)
        fig, axes = plt().subplots(1, 3, figsize=(11, 3.6))
        for ax, (name, title) in zip(axes, (("share_pct", "throws (%)"), ("hit_rate", "hit rate"),
                                            ("return_rate", "return rate"))):
            arr = np.asarray(out["cells"][name], float)
            im = ax.imshow(arr, origin="lower", cmap="viridis", vmin=0, vmax=None if name == "share_pct" else 1)
            for (i, j), v in np.ndenumerate(arr):
                ax.text(j, i, "-" if not np.isfinite(v) else f"{v:.2f}" if name != "share_pct" else f"{v:.0f}",
                        ha="center", va="center", color="w", fontsize=9)
            ax.set_title(title)
            ax.set_xticks(range(grid), ["-x", "centre", "+x"])
            ax.set_yticks(range(grid), ["net", "mid", "end"])
            fig.colorbar(im, ax=ax, shrink=0.8)
        fig.suptitle(f"{'scripted controller' if a.scripted else Path(a.run).name}: where the incoming ball bounces on the robot half, {player}, "
                     f"{out['valid']} throws (hits {out['hit_rate']:.1%})", fontsize=9)
        save_figure(fig, d / "miss_map.png")
        print(f"outputs in {d}/: miss_map.json, miss_map.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
