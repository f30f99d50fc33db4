"""The transfer-gap table: one policy's hit and return rates (95 % Wilson intervals) on the same
throws in its own sim, with one factor of the cell at a time (robot, ball, latency, sensing), and
in the whole cell. Resumable: every finished world is written at once (json, md, png) and a rerun
skips the worlds already there; `deadline_s` stops before starting a world that would not fit.

    python -m ttjax.cell.gap RUN --cell FILE --throws 4096 --out experiments/results/transfer_gap
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

# (name, factors of CellEnv set to the cell's; None = the run's own sim env)
WORLDS = (
    ("own sim", None),
    ("cell harness, all factors sim", {}),
    ("robot", {"robot": "cell"}),
    ("ball", {"ball": "cell"}),
    ("latency", {"latency": "cell"}),
    ("sensing", {"sensing": "cell"}),
    ("whole cell", {"robot": "cell", "ball": "cell", "latency": "cell", "sensing": "cell"}),
)


def world_env(run_cfg, cell_cfg, factors, cell_file=None):
    from ttjax.cell.env import FACTORS, CellEnv
    from ttjax.trainers import rally

    if factors is None:
        return rally.make_env(run_cfg, run_cfg.player)
    full = {f: factors.get(f, "sim") for f in FACTORS}
    return CellEnv(cell_cfg, file=cell_file, factors=full, distribution=run_cfg.player,
                   train_ball_model=dict(run_cfg.env).get("ball_model", "isr"))


def score_world(run_cfg, theta, norm, env, n_throws: int, batch: int, seed: int) -> dict:
    """n_throws turns (one throw each, keys shared by every world) -> rates, intervals, counts."""
    import jax

    from ttjax import eval as ev
    from ttjax import policies
    from ttjax.trainers import rally

    es_cfg = run_cfg.learner.resolved()
    pol = policies.make(run_cfg.policy, tuple(env.observation_size), int(env.action_size))
    flat = policies.flat(pol, jax.random.PRNGKey(0))
    runner = ev.make_turn_runner(env, flat, es_cfg.horizon, rally.action_scale(env), run_cfg.policy.obs_clip,
                                 es_cfg.obs_norm, run_cfg.fault_metric, run_cfg.sparse_metric)
    keys = jax.random.split(jax.random.PRNGKey(seed), n_throws)
    t0 = time.perf_counter()
    parts = []
    for i in range(0, n_throws, batch):
        k = keys[i:i + batch]
        if k.shape[0] < batch:            # one compiled shape: pad the last batch, drop the padding
            k = np.concatenate([k, np.repeat(k[-1:], batch - k.shape[0], 0)])
        res = jax.device_get(runner(theta, norm, k))
        parts.append({n: np.asarray(v)[:min(batch, n_throws - i)] for n, v in res.items()})
        if i == 0:
            t_first = time.perf_counter() - t0
    out = {n: np.concatenate([p[n] for p in parts]) for n in parts[0]}
    valid = out["valid"]
    n = int(valid.sum())
    hits, rets, faults = (int((out[k] & valid).sum()) for k in ("hit", "returned", "fault"))
    return {"throws": n_throws, "valid_throws": n, "hits": hits, "returns": rets, "faults": faults,
            "hit_rate": hits / max(n, 1), "return_rate": rets / max(n, 1), "fault_rate": faults / max(n, 1),
            "hit_ci95": ev.wilson_interval(hits, n), "return_ci95": ev.wilson_interval(rets, n),
            "first_batch_s_incl_compile": round(t_first, 1), "wall_s": round(time.perf_counter() - t0, 1)}


def markdown(result: dict) -> str:
    rows = result["worlds"]
    lines = [f"# Transfer gap: `{result['run']}` on {result['throws']} throws ({result['player']})", "",
             f"Cell file `{result['cell']}` (ball: {result['cell_ball']}); device {result['device']}. "
             "One factor of the cell at a time, the rest the training sim's; the same throw keys in every world. "
             "A faulted turn counts as a miss.", "",
             "| world | hits | 95 % CI | returns | 95 % CI | faults | valid throws |", "|---|---|---|---|---|---|---|"]
    for name, _ in WORLDS:
        r = rows.get(name)
        if r is None:
            lines.append(f"| {name} | (not run) | | | | | |")
            continue
        lines.append(f"| {name} | {100 * r['hit_rate']:.1f} % | {100 * r['hit_ci95'][0]:.1f}-{100 * r['hit_ci95'][1]:.1f} | "
                     f"{100 * r['return_rate']:.1f} % | {100 * r['return_ci95'][0]:.1f}-{100 * r['return_ci95'][1]:.1f} | "
                     f"{r['faults']} | {r['valid_throws']} |")
    base = rows.get("cell harness, all factors sim") or rows.get("own sim")
    singles = [n for n in ("robot", "ball", "latency", "sensing") if n in rows]
    if base is not None and singles:
        worst = max(singles, key=lambda n: base["return_rate"] - rows[n]["return_rate"])
        drop = base["return_rate"] - rows[worst]["return_rate"]
        lines += ["", f"Largest single-factor drop in the return rate: **{worst}** ({100 * drop:.1f} points below "
                  f"the cell harness with every factor the sim's)."]
        result["largest_drop"] = {"factor": worst, "return_rate_drop": drop}
    return "\n".join(lines) + "\n"


def figure(result: dict, path) -> None:
    from ttjax.runs import plt, save_figure

    pyplot = plt()
    names = [n for n, _ in WORLDS if n in result["worlds"]]
    fig, ax = pyplot.subplots(figsize=(max(6.0, 1.3 * len(names)), 4.2))
    x = np.arange(len(names))
    for off, key, label in ((-0.18, "hit", "hits"), (0.18, "return", "returns")):
        r = np.array([result["worlds"][n][f"{key}_rate"] for n in names])
        ci = np.array([result["worlds"][n][f"{key}_ci95"] for n in names])
        ax.bar(x + off, 100 * r, 0.36, yerr=100 * np.abs(ci.T - r), capsize=3, label=label)
    ax.set_xticks(x, [n.replace(", ", ",\n") for n in names], fontsize=8)
    ax.set_ylabel("% of throws (95 % Wilson interval)")
    ax.set_ylim(0, 100)
    ax.set_title(f"transfer gap: {Path(result['run']).name}, {result['throws']} throws", fontsize=10)
    ax.legend()
    save_figure(fig, path)


def run(run_dir, cell_file, out_dir, n_throws: int = 4096, batch: int = 4096, seed: int = 0,
        worlds=None, deadline_s: float | None = None, log=print) -> dict:
    import jax

    from ttjax import eval as ev
    from ttjax.cell import config as cellcfg
    from ttjax.runs import atomic_write_text, write_json

    t_start = time.perf_counter()
    cell_cfg = cellcfg.load(cell_file)
    run_cfg, theta, norm, _ = ev.load_run(run_dir)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "transfer_gap.json"
    result = json.loads(path.read_text()) if path.is_file() else {}
    same = (result.get("run") == str(run_dir) and result.get("throws") == n_throws and result.get("seed") == seed
            and result.get("cell") == str(cell_file))
    if not same:
        result = {"run": str(run_dir), "cell": str(cell_file), "throws": n_throws, "seed": seed, "worlds": {}}
    result.update(player=run_cfg.player, cell_ball=cell_cfg.ball.model, device=str(jax.devices()[0].device_kind),
                  hidden=cellcfg.hidden_report(cell_cfg))
    wanted = [w for w in WORLDS if worlds is None or w[0] in worlds]
    last_world_s = 0.0
    for name, factors in wanted:
        if name in result["worlds"]:
            log(f"[gap] {name}: done before, skipped")
            continue
        elapsed = time.perf_counter() - t_start
        if deadline_s is not None and elapsed + last_world_s > deadline_s:
            log(f"[gap] {name}: not started ({elapsed:.0f} s gone, the last world took {last_world_s:.0f} s)")
            break
        t0 = time.perf_counter()
        env = world_env(run_cfg, cell_cfg, factors, cell_file)
        r = score_world(run_cfg, theta, norm, env, n_throws, min(batch, n_throws), seed)
        r["factors"] = factors
        last_world_s = time.perf_counter() - t0
        r["world_s"] = round(last_world_s, 1)
        result["worlds"][name] = r
        log(f"[gap] {name}: hits {100 * r['hit_rate']:.1f} %, returns {100 * r['return_rate']:.1f} %, "
            f"faults {r['faults']} ({last_world_s:.0f} s)")
        atomic_write_text(out_dir / "transfer_gap.md", markdown(result))
        write_json(path, result)
        figure(result, out_dir / "transfer_gap.png")
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--cell", default=None)
    p.add_argument("--throws", type=int, default=4096)
    p.add_argument("--batch", type=int, default=4096)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--worlds", default=None, help="comma-separated world names (default: all)")
    p.add_argument("--deadline-s", type=float, default=None)
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    from ttjax.cell import config as cellcfg
    from ttjax.errors import InputError

    try:
        run(a.run, a.cell or str(cellcfg.DEFAULT_CELL), a.out, a.throws, a.batch, a.seed,
            a.worlds.split(",") if a.worlds else None, a.deadline_s,
            log=lambda m: print(m, file=sys.stderr, flush=True))
    except InputError as err:
        print(f"ttjax.cell.gap: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
