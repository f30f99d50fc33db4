"""`ttjax sweep`: players x learner presets, the seeds of each vmapped; its table (md, json) and figure."""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from ttjax import config
from ttjax.errors import InputError
from ttjax.learners import es
from ttjax.runs import RunDir, write_json
from ttjax.trainers._rally.configs import SweepConfig, algo_of, config_dict
from ttjax.trainers._rally.group import build_group, init_states
from ttjax.trainers._rally.loop import RunLog, device_name, evaluate_runs, train_batch
from ttjax.trainers._rally.players import build_player_batch


def sweep(config_path, overrides, out_dir) -> dict:
    from ttjax.checkpoint import Checkpointer

    file = str(config_path)
    cfg = config.load(SweepConfig, config_path, overrides)
    seeds = list(cfg.seeds) if cfg.seeds is not None else list(range(int(es.evaluation_protocol()["seeds"])))
    if len(set(seeds)) != len(seeds):
        raise InputError("seeds must be distinct", file=file, field="seeds")
    if len(set(cfg.players)) != len(cfg.players):
        raise InputError("players must be distinct", file=file, field="players")
    out_dir = Path(out_dir)
    # Every config error surfaces before training starts. A batch is (preset, players, Group):
    # all players in one compiled update when possible, else one batch per player.
    batches = []
    for preset_name in cfg.presets:
        learner = dataclasses.replace(cfg.learner, preset=preset_name)
        group = build_player_batch(cfg, cfg.players, len(seeds), learner, file) if cfg.vmap_players else None
        if group is not None:
            batches.append((preset_name, list(cfg.players), group))
        else:
            batches += [(preset_name, [p], build_group(cfg, p, learner, file)) for p in cfg.players]
    results = []
    t_sweep = time.perf_counter()
    for preset_name, players, group in batches:
        lanes_seeds = [s for _ in players for s in seeds]
        logs, cfg_dicts = [], {}
        for i, player in enumerate(players):
            run_cfg = dataclasses.replace(cfg, player=player, learner=dataclasses.replace(cfg.learner, preset=preset_name))
            sub = out_dir / preset_name / player
            cfg_dicts[player] = config_dict(run_cfg)
            write_json(sub / "config.json", {**cfg_dicts[player], "seeds": seeds})
            logs.append(RunLog(RunDir(sub), range(i * len(seeds), (i + 1) * len(seeds)), seeds))
        ckpt_dir = out_dir / preset_name / (players[0] if len(players) == 1 else "")
        ckpt = Checkpointer(ckpt_dir)
        state = init_states(group, lanes_seeds, cfg.init_from, file)
        label = f"{preset_name}/{players[0] if len(players) == 1 else f'{len(players)} players'}"
        t0 = time.perf_counter()
        meta = {"config": cfg_dicts[players[0]], "players": players, "seeds": lanes_seeds, "update": 0, "wall_s": 0.0}
        state, meta = train_batch(cfg, group, lanes_seeds, logs, ckpt, state, meta, label=label)
        wall = time.perf_counter() - t0
        evals_all = evaluate_runs(group, state, lanes_seeds)
        for log, player in zip(logs, players):
            evals = [evals_all[i] for i in log.lanes]
            best = int(np.argmax([e["mean_sparse_reward"] for e in evals]))  # C.1: highest average return
            run = log.run
            run.learning_curve("update", ["return_mean"] + [f"return_mean_seed{s}" for s in seeds],
                               title=f"{preset_name} on {player}, seeds {seeds}")
            results.append({"preset": preset_name, "algo": algo_of(preset_name), "player": player, "seeds": seeds,
                            "eval": evals, "best_seed": seeds[best], "best": evals[best],
                            "wall_s": wall, "batched_players": len(players), "speed": group.speed,
                            "updates": cfg.updates, "env_steps_per_seed": cfg.updates * group.es_cfg.env_steps_per_update,
                            # relative to the sweep folder, so a moved or committed folder still says where
                            "checkpoints": os.path.relpath(ckpt.dir, out_dir),
                            "curve": [r["return_mean"] for r in run.rows],
                            "curves": {s: [r.get(f"return_mean_seed{s}", r["return_mean"]) for r in run.rows]
                                       for s in seeds}})
            run.summary({k: v for k, v in results[-1].items() if k not in ("curve", "curves")})
            run.close()
        ckpt.close()
    table = {"seeds": seeds, "updates": cfg.updates, "device": device_name(),
             "wall_s": time.perf_counter() - t_sweep, "runs": results}
    write_json(out_dir / "sweep.json", table)
    from ttjax.runs import atomic_write_text

    atomic_write_text(out_dir / "sweep.md", sweep_markdown(table))
    sweep_figure(table, out_dir / "sweep.png")
    return table


def sweep_markdown(table: dict) -> str:
    lines = [f"Sweep: seeds {table['seeds']}, {table['updates']} updates each; {table['device']}; "
             f"total wall {table['wall_s']:.1f} s. Best seed per C.1 (highest mean sparse reward over the "
             "evaluation episodes).", "",
             "| learner | player | best seed | hit rate | return rate | mean sparse reward | per-seed mean sparse reward "
             "| players in its compiled batch | batch wall (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in table["runs"]:
        b = r["best"]
        per = ", ".join(f"{e['mean_sparse_reward']:.3f}" for e in r["eval"])
        lines.append(f"| {r['preset']} | {r['player']} | {r['best_seed']} | {b['hit_rate']:.3f} | "
                     f"{b['return_rate']:.3f} | {b['mean_sparse_reward']:.3f} | {per} | {r['batched_players']} | "
                     f"{r['wall_s']:.1f} |")
    return "\n".join(lines) + "\n"


def sweep_figure(table: dict, path) -> None:
    from ttjax.runs import plt, save_figure

    pyplot = plt()
    runs = table["runs"]
    fig, (ax_c, ax_b) = pyplot.subplots(1, 2, figsize=(12, 4))
    colors = pyplot.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, r in enumerate(runs):
        c = colors[i % len(colors)]
        for s, curve in r["curves"].items():
            ax_c.plot(np.arange(1, len(curve) + 1), curve, color=c, alpha=0.3, lw=0.8)
        ax_c.plot(np.arange(1, len(r["curve"]) + 1), r["curve"], color=c, lw=1.8, label=f"{r['preset']} {r['player']}")
    ax_c.set_xlabel("update")
    ax_c.set_ylabel("mean rollout return (thin: seeds)")
    ax_c.grid(alpha=0.3)
    ax_c.legend(fontsize=7)
    x = np.arange(len(runs))
    ax_b.bar(x - 0.2, [r["best"]["hit_rate"] for r in runs], 0.4, label="hit rate")
    ax_b.bar(x + 0.2, [r["best"]["return_rate"] for r in runs], 0.4, label="return rate")
    ax_b.set_xticks(x, [f"{r['preset']}\n{r['player']}" for r in runs], fontsize=7)
    ax_b.set_ylim(0, 1)
    ax_b.set_title("best seed (C.1)")
    ax_b.legend(fontsize=7)
    save_figure(fig, path)
