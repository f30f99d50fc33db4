"""An exported policy (ttjax export: ONNX + the numpy safety layer) scored in the robot cell the way
the robot runs it: a host loop over policy steps calls onnxruntime on the batch's observations and the
runtime's numpy safety layer on its measured joints, and the cell's physics steps in jit.
"""

from __future__ import annotations

import numpy as np


def evaluate_export(cell_cfg, export_dir, *, cell_file=None, player=None, turns: int = 256, batch: int = 64,
                    seed: int = 0, threads: int = 1) -> dict:
    """`turns` robot turns (one throw each) -> hit/return/fault rates with 95 % Wilson intervals.
    A faulted turn is a miss."""
    import jax
    import jax.numpy as jnp

    from ttjax import eval as ev
    from ttjax import export_runtime
    from ttjax.cell.env import CellEnv
    from ttjax.export import INPUT_NAME, OUTPUT_NAME, onnx_session

    exp = export_runtime.load(export_dir)
    sess = onnx_session(exp.onnx_path, threads=threads)
    env = CellEnv(cell_cfg, file=cell_file, distribution=player, runtime_safety=True)
    if abs(exp.dt_s - env.dt) > 1e-9:
        from ttjax.errors import InputError

        raise InputError(f"the export's safety layer runs at {exp.dt_s:g} s, the cell's policy at {env.dt:g} s",
                         file=str(export_dir), field="safety.dt_s")
    reset, step = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
    key = jax.random.PRNGKey(seed)
    hit_all, ret_all, fault_all, valid_all = [], [], [], []
    n_done = 0
    while n_done < turns:
        key, k = jax.random.split(key)
        s = reset(jax.random.split(k, batch))
        valid = np.asarray(s.info["throw"].valid)
        prev = np.zeros((batch, env.action_size))
        alive = np.ones(batch, bool)
        hit, fault = np.zeros(batch, bool), np.zeros(batch, bool)
        sparse = np.zeros(batch)
        for _ in range(env.cell_config.episode_steps):       # the robot's loop: host side, one policy step a turn
            obs = np.asarray(s.obs, np.float32)
            raw = sess.run([OUTPUT_NAME], {INPUT_NAME: obs})[0]
            safe = exp.safe_command(np.asarray(s.data.q, np.float64), prev, raw)
            prev = safe
            s = step(s, jnp.asarray(safe, jnp.float32))
            m = jax.device_get({k_: s.metrics[k_] for k_ in ("hit", "sparse_reward", "physics_fault")})
            hit |= alive & (m["hit"] > 0)
            sparse += alive * np.nan_to_num(m["sparse_reward"])
            fault |= alive & (m["physics_fault"] > 0)
            alive &= np.asarray(s.done) == 0
            if not alive.any():
                break
        take = min(batch, turns - n_done)
        sparse = np.where(fault, -2.0, sparse)
        hit_all.append((hit & ~fault)[:take]); ret_all.append((sparse >= 2.0)[:take])
        fault_all.append(fault[:take]); valid_all.append(valid[:take])
        n_done += take
    hit, ret, fault, valid = (np.concatenate(x) for x in (hit_all, ret_all, fault_all, valid_all))
    n = int(valid.sum())
    h, r, f = int((hit & valid).sum()), int((ret & valid).sum()), int((fault & valid).sum())
    return {"export": str(export_dir), "turns": turns, "valid_throws": n, "hits": h, "returns": r, "faults": f,
            "hit_rate": h / max(n, 1), "return_rate": r / max(n, 1), "fault_rate": f / max(n, 1),
            "hit_ci95": ev.wilson_interval(h, n), "return_ci95": ev.wilson_interval(r, n),
            "player": player or cell_cfg.throws.distribution, "ball": env.ball.kind}
