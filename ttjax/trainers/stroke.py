"""`ttjax train` for the stroke task: the DDPG/TD3 family (ttjax.learners.td3) on envs.stroke.
Seeds are vmapped; epochs run in jitted blocks with an orbax checkpoint after each block.

Outputs (ttjax.runs.RunDir): metrics.csv + TensorBoard (one row per epoch, means over seeds, the
per-epoch evaluation on the fixed 1000-ball set), learning_curve.png, checkpoints/, summary.json
{"algo", "seed", "seeds", "updates", "env_steps", "wall_s", "compile_s", "eval": {"eps_d_cm",
"eps_h_cm", "success_rate"}, "per_seed": [...]}.

`init_from: RUN_DIR` starts from that run's last checkpoint (retraining after a racket change,
seed 001 Sec. 4.3; Table 3 right column in experiments/stroke_retrain.yaml).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from envs.stroke import StrokeConfig, StrokeEnv, summary_metrics
from ttjax import config as cfgmod
from ttjax.config import bounded, nested
from ttjax.errors import InputError
from ttjax.learners import td3
from ttjax.runs import Progress, RunDir, write_json


@dataclasses.dataclass(frozen=True)
class StrokeTrainConfig:
    """A stroke run: learner, env, seeds. `env.reward` follows `algo.vector_q` (Eq. 14 / Eq. 20)."""

    task: str = "stroke"
    seed: int = 0
    seeds: int = bounded(1, lo=1, doc="seeds trained at once (vmapped): seed, seed + 1, ...")
    eval_seed: int = 1000        # the key of the fixed evaluation set (same for every run)
    epochs_per_checkpoint: int = bounded(10, lo=1)
    init_from: str = ""          # a run folder: start from its last checkpoint (retraining)
    algo: td3.TD3Config = nested(td3.TD3Config)
    env: StrokeConfig = nested(StrokeConfig)


CONFIG = StrokeTrainConfig


def load_config(config_path, overrides=None) -> StrokeTrainConfig:
    cfg = cfgmod.load(StrokeTrainConfig, config_path, overrides)
    if cfg.task != "stroke":
        raise InputError(f"task must be 'stroke', got {cfg.task!r}", file=str(config_path), field="task")
    if cfg.init_from and not (Path(cfg.init_from) / "checkpoints").is_dir():
        raise InputError("no checkpoints in that run folder", file=str(config_path), field="init_from")
    return cfg


def envs_for(cfg: StrokeTrainConfig) -> tuple[StrokeEnv, StrokeEnv]:
    """The training env (Table 2 training column) and the evaluation env (evaluation column)."""
    env_cfg = dataclasses.replace(cfg.env, reward="vector" if cfg.algo.vector_q else "scalar")
    return (StrokeEnv(dataclasses.replace(env_cfg, ranges="training")),
            StrokeEnv(dataclasses.replace(env_cfg, ranges="evaluation")))


def seed_keys(cfg: StrokeTrainConfig) -> jnp.ndarray:
    return jnp.stack([jax.random.PRNGKey(cfg.seed + i) for i in range(cfg.seeds)])


def like_state(cfg: StrokeTrainConfig, env: StrokeEnv, seeds: int) -> td3.AgentState:
    """A template AgentState (batched over `seeds`) for restoring a checkpoint into."""
    one = jax.eval_shape(lambda k: td3.init(k, cfg.algo, env.observation_size, env.action_size),
                         jax.random.PRNGKey(0))
    return jax.tree.map(lambda x: np.zeros((seeds,) + x.shape, x.dtype), one)


def save_agent(run_dir, epoch: int, state: td3.AgentState, cfg: StrokeTrainConfig, extra=None) -> None:
    from ttjax.checkpoint import Checkpointer

    ck = Checkpointer(run_dir)
    ck.save(epoch, state, {"epoch": int(epoch), "config": cfgmod.to_dict(cfg), **(extra or {})})
    ck.close()


def load_agent(run_dir, cfg: StrokeTrainConfig, env: StrokeEnv, seeds: int | None = None):
    """(AgentState batched over seeds, meta) of a run folder's last checkpoint."""
    from ttjax.checkpoint import Checkpointer

    ck = Checkpointer(run_dir, must_exist=True)
    state, meta = ck.restore(like_state(cfg, env, seeds or cfg.seeds))
    ck.close()
    return state, meta


def evaluate_agent(state: td3.AgentState, cfg: StrokeTrainConfig, eval_env: StrokeEnv,
                   episodes: int | None = None) -> dict:
    """Eq. 17-19 and success of one (unbatched) agent on the fixed evaluation set."""
    n = episodes or cfg.algo.eval_episodes
    eval_states = td3.evaluation_states(eval_env, jax.random.PRNGKey(cfg.eval_seed), n)
    m = jax.jit(lambda s, e: td3.evaluate(s, e, eval_env, cfg.algo))(state, eval_states)
    return {**summary_metrics(m["r_d"], m["r_h"], m["success"]),
            **{k: float(v) for k, v in m.items()}}


def _row(epoch_rows: dict, e: int) -> dict:
    """Per-epoch row, means over seeds, with Eq. 18/19 computed per seed then averaged."""
    per_seed = [summary_metrics(epoch_rows["eval_r_d"][s, e], epoch_rows["eval_r_h"][s, e],
                                epoch_rows["eval_success"][s, e]) for s in range(epoch_rows["eval_r_d"].shape[0])]
    row = {"epoch": e + 1}
    for k in ("eps_d_cm", "eps_h_cm", "success_rate"):
        row[k] = float(np.mean([p[k] for p in per_seed]))
    for k, v in epoch_rows.items():
        row[k] = float(np.nanmean(np.asarray(v)[:, e])) if np.any(np.isfinite(np.asarray(v)[:, e])) else float("nan")
    return row


def run(cfg: StrokeTrainConfig, out_dir, *, resume=None, progress=True, init_state=None) -> dict:
    """Train `cfg` (seeds vmapped) into `out_dir`; the body of `train` for callers with a config."""
    env, eval_env = envs_for(cfg)
    start, run_epochs = td3.make_parts(cfg.algo, env, eval_env, eval_key=jax.random.PRNGKey(cfg.eval_seed))
    keys = seed_keys(cfg)
    if init_state is None and cfg.init_from:
        pre_cfg = load_config_from_meta(cfg.init_from)
        pre_state, _ = load_agent(cfg.init_from, pre_cfg, envs_for(pre_cfg)[0])
        pre_state = _match_seeds(pre_state, cfg.seeds)
        init_state = jax.vmap(lambda s: td3.for_retraining(s, cfg.algo))(pre_state)
    if init_state is not None:
        state, eval_states, epoch_keys = jax.vmap(start)(keys, init_state)
    else:
        state, eval_states, epoch_keys = jax.vmap(lambda k: start(k))(keys)
    rundir = RunDir(out_dir, resume=resume is not None)
    # summary.json marks a finished run: a stale one must not outlive the run now starting
    (Path(out_dir) / "summary.json").unlink(missing_ok=True)
    write_json(Path(out_dir) / "config.json", cfgmod.to_dict(cfg))
    first_epoch, wall_before = 0, 0.0
    if resume is not None:
        state, meta = load_agent(resume, cfg, env)
        first_epoch = int(meta["epoch"])
        rundir.truncate("epoch", first_epoch)
        done = rundir.rows
        wall_before = float(done[-1].get("wall_s", 0.0)) if done else 0.0  # the interrupted run's share
    block = jax.jit(jax.vmap(run_epochs, in_axes=(0, 0, 0, None)))  # first epoch unbatched
    bar = Progress(cfg.algo.epochs, unit="epochs", start=first_epoch) if progress else None
    t0 = time.perf_counter()
    compile_s = 0.0
    compiled = {}
    e = first_epoch
    all_rows = None
    while e < cfg.algo.epochs:
        n = min(cfg.epochs_per_checkpoint, cfg.algo.epochs - e)
        if n not in compiled:  # one executable per block length (usually one in all)
            tb = time.perf_counter()
            compiled[n] = block.lower(state, eval_states, epoch_keys[:, e:e + n], jnp.int32(e)).compile()
            compile_s += time.perf_counter() - tb
        state, rows = compiled[n](state, eval_states, epoch_keys[:, e:e + n], jnp.int32(e))
        rows = jax.tree.map(np.asarray, jax.block_until_ready(rows))
        for i in range(n):
            row = _row(rows, i)
            row["epoch"] = e + i + 1
            row["wall_s"] = wall_before + time.perf_counter() - t0
            rundir.log(row, step_key="epoch")
        all_rows = rows if all_rows is None else {k: np.concatenate([all_rows[k], rows[k]], 1) for k in rows}
        e += n
        save_agent(out_dir, e, state, cfg)
        if bar:
            last = rundir.rows[-1]
            bar.update(e, force=True, success=last["success_rate"], eps_d_cm=last["eps_d_cm"],
                       eps_h_cm=last["eps_h_cm"])
    wall = wall_before + time.perf_counter() - t0
    rundir.learning_curve("epoch", ["success_rate", "eps_d_cm", "eps_h_cm", "critic_loss"],
                          title=f"stroke {cfg.algo.name} ({cfg.seeds} seed(s))")
    last = rundir.rows[-1]
    per_seed = []
    if all_rows is not None:
        for s in range(cfg.seeds):
            per_seed.append(summary_metrics(all_rows["eval_r_d"][s, -1], all_rows["eval_r_h"][s, -1],
                                            all_rows["eval_success"][s, -1]))
    summary = {
        "algo": cfg.algo.name, "seed": cfg.seed, "seeds": cfg.seeds,
        "updates": int(np.asarray(state.updates).max()), "env_steps": int(np.asarray(state.episodes).max()),
        "wall_s": wall, "compile_s": compile_s, "train_s": wall - compile_s,
        "device": f"{jax.devices()[0].platform}: {jax.devices()[0].device_kind}",
        "eval": {k: last[k] for k in ("eps_d_cm", "eps_h_cm", "success_rate")},
        "per_seed": per_seed, "racket_mode": cfg.env.racket_mode,
        "racket": {"restitution": cfg.env.racket_restitution, "friction": cfg.env.racket_friction},
        "init_from": cfg.init_from or None,
        # resumed: wall_s adds the interrupted run's wall up to that epoch; compile_s is this run's only
        "resumed_from_epoch": first_epoch if resume is not None else None,
    }
    rundir.summary(summary)
    rundir.close()
    return summary


def _match_seeds(state, seeds):
    n = jax.tree.leaves(state)[0].shape[0]
    if n == seeds:
        return state
    return jax.tree.map(lambda x: jnp.stack([x[i % n] for i in range(seeds)]), state)


def load_config_from_meta(run_dir) -> StrokeTrainConfig:
    """The config a run folder was trained with (its config.json)."""
    import json

    path = Path(run_dir) / "config.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        raise InputError("missing or not JSON (not a stroke run folder?)", file=str(path)) from None
    return cfgmod.from_dict(StrokeTrainConfig, data, file=str(path))


def train(config_path, overrides, out_dir, resume=None) -> dict:
    cfg = load_config(config_path, overrides)
    return run(cfg, out_dir, resume=resume)
