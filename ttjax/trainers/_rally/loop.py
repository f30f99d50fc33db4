"""The rally training loop over updates of one compiled batch of runs: logging, checkpoints, evaluation."""

from __future__ import annotations

import os
import platform
import time

import jax
import numpy as np

from ttjax.learners import es
from ttjax.runs import Progress, RunDir
from ttjax.trainers._rally.configs import RallyConfig
from ttjax.trainers._rally.group import Group, seed_keys


def device_name() -> str:
    d = jax.devices()[0]
    kind = getattr(d, "device_kind", d.platform)
    if d.platform == "cpu":
        return f"CPU ({platform.processor() or platform.machine()}), {os.cpu_count()} cores"
    return f"{kind} x{jax.device_count()}"


class RunLog:
    """Where the rows of some lanes of a batched training go: one RunDir per run."""

    def __init__(self, run: RunDir, lanes, seeds):
        self.run, self.lanes, self.seeds = run, np.asarray(lanes), list(seeds)


def train_group(cfg: RallyConfig, group: Group, seeds: list[int], run: RunDir, ckpt,
                 state: es.ESState, meta: dict, label: str = "") -> tuple[es.ESState, dict]:
    """Run updates state.update .. cfg.updates for a batch of seeds; log, checkpoint, evaluate."""
    return train_batch(cfg, group, seeds, [RunLog(run, range(len(seeds)), seeds)], ckpt, state, meta, label)


def train_batch(cfg: RallyConfig, group: Group, seeds: list[int], logs: list[RunLog], ckpt,
                 state: es.ESState, meta: dict, label: str = "") -> tuple[es.ESState, dict]:
    """The loop over updates of one compiled batch (lanes = seeds, or players x seeds); each
    RunLog gets the rows of its lanes. Progress reports env steps/s of the whole batch."""
    keys = seed_keys(seeds)
    steps_per_update = group.es_cfg.env_steps_per_update
    start = int(np.asarray(state.update)[0])
    wall0 = float(meta.get("wall_s", 0.0))
    progress = Progress(cfg.updates, every_s=cfg.progress_every_s, start=start)
    t0 = time.perf_counter()
    t_last, u_last = t0, start

    def record(done, metrics, ev):
        nonlocal t_last, u_last
        m = jax.device_get(metrics)   # waits for that update only: the next one is already queued
        ev = None if ev is None else jax.device_get(ev)
        now = time.perf_counter()
        wall = wall0 + now - t0
        for log in logs:
            row = {"update": done, "env_steps": done * steps_per_update, "wall_s": wall}
            row.update({k: float(np.mean(v[log.lanes])) for k, v in m.items()})
            if len(log.lanes) > 1:
                row.update({f"return_mean_seed{s}": float(m["return_mean"][i]) for i, s in zip(log.lanes, log.seeds)})
            if ev is not None:
                row.update({f"eval_{k}": float(np.mean(v[log.lanes])) for k, v in ev.items()})
            log.run.log(row)
        if now - t_last >= cfg.progress_every_s or done == cfg.updates:
            rate = (done - u_last) / max(now - t_last, 1e-9)
            progress.update(done, force=True, **{"env_steps/s": rate * steps_per_update * len(seeds),
                                                 "return": float(np.mean(m["return_mean"])),
                                                 **({"run": label} if label else {})})
            t_last, u_last = now, done
        return wall

    # Update u + 1 is dispatched before update u's metrics are fetched and logged, so the host's
    # logging overlaps the device's next update (the same updates, in the same order).
    pending = None
    for u in range(start, cfg.updates):
        state, metrics = group.update(state, keys["train"])
        done = u + 1
        ev = None
        if cfg.eval_every and done % cfg.eval_every == 0 and done < cfg.updates:
            ev = group.evaluate(state.theta, state.obs_norm, keys["eval"])
        if pending is not None:
            record(*pending)
        pending = (done, metrics, ev)
        if done % cfg.checkpoint_every == 0 or done == cfg.updates:
            wall = record(*pending)
            pending = None
            ckpt.save(done, state, {**meta, "update": done, "wall_s": wall})
    if pending is not None:
        record(*pending)
    meta = {**meta, "update": cfg.updates, "wall_s": wall0 + time.perf_counter() - t0}
    return state, meta


def evaluate_runs(group: Group, state: es.ESState, seeds) -> list[dict]:
    ev = jax.device_get(group.evaluate(state.theta, state.obs_norm, seed_keys(seeds)["eval"]))
    return [{k: float(v[i]) for k, v in ev.items()} for i in range(len(seeds))]
