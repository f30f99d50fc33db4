"""Does identification make the training sim predict the cell? One policy's hit and return rates on
the same throws (the keys of `python -m ttjax.cell.gap`, same seed) in its own sim with the models
fitted on the cell's recordings swapped in, one at a time and together, beside the transfer-gap
table's cell worlds (experiments/results/transfer_gap/transfer_gap.json, the same policy and keys).
If the fitted sim's rates sit near the cell's, a sim round trained on the fits trains for the cell.

  python experiments/bench/fitted_sim_gap.py experiments/results/h200_bgs_warm_24700 \
      --ball-model experiments/results/isr2_cell/cell_record_300/sysid/ball_model.json \
      --servo-model experiments/results/fitted_sim_gap/servo_model.json --throw-spin player \
      --throws 4096 --batch 1024 --out experiments/results/fitted_sim_gap

Worlds: the own sim; + the fitted ball model (and the cell's throw spin, which the cell's ball world
has: `--throw-spin`); + the fitted servo model; + both. Compared against the gap table's "ball",
"robot" and "whole cell" rows (the whole cell also has the cell's latency and sensing, which cost
this policy 0.2 and 3.2 points there). Writes fitted_sim_gap.json, .md and .png in --out.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from ttjax.errors import InputError

CELL_ROW = {"own sim": "own sim", "fitted ball": "ball", "fitted servo": "robot", "fitted ball + servo": "whole cell"}


def _worlds(ball_model: str, servo_model: str, throw_spin: str) -> list[tuple[str, dict]]:
    ball = {"ball_model": ball_model, "throw_spin": throw_spin} if ball_model else None
    servo = {"servo_model": servo_model} if servo_model else None
    out = [("own sim", {})]
    if ball:
        out.append(("fitted ball", ball))
    if servo:
        out.append(("fitted servo", servo))
    if ball and servo:
        out.append(("fitted ball + servo", {**ball, **servo}))
    return out


def markdown(res: dict) -> str:
    lines = [f"# The fitted sim against the cell: `{res['run']}`, {res['throws']} throws (seed {res['seed']})", "",
             f"Fitted ball model `{res['ball_model']}`, servo model `{res['servo_model']}`, throw spin "
             f"`{res['throw_spin']}`; device {res['device']}. Cell rows: `{res['gap_table']}` (same policy, "
             "same throw keys; its device there). A faulted turn counts as a miss.", "",
             "| world | hits | returns (95 % CI) | the cell's world | its hits | its returns (95 % CI) |",
             "|---|---|---|---|---|---|"]
    for name, r in res["worlds"].items():
        c = res["cell"].get(name)
        cell = (f"{CELL_ROW[name]} | {100 * c['hit_rate']:.1f} % | {100 * c['return_rate']:.1f} % "
                f"({100 * c['return_ci95'][0]:.1f}-{100 * c['return_ci95'][1]:.1f})") if c else "| | |"
        lines.append(f"| {name} | {100 * r['hit_rate']:.1f} % | {100 * r['return_rate']:.1f} % "
                     f"({100 * r['return_ci95'][0]:.1f}-{100 * r['return_ci95'][1]:.1f}) | {cell} |")
    return "\n".join(lines) + "\n"


def figure(res: dict, path: Path) -> None:
    from ttjax.runs import plt, save_figure

    pyplot = plt()
    names = list(res["worlds"])
    fig, ax = pyplot.subplots(figsize=(max(6.0, 1.6 * len(names)), 4.2))
    x = np.arange(len(names))
    for off, src, label in ((-0.2, "worlds", "fitted sim"), (0.2, "cell", "the cell's world")):
        rows = [res[src].get(n) for n in names]
        r = np.array([np.nan if v is None else v["return_rate"] for v in rows])
        ci = np.array([[np.nan, np.nan] if v is None else v["return_ci95"] for v in rows])
        ax.bar(x + off, 100 * r, 0.4, yerr=100 * np.abs(ci.T - r), capsize=3, label=label)
    ax.set_xticks(x, [f"{n}\n(cell: {CELL_ROW[n]})" for n in names], fontsize=8)
    ax.set_ylabel("returns, % of throws (95 % Wilson interval)")
    ax.set_ylim(0, 100)
    ax.set_title(f"does the fitted sim predict the cell? {Path(res['run']).name}", fontsize=10)
    ax.legend()
    save_figure(fig, path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--ball-model", default="", help="ball_model.json fitted on the cell's recordings (ttjax sysid)")
    p.add_argument("--servo-model", default="", help="servo_model.json fitted on its joint logs (ttjax sysid-robot)")
    p.add_argument("--throw-spin", default="player", help="the sim's throw spin with the fitted ball (RallyConfig.throw_spin)")
    p.add_argument("--gap-table", default="experiments/results/transfer_gap/transfer_gap.json")
    p.add_argument("--throws", type=int, default=4096, help="turns (one throw each); the gap table's count gives its keys")
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    try:
        return _run(a)
    except InputError as err:
        print(f"fitted_sim_gap: error: {err}", file=sys.stderr)
        return 2


def _run(a) -> int:
    import jax

    from ttjax import eval as ev
    from ttjax.cell import gap
    from ttjax.runs import atomic_write_text, write_json
    from ttjax.trainers import rally

    for field, f in (("--ball-model", a.ball_model), ("--servo-model", a.servo_model), ("--gap-table", a.gap_table)):
        if f and not Path(f).is_file():
            raise InputError("no such file", file=f, field=field)
    run_cfg, theta, norm, _ = ev.load_run(a.run)
    table = json.loads(Path(a.gap_table).read_text())
    # The same throw keys only for the same seed and count (jax.random.split of the seed's key into --throws).
    same_keys = (table.get("seed") == a.seed and table.get("throws") == a.throws
                 and Path(table.get("run", "")).name == Path(a.run).name)
    res = {"run": a.run, "throws": a.throws, "seed": a.seed, "ball_model": a.ball_model, "servo_model": a.servo_model,
           "throw_spin": a.throw_spin, "gap_table": a.gap_table, "device": str(jax.devices()[0].device_kind),
           "worlds": {}, "cell": {}}
    if not same_keys:
        print(f"fitted_sim_gap: {a.gap_table} is of another run, seed or throw count: no cell rows", file=sys.stderr)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for name, over in _worlds(a.ball_model, a.servo_model, a.throw_spin):
        cfg = dataclasses.replace(run_cfg, env={**dict(run_cfg.env), **over})
        env = rally.make_env(cfg, cfg.player)
        t = time.perf_counter()
        r = gap.score_world(cfg, theta, norm, env, a.throws, min(a.batch, a.throws), a.seed)
        r["env_over"] = over
        res["worlds"][name] = r
        if same_keys and CELL_ROW[name] in table.get("worlds", {}):
            c = table["worlds"][CELL_ROW[name]]
            res["cell"][name] = {k: c[k] for k in ("hit_rate", "return_rate", "hit_ci95", "return_ci95", "throws",
                                                   "valid_throws")}
        print(f"[fitted-sim] {name}: hits {100 * r['hit_rate']:.1f} %, returns {100 * r['return_rate']:.1f} % "
              f"({time.perf_counter() - t:.0f} s)", file=sys.stderr, flush=True)
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    write_json(out / "fitted_sim_gap.json", res)
    atomic_write_text(out / "fitted_sim_gap.md", markdown(res))
    figure(res, out / "fitted_sim_gap.png")
    print(f"outputs: {out} (fitted_sim_gap.json, .md, .png)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
