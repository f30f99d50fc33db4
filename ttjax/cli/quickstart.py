"""`ttjax quickstart --out DIR` (what `make run` runs): the shipped rally policy, end to end, on CPU.

1. Evaluate the update-24700 policy (experiments/results/h200_bgs_warm_24700) on fresh throws of
   the player it trained on: hit and return rates with 95 % Wilson intervals.
2. Fine-tune it briefly with BGS (experiments/quickstart_finetune.yaml: the training sim; its
   env_class is the switch to the robot cell) and evaluate the result on the same throws.
3. Export the fine-tuned policy for the robot runtime (as `ttjax export`).
4. Draw one PNG: where the incoming balls bounced and whether each was returned, hit or missed;
   one rally's ball and paddle paths from above and from the side.
Training from scratch is `ttjax train experiments/rally_oracle.yaml --out DIR` (GPU-sized).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

HELP = "evaluate, fine-tune and export the shipped rally policy; one PNG of hits, misses and a rally"

REPO = Path(__file__).resolve().parents[2]
DEFAULT_POLICY = "experiments/results/h200_bgs_warm_24700"
DEFAULT_CONFIG = "experiments/quickstart_finetune.yaml"
MARKER = ".ttjax-quickstart"      # an --out folder holding it is an earlier quickstart's, replaced by a rerun
OUTPUTS = ("finetune", "export", "quickstart.png", "quickstart.json")


def add_arguments(parser) -> None:
    parser.add_argument("--out", required=True, help="output folder (quickstart.png, quickstart.json, finetune/, export/)")
    parser.add_argument("--policy", default=DEFAULT_POLICY, help="rally run folder to start from")
    parser.add_argument("--config", default=DEFAULT_CONFIG, help="fine-tune config (its init_from is --policy)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a fine-tune config field, e.g. updates=20 or env_class=...")
    parser.add_argument("--throws", type=int, default=1024, help="fresh throws each evaluation plays")
    parser.add_argument("--seed", type=int, default=2026, help="seed of the evaluation's throws (not the training's)")
    parser.add_argument("--no-finetune", action="store_true", help="evaluate, draw and export the policy as shipped")


def _path(p: str) -> Path:
    """A default relative to the checkout works from any working folder."""
    q = Path(p)
    return q if q.exists() or q.is_absolute() else REPO / q


def check_out(args) -> None:
    from ttjax.errors import InputError

    if args.throws < 16:
        raise InputError(f"must be >= 16, got {args.throws}", field="--throws")
    out = Path(args.out)
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise InputError("holds files that are not a quickstart's (which would be replaced); name a new or "
                         "empty folder", file=str(out), field="--out")
    pol = _path(args.policy)
    if not (pol / "config.json").is_file():
        raise InputError("not a rally run folder (no config.json)", file=str(pol), field="--policy")
    if not args.no_finetune:   # the config is read (and refused) before any work
        from ttjax import config
        from ttjax.trainers import rally

        config.load(rally.RallyConfig, _path(args.config), list(args.overrides) + [f"init_from={pol}"])


def _log(msg: str) -> None:
    print(f"quickstart: {msg}", file=sys.stderr, flush=True)


def _rate(k: int, n: int) -> dict:
    from ttjax.eval import wilson_interval

    lo, hi = wilson_interval(int(k), int(n))
    return {"rate": k / max(n, 1), "ci95": [lo, hi], "k": int(k), "n": int(n)}


def _evaluate(runner, theta, norm, keys) -> tuple[dict, object]:
    import jax
    import numpy as np

    from ttjax import eval as ev

    t = ev.Outcomes.concat([ev.Outcomes(**{k: np.asarray(v) for k, v in jax.device_get(runner(theta, norm, kb)).items()})
                            for kb in keys])
    v = t.valid
    return {"throws": int(len(t)), "valid": int(v.sum()), "hit": _rate(t.hit[v].sum(), v.sum()),
            "return": _rate(t.returned[v].sum(), v.sum()), "fault_rate": float(t.fault.mean())}, t


def _fmt(e: dict) -> str:
    h, r = e["hit"], e["return"]
    return (f"hits {100 * h['rate']:.1f} % (95 % CI {100 * h['ci95'][0]:.1f}-{100 * h['ci95'][1]:.1f}), returns "
            f"{100 * r['rate']:.1f} % ({100 * r['ci95'][0]:.1f}-{100 * r['ci95'][1]:.1f}) of {e['valid']} throws")


def _record(env, flat, horizon, scale, clip, use_norm, theta, norm, keys):
    """Ball and paddle positions (K, T, 3) of the robot turns of `keys`, the policy playing, and
    alive (K, T): the episode had not ended before that step."""
    import jax
    import jax.numpy as jnp

    def one(key):
        s0 = env.reset(key)

        def body(carry, _):
            s, alive = carry
            x = norm.normalize(s.obs, clip) if use_norm else s.obs
            nxt = env.step(s, flat.apply(theta, jnp.where(jnp.isfinite(x), x, 0.0), scale))
            out = (nxt.data.ball.pos, nxt.data.paddle_pos, alive)
            return (nxt, alive * (1.0 - jnp.asarray(nxt.done, jnp.float32))), out

        _, (ball, paddle, alive) = jax.lax.scan(body, (s0, jnp.ones((), jnp.float32)), None, length=horizon)
        return jnp.concatenate([s0.data.ball.pos[None], ball]), jnp.concatenate([s0.data.paddle_pos[None], paddle]), \
            jnp.concatenate([jnp.ones((1,)), alive])

    return jax.device_get(jax.jit(jax.vmap(one))(keys))


def _figure(path, turns, rally_turns, paths, title):
    import numpy as np

    from ttjax import constants as C
    from ttjax.runs import plt, save_figure

    pyplot = plt()
    fig, axes = pyplot.subplots(1, 3, figsize=(17, 5.6), gridspec_kw={"width_ratios": [1, 1.25, 1.6]})
    hw, hl = C.TABLE_HALF_WIDTH_M, C.TABLE_HALF_LENGTH_M

    def table_top(ax, y_lo=-hl, y_hi=hl):
        ax.add_patch(pyplot.Rectangle((-hw, y_lo), 2 * hw, y_hi - y_lo, fc="#2e6b4f", ec="w", lw=2, alpha=0.25))
        ax.axvline(0, color="w", lw=0.8)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m, across the table)")

    # 1. Where the incoming balls bounced on the robot's half, and what the robot made of each.
    ax = axes[0]
    table_top(ax, -hl, 0.0)
    for k in range(1, 3):
        ax.axhline(-hl * k / 3, color="0.6", lw=0.6, ls=":")
        ax.axvline(-hw + 2 * hw * k / 3, color="0.6", lw=0.6, ls=":")
    v = turns.valid & np.isfinite(turns.in_land_xy_m).all(1)
    kinds = (("returned", v & turns.returned, "#1f77b4", "o"), ("hit, not returned", v & turns.hit & ~turns.returned,
             "#ff9f1c", "s"), ("missed", v & ~turns.hit, "#d62728", "x"))
    for label, m, c, mk in kinds:
        ax.scatter(turns.in_land_xy_m[m, 0], turns.in_land_xy_m[m, 1], s=14, c=c, marker=mk, lw=1,
                   label=f"{label} ({int(m.sum())})")
    xy = turns.in_land_xy_m
    for r in range(3):
        for c in range(3):
            cell = v & (xy[:, 0] >= -hw + 2 * hw * c / 3) & (xy[:, 0] < -hw + 2 * hw * (c + 1) / 3) & \
                (-xy[:, 1] >= hl * r / 3) & (-xy[:, 1] < hl * (r + 1) / 3)
            if cell.sum() >= 5:
                ax.text(-hw + 2 * hw * (c + 0.5) / 3, -hl * (r + 0.5) / 3, f"{100 * turns.hit[cell].mean():.0f} %",
                        ha="center", va="center", fontsize=10, weight="bold", color="k",
                        bbox=dict(fc="w", alpha=0.6, lw=0))
    ax.set_ylim(-hl - 0.05, 0.05)
    ax.set_xlim(-hw - 0.05, hw + 0.05)
    ax.set_ylabel("y (m; net at 0, robot's end at -1.37)")
    ax.set_title("where the incoming ball bounced\n(hit rate per cell; robot's half from above)", fontsize=10)
    ax.legend(fontsize=8, loc="lower center", bbox_to_anchor=(0.5, -0.33), ncol=2)

    # 2-3. One rally: each robot turn's ball (incoming and return) and paddle path.
    ball, paddle, alive = paths
    colors = pyplot.cm.viridis(np.linspace(0, 0.85, max(len(rally_turns), 1)))
    ax_top, ax_side = axes[1], axes[2]
    table_top(ax_top)
    ax_top.axhline(0, color="k", lw=1.5)
    ax_side.add_patch(pyplot.Rectangle((-hl, -0.03), 2 * hl, 0.03, fc="#2e6b4f", alpha=0.5))
    ax_side.plot([0, 0], [0, C.NET_HEIGHT_M], color="k", lw=2)
    for i, (k, label) in enumerate(rally_turns):
        m = alive[k] > 0
        b, p = ball[k][m], paddle[k][m]
        for ax, (a, c) in ((ax_top, (0, 1)), (ax_side, (1, 2))):
            ax.plot(b[:, a], b[:, c], "-", color=colors[i], lw=1.6, label=f"turn {i + 1}: {label}" if ax is ax_top else None)
            ax.plot(b[:1, a], b[:1, c], "o", color=colors[i], ms=4)
            ax.plot(p[:, a], p[:, c], "--", color=colors[i], lw=1.0, alpha=0.8)
    ax_top.plot([], [], "k-", label="ball"), ax_top.plot([], [], "k--", label="paddle")
    ax_top.set_xlim(-1.3, 1.3)
    ax_top.set_ylim(-hl - 0.6, hl + 0.3)
    ax_top.set_ylabel("y (m; robot at y < 0)")
    ax_top.set_title("one rally from above: ball (solid, o = throw) and paddle (dashed)", fontsize=10)
    ax_top.legend(fontsize=7, loc="upper right")
    ax_side.set_xlim(-hl - 0.6, hl + 0.3)
    ax_side.set_xlabel("y (m)")
    ax_side.set_ylabel("z (m above the table)")
    ax_side.set_aspect("equal")
    ax_side.set_title("the same rally from the side", fontsize=10)
    ax_side.grid(alpha=0.3)
    fig.suptitle(title, fontsize=11)
    save_figure(fig, path)


def run(args) -> int:
    import jax
    import numpy as np

    from ttjax import eval as ev
    from ttjax import policies
    from ttjax.runs import write_json
    from ttjax.trainers import rally
    from ttjax.cli.bench import device_name

    t_start = time.perf_counter()
    # Compiles persist in the checkout's .cache/ (as the tests'): a second run skips them.
    jax.config.update("jax_compilation_cache_dir", str(REPO / ".cache" / "jax"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    out = Path(args.out)
    pol_dir = _path(args.policy)
    stages = {}
    import shutil

    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("written by ttjax quickstart; a rerun replaces this folder's outputs\n")
    for name in OUTPUTS:          # an earlier quickstart's, never mixed with this one's
        shutil.rmtree(out / name, ignore_errors=True) if (out / name).is_dir() else (out / name).unlink(missing_ok=True)

    # 1. The shipped policy on fresh throws of its own player.
    t0 = time.perf_counter()
    cfg, theta, norm, _ = ev.load_run(pol_dir)
    env = rally.make_env(cfg, cfg.player)
    es_cfg = cfg.learner.resolved()
    fp = policies.flat(policies.make(cfg.policy, tuple(env.observation_size), int(env.action_size)),
                       jax.random.PRNGKey(0))
    scale = rally.action_scale(env)
    runner = ev.make_turn_runner(env, fp, es_cfg.horizon, scale, cfg.policy.obs_clip, es_cfg.obs_norm,
                                 cfg.fault_metric, cfg.sparse_metric)
    batch = min(256, args.throws)
    key = jax.random.PRNGKey(args.seed)
    keys = [jax.random.split(k, batch) for k in jax.random.split(key, -(-args.throws // batch))]
    _log(f"evaluating {pol_dir.name} on {len(keys) * batch} fresh {cfg.player} throws (the first call "
         "compiles: about a minute on 2 CPU cores)")
    before, turns = _evaluate(runner, theta, norm, keys)
    stages["evaluate_s"] = time.perf_counter() - t0
    print(f"shipped policy ({pol_dir.name}): {_fmt(before)}", flush=True)

    # The first rally of those throws (the simulated human returns unless they miss, by skill).
    t0 = time.perf_counter()
    miss_p = ev.miss_probability(cfg.player)
    u = np.asarray(jax.random.uniform(jax.random.PRNGKey(args.seed + 1), (len(turns),)))
    valid_idx = np.flatnonzero(turns.valid)
    # Drawn: the first of the first 20 rallies in which the robot played at least 3 turns (4 at most drawn).
    rallies = ev.assemble_rallies(turns, u, 20, miss_p, 4) or ev.assemble_rallies(turns, u, 1, miss_p, 4)
    per = np.bincount(rallies.rally_of_turn) if rallies is not None else np.array([1])
    pick = int(np.argmax(per >= 3)) if (per >= 3).any() else 0
    first = int(per[:pick].sum())
    idx = valid_idx[first:first + min(int(per[pick]), 4)]
    names = [("returned" if turns.returned[k] else "hit, not returned" if turns.hit[k] else "missed") for k in idx]
    flat_keys = np.concatenate([np.asarray(k) for k in keys])
    paths = _record(env, fp, es_cfg.horizon, scale, cfg.policy.obs_clip, es_cfg.obs_norm, theta, norm,
                    flat_keys[idx])
    stages["record_rally_s"] = time.perf_counter() - t0

    # 2. A short fine-tune from it, evaluated on the same throws.
    result = {"policy": str(args.policy), "player": cfg.player, "device": device_name(), "eval_seed": args.seed,
              "shipped": before}
    ft_dir, exported = out / "finetune", pol_dir
    if not args.no_finetune:
        from ttjax import trainers

        t0 = time.perf_counter()
        _log(f"fine-tuning with BGS from {args.config} (training sim; compiles the update first)")
        summary = trainers.train(_path(args.config), list(args.overrides) + [f"init_from={pol_dir}"], ft_dir, None)
        stages["finetune_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        _, theta_ft, norm_ft, _ = ev.load_run(ft_dir)
        after, _ = _evaluate(runner, theta_ft, norm_ft, keys)
        stages["evaluate_finetuned_s"] = time.perf_counter() - t0
        result["finetune"] = {"updates": summary["updates"], "env_steps": summary["env_steps"],
                              "wall_s": summary["wall_s"], "eval": after, "folder": str(ft_dir)}
        print(f"fine-tuned ({summary['updates']} BGS updates, {summary['env_steps']:,} env steps, "
              f"{summary['wall_s']:.0f} s): {_fmt(after)}", flush=True)
        exported = ft_dir

    # 3. Export (ONNX + manifest + numpy reference), checked against JAX.
    t0 = time.perf_counter()
    from ttjax import export

    manifest, jax_apply, mean, std = export._export_run(exported, out / "export")
    obs = (np.random.default_rng(0).normal(size=(1000, manifest["observation"]["frames"], len(mean))) * 2 * std
           + mean).astype(np.float32)
    agree = export.agreement(out / "export", jax_apply, obs)
    worst = max(agree["onnx_vs_jax"], agree["numpy_vs_jax"])
    result["export"] = {"folder": str(out / "export"), "files": manifest["files"], "agreement": agree}
    stages["export_s"] = time.perf_counter() - t0
    print(f"exported {exported.name} to {out / 'export'}: ONNX and the numpy reference agree with JAX to "
          f"{worst:.1e} on 1000 observations (actions up to {agree['max_abs_action']:.1f} rad/s)"
          + ("" if export.agreement_ok(agree) else
             f"; above `ttjax export`'s bar ({export.AGREEMENT_REL_TOL:g} x the largest action), which that command "
             "treats as an error"),
          flush=True)

    # 4. The picture.
    t0 = time.perf_counter()
    h, r = before["hit"], before["return"]
    title = (f"{pol_dir.name} on {before['valid']} fresh {cfg.player} throws: hits {100 * h['rate']:.1f} % "
             f"({100 * h['ci95'][0]:.1f}-{100 * h['ci95'][1]:.1f}), returns {100 * r['rate']:.1f} % "
             f"({100 * r['ci95'][0]:.1f}-{100 * r['ci95'][1]:.1f}); 95 % Wilson intervals")
    _figure(out / "quickstart.png", turns, list(zip(range(len(idx)), names)), paths, title)
    stages["figure_s"] = time.perf_counter() - t0
    stages["total_s"] = time.perf_counter() - t_start
    result["stages_s"] = stages
    result["rally_turns"] = names
    write_json(out / "quickstart.json", result)
    print(json.dumps({k: round(v, 1) for k, v in stages.items()}), flush=True)
    print(f"outputs in {out}/:\n"
          f"  quickstart.png   where the balls bounced and were returned, hit or missed; one rally from above and the side\n"
          f"  quickstart.json  the numbers above (rates, 95 % intervals, stage times)\n"
          + (f"  finetune/        the fine-tune run (config.json, checkpoints/, metrics.csv, learning_curve.png, "
             f"summary.json); `ttjax eval {ft_dir}` plays rallies with it\n" if not args.no_finetune else "")
          + f"  export/          what the robot runtime loads (policy.onnx, manifest.json, numpy reference)")
    return 0
