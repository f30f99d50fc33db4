"""`ttjax table4`: seed 001 Table 4's six DDPG/TD3 rows (seeds vmapped), next to the paper's.
Writes table4.md, table4.json, table4.png (Fig. 8 analogue) and one run folder per row.

With `--retrain`, also seed 001 Sec. 4.3: the best row's agents retrained on a changed racket
(Table 3 right column) against the same protocol from scratch on that racket (retrain.png/json).

Resumable: a row (or retraining run) whose folder already holds summary.json and the same
config.json is reused, not retrained; an unfinished one of the same config resumes from its
last checkpoint (epoch blocks give the same result as one run); anything else is trained anew.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

HELP = "reproduce seed 001 Table 4 (DDPG/TD3 +- argmax +- 3-D Q) on the stroke task"

ROWS = (  # (backbone, argmax, vector_q) in Table 4's order
    ("ddpg", False, False), ("ddpg", True, False), ("ddpg", True, True),
    ("td3", False, False), ("td3", True, False), ("td3", True, True),
)


def add_arguments(p):
    p.add_argument("--seeds", type=int, default=3, help="seeds per row, trained at once (vmapped)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--epochs", type=int, default=None, help="override Table 3's 100 epochs (quick looks)")
    p.add_argument("--rows", default="all",
                   help="comma list of row labels (e.g. 'DDPG,TD3+argmax+3D Q-value') or 'all'")
    p.add_argument("--racket-mode", choices=("ideal", "robot"), default="ideal",
                   help="ideal: the racket moves as the action commands (seed 001); robot: the MJX robot reaches it")
    p.add_argument("--retrain", action="store_true", help="also run the Sec. 4.3 retraining study")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a stroke config field for every row (e.g. algo.argmax_samples=8)")


def _paper_rows() -> dict:
    from envs.stroke import tables

    return {r["algo"]: r for r in tables()["table4_reference"]}


def _config(args, backbone, argmax, vector_q, seed0=0):
    from ttjax import config as cfgmod
    from ttjax.errors import InputError
    from ttjax.trainers.stroke import StrokeTrainConfig

    if args.seeds < 1:
        raise InputError("must be >= 1", field="--seeds")
    if args.epochs is not None and args.epochs < 1:
        raise InputError("must be >= 1", field="--epochs")
    data = cfgmod.apply_overrides({}, args.set, source="--set")
    data.setdefault("algo", {})
    data["algo"].update({"backbone": backbone, "argmax": argmax, "vector_q": vector_q})
    if args.epochs is not None:
        data["algo"]["epochs"] = args.epochs
    data.setdefault("env", {})["racket_mode"] = args.racket_mode
    data.setdefault("seed", seed0)
    data["seeds"] = args.seeds
    return cfgmod.from_dict(StrokeTrainConfig, data, file="--set")


def _slug(name: str) -> str:
    return name.lower().replace("+", "_").replace(" ", "").replace("-", "")


def _same_config(cfg, run_dir: Path) -> bool:
    """Whether `run_dir`'s config.json is `cfg` (as the trainer writes it)."""
    import json

    from ttjax import config as cfgmod
    from ttjax.runs import _jsonable

    try:
        saved = json.loads((run_dir / "config.json").read_text())
    except (OSError, ValueError):
        return False
    return saved == json.loads(json.dumps(_jsonable(cfgmod.to_dict(cfg))))


def _finished(cfg, run_dir: Path) -> dict | None:
    """The summary of a finished run of `cfg` in `run_dir` (same config.json), else None."""
    import json

    if not _same_config(cfg, run_dir):
        return None
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if len(summary.get("per_seed") or []) != cfg.seeds:
        return None
    return summary


def _train_or_reuse(cfg, run_dir: Path) -> dict:
    """Train `cfg` into `run_dir`, unless that folder holds a finished run of the same config
    (reused); an unfinished one of the same config resumes from its last checkpoint, any other
    folder content (another config, no checkpoint) is cleared and trained from scratch."""
    import shutil

    from ttjax.trainers import stroke as trainer

    name = cfg.algo.name
    s = _finished(cfg, run_dir)
    if s is not None:
        print(f"table4: {name}: reused the finished run in {run_dir} (same config.json)", flush=True)
        return s
    resume = None
    if _same_config(cfg, run_dir) and (run_dir / "checkpoints").is_dir():
        from ttjax.checkpoint import Checkpointer

        ck = Checkpointer(run_dir)
        last = ck.latest()
        ck.close()
        if last is not None and last < cfg.algo.epochs:
            resume = run_dir
            print(f"table4: {name}: resuming the unfinished run in {run_dir} from epoch {last}", flush=True)
    if resume is None and run_dir.exists():
        for stale in ("checkpoints", "tb"):
            shutil.rmtree(run_dir / stale, ignore_errors=True)
        for stale in ("metrics.csv", "summary.json", "config.json", "learning_curve.png"):
            (run_dir / stale).unlink(missing_ok=True)
        print(f"table4: {name}: {run_dir} held no finished run of this config; training from scratch",
              flush=True)
    return trainer.run(cfg, run_dir, resume=resume)


def _curves(run_dir: Path) -> dict:
    from ttjax.runs import RunDir

    rows = RunDir(run_dir, resume=True, tensorboard=False).rows
    keys = rows[0].keys() if rows else []
    return {k: np.array([r.get(k, np.nan) for r in rows], dtype=float) for k in keys}


def _plot(out: Path, curves: dict, best: str) -> Path:
    from ttjax.runs import plt, save_figure

    pyplot = plt()
    fig, axes = pyplot.subplots(2, 3, figsize=(15, 7.5))
    for name, c in curves.items():
        for ax, key in zip(axes[0], ("success_rate", "eps_d_cm", "eps_h_cm")):
            ax.plot(c["epoch"], c[key], label=name, lw=1.4)
            ax.set_title(key)
            ax.set_xlabel("epoch")
            ax.grid(alpha=0.3)
            if key != "success_rate":
                ax.set_yscale("log")   # a run with no success has eps = -ln(0) -> huge
    axes[0, 0].legend(fontsize=7)
    c = curves[best]
    for key, lab in (("eval_r_x", "r_x"), ("eval_r_y", "r_y"), ("eval_r_h", "r_h")):
        axes[1, 0].plot(c["epoch"], c[key], label=lab)
    axes[1, 0].set_title(f"{best}: testing rewards (Fig. 8)")
    for i, lab in enumerate(("Q_x", "Q_y", "Q_h")):
        if f"eval_q_{i}" in c:
            axes[1, 1].plot(c["epoch"], c[f"eval_q_{i}"], label=lab)
    axes[1, 1].set_title(f"{best}: 3-D Q (Fig. 8)")
    for key in ("miss", "own_side", "long_or_wide", "net_hit"):
        axes[1, 2].plot(c["epoch"], c[f"eval_{key}"], label=key)
    axes[1, 2].set_title(f"{best}: failure kinds (fraction of balls)")
    for ax in axes[1]:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_xlabel("epoch")
    path = out / "table4.png"
    save_figure(fig, path)
    return path


def _markdown(rows, paper, device, seeds, eval_balls=1000) -> str:
    lines = [f"# Seed 001 Table 4 on ttjax (device: {device}; {seeds} seed(s) per row, mean +- std)", "",
             "| algorithm | eps_d (cm) | eps_h (cm) | success | paper eps_d | paper eps_h | paper success | wall s (compile s) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p = paper.get(r["algo"], {})
        lines.append(f"| {r['algo']} | {r['eps_d_cm']:.1f} +- {r['eps_d_cm_std']:.1f} | "
                     f"{r['eps_h_cm']:.1f} +- {r['eps_h_cm_std']:.1f} | "
                     f"{100 * r['success_rate']:.1f} +- {100 * r.get('success_rate_std', float('nan')):.1f} % | "
                     f"{p.get('eps_d_cm', float('nan')):.1f} | {p.get('eps_h_cm', float('nan')):.1f} | "
                     f"{100 * p.get('success_rate', float('nan')):.1f} % | {r['wall_s']:.0f} ({r['compile_s']:.0f})"
                     f"{' *' if r.get('resumed_from_epoch') else ''} |")
    lines += ["", f"eps_d, eps_h: Eq. 18, 19 on the fixed {eval_balls}-ball evaluation set (Table 2 right column) "
              "after the last epoch; success: the share of those balls returned onto the opponent's half; "
              "+- the std over seeds. wall s: the whole row (its seeds vmapped), compile included."]
    for r in rows:
        if r.get("resumed_from_epoch"):
            lines.append(f"* {r['algo']}: resumed from its epoch-{r['resumed_from_epoch']} checkpoint after an "
                         "interruption; wall adds the interrupted run's share up to that epoch, compile counts "
                         "the resumed run only.")
    lines.append("")
    return "\n".join(lines)


def run(args) -> int:
    import jax

    from ttjax.errors import InputError
    from ttjax.runs import write_json, atomic_write_text

    out = Path(args.out)
    paper = _paper_rows()
    configs = [_config(args, *r) for r in ROWS]
    wanted = None if args.rows == "all" else [s.strip() for s in args.rows.split(",")]
    if wanted is not None:
        known = [c.algo.name for c in configs]
        bad = [w for w in wanted if w not in known]
        if bad:
            raise InputError(f"unknown row {bad[0]!r} (known: {', '.join(known)})", field="--rows")
        configs = [c for c in configs if c.algo.name in wanted]
    device = f"{jax.devices()[0].platform}: {jax.devices()[0].device_kind}"
    if jax.devices()[0].platform == "cpu":
        import os

        device += f" ({os.cpu_count()} cores)"
    rows, curves = [], {}
    for cfg in configs:
        name = cfg.algo.name
        run_dir = out / _slug(name)
        s = _train_or_reuse(cfg, run_dir)
        ps = s["per_seed"]
        rows.append({"algo": name,
                     "eps_d_cm": float(np.mean([p["eps_d_cm"] for p in ps])),
                     "eps_h_cm": float(np.mean([p["eps_h_cm"] for p in ps])),
                     "success_rate": float(np.mean([p["success_rate"] for p in ps])),
                     "eps_d_cm_std": float(np.std([p["eps_d_cm"] for p in ps])),
                     "eps_h_cm_std": float(np.std([p["eps_h_cm"] for p in ps])),
                     "success_rate_std": float(np.std([p["success_rate"] for p in ps])),
                     "seeds": cfg.seeds, "wall_s": s["wall_s"], "compile_s": s["compile_s"],
                     "per_seed": ps, "run_dir": str(run_dir), "epochs": cfg.algo.epochs,
                     "resumed_from_epoch": s.get("resumed_from_epoch"),
                     "paper": paper.get(name)})
        curves[name] = _curves(run_dir)
        write_json(out / "table4.json", {"device": device, "racket_mode": args.racket_mode, "rows": rows})
    best = "TD3+argmax+3D Q-value" if "TD3+argmax+3D Q-value" in curves else rows[-1]["algo"]
    _plot(out, curves, best)
    md = _markdown(rows, paper, device, args.seeds, configs[0].algo.eval_episodes)
    atomic_write_text(out / "table4.md", md)
    if args.retrain:
        md += _retrain_study(args, out, configs, device)
        atomic_write_text(out / "table4.md", md)
    print(md)
    return 0


def _retrain_study(args, out: Path, configs, device) -> str:
    """Sec. 4.3: retrain the best row on a changed racket vs the same protocol from scratch."""
    from envs.stroke import tables
    from ttjax.runs import plt, save_figure, write_json

    base = next((c for c in configs if c.algo.name == "TD3+argmax+3D Q-value"), configs[-1])
    racket = tables()["retraining_racket"]
    env = dataclasses.replace(base.env, racket_restitution=racket["restitution"],
                              racket_friction=racket["friction"])
    algo = dataclasses.replace(base.algo, protocol="retraining")
    pre_dir = out / _slug(base.algo.name)
    study = {}
    for label, init in (("retrained", str(pre_dir)), ("from_scratch", "")):
        cfg = dataclasses.replace(base, algo=algo, env=env, init_from=init)
        s = _train_or_reuse(cfg, out / f"retrain_{label}")
        study[label] = {"summary": s, "curve": {k: v.tolist() for k, v in _curves(out / f"retrain_{label}").items()
                                                if k in ("epoch", "eps_d_cm", "eps_h_cm", "success_rate")},
                        "wall_s": s["wall_s"]}
    pyplot = plt()
    fig, axes = pyplot.subplots(1, 3, figsize=(14, 3.8))
    for label, d in study.items():
        for ax, key in zip(axes, ("eps_d_cm", "eps_h_cm", "success_rate")):
            ax.plot(d["curve"]["epoch"], d["curve"][key], marker="o", ms=3, label=label)
            ax.set_title(key)
            ax.set_xlabel("retraining epoch (20 episodes each)")
            ax.grid(alpha=0.3)
            if key != "success_rate":
                ax.set_yscale("log")
    axes[0].legend()
    fig.suptitle(f"Sec. 4.3 retraining, racket e={racket['restitution']}, mu={racket['friction']} ({device})")
    save_figure(fig, out / "retrain.png")
    write_json(out / "retrain.json", {"device": device, "racket": racket,
                                      **{k: {"eval": v["summary"]["eval"], "per_seed": v["summary"]["per_seed"],
                                             "curve": v["curve"], "wall_s": v["wall_s"]} for k, v in study.items()}})
    lines = ["", f"## Sec. 4.3 retraining ({base.algo.name}, racket e {racket['restitution']}, "
             f"mu {racket['friction']}; Table 3 right column: {algo.epochs} epochs x {algo.episodes_per_epoch} "
             "episodes)", "", "| start | eps_d (cm) | eps_h (cm) | success | wall s |", "|---|---|---|---|---|"]
    for label, d in study.items():
        ps = d["summary"]["per_seed"]
        m = {k: (np.mean([p[k] for p in ps]), np.std([p[k] for p in ps]))
             for k in ("eps_d_cm", "eps_h_cm", "success_rate")}
        lines.append(f"| {label} | {m['eps_d_cm'][0]:.1f} +- {m['eps_d_cm'][1]:.1f} | "
                     f"{m['eps_h_cm'][0]:.1f} +- {m['eps_h_cm'][1]:.1f} | "
                     f"{100 * m['success_rate'][0]:.1f} +- {100 * m['success_rate'][1]:.1f} % | {d['wall_s']:.0f} |")
    return "\n".join(lines + [""])
