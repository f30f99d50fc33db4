"""The robot cell as `ttjax isr2`'s reality target: `reality: {target: "ttjax.cell.reality:CellReality",
env: {cell: experiments/cells/default.yaml}}`. Fine-tuning episodes and evaluations run in CellEnv
(the rally env's contract), on the human's changing throws of each round.

`episodes(..., record=n)` plays the batch with the cell's recorders on (one rollout: the ES
returns and, per robot step, the ball position and the joints' command/position/velocity come out
of the same lax.scan) and hands back the first n episodes' arrays (`EpisodeBatch.recordings`, a
ttjax.cell.recorders.Recording). `write_recordings` turns them into the files a real cell leaves
behind (the cameras' ball.csv with their noise, dropouts and false detections; the controller's
joints.csv), outside jit. The training side reads those files only, never the cell file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ttjax.isr2 import EpisodeBatch, SimReality, _rally_cfg


class CellReality(SimReality):
    """SimReality with the robot cell in place of the second rally sim."""

    name = "cell"

    def __init__(self, cfg):
        super().__init__(cfg)
        from ttjax.cell import config as cellcfg

        self.cell_file = dict(cfg.reality.env).get("cell") or str(cellcfg.DEFAULT_CELL)
        self.cell_config = cellcfg.load(self.cell_file)
        self._recording_runs: dict = {}

    def _group(self, round_index: int):
        import jax

        from ttjax import policies
        from ttjax.cell.env import CellEnv
        from ttjax.learners import es
        from ttjax.trainers import rally

        player = self.player(round_index)
        if player not in self._groups:
            rcfg = _rally_cfg(self.cfg, player, self.cfg.real_learner, 1)
            # record=True: the state carries the last policy step's robot-step arrays (a few hundred
            # floats), so one env serves the plain rollouts, the recording rollouts and the evaluations.
            env = CellEnv(self.cell_config, file=self.cell_file, distribution=player, record=True)
            pol = policies.make(rcfg.policy, tuple(env.observation_size), int(env.action_size))
            flat = policies.flat(pol, jax.random.PRNGKey(0))
            es_cfg = rcfg.learner.resolved()
            keys = es.EnvKeys(rcfg.fault_metric, rcfg.sparse_metric)
            scale = rally.action_scale(env)
            rollout = es.make_rollout(env, flat, es_cfg.horizon, scale, rcfg.policy.obs_clip, es_cfg.obs_norm, keys)
            run = jax.jit(jax.vmap(jax.vmap(rollout, in_axes=(None, None, 0)), in_axes=(0, None, 0)))
            throws = jax.jit(jax.vmap(lambda k: env.reset(k).info["throw"]))
            self._groups[player] = (rcfg, env, run, throws)
            rec = _recording_rollout(env, flat, es_cfg.horizon, scale, rcfg.policy.obs_clip, es_cfg.obs_norm, keys)
            self._recording_runs[player] = jax.jit(jax.vmap(jax.vmap(rec, in_axes=(None, None, 0)), in_axes=(0, None, 0)))
        return self._groups[player]

    def episodes(self, thetas, obs_norm, repeats, round_index, seed, record: int = 0) -> EpisodeBatch:
        if record <= 0:
            return super().episodes(thetas, obs_norm, repeats, round_index, seed)
        import jax
        import jax.numpy as jnp

        from ttjax.cell.recorders import Recording
        from ttjax.learners.es import _sum_moments

        rcfg, env, _, throws_of = self._group(round_index)
        run = self._recording_runs[self.player(round_index)]
        thetas = jnp.asarray(thetas)
        k = thetas.shape[0]
        keys = self._keys(k, repeats, round_index, seed)
        res, rec, out = run(thetas, obs_norm, keys)
        moments = _sum_moments(res.moments, ~res.faulted)
        take = min(int(record), k * repeats)
        rec, out = jax.device_get((rec, out))
        flat = lambda a: np.asarray(a).reshape((k * repeats,) + np.shape(a)[2:])[:take]  # noqa: E731
        recording = Recording(dt_s=env.sim_dt, ball_pos=flat(rec["ball_pos"]), q=flat(rec["q"]), qd=flat(rec["qd"]),
                              cmd=flat(rec["cmd"]), alive=flat(rec["alive"]), hit=flat(out["hit"]),
                              returned=flat(out["returned"]), fault=flat(out["fault"]), valid=flat(out["valid"]))
        seen = self._seen(env, throws_of, keys, round_index)
        return EpisodeBatch(np.asarray(res.ret), np.asarray(res.sparse_ret), np.asarray(res.faulted), moments, seen,
                            recording)

    def write_recordings(self, recordings, out_dir, seed: int = 0, first_id: int = 0) -> dict:
        """The cameras' ball.csv and the controller's joints.csv of Recordings (ttjax.cell.recorders),
        episode ids from `first_id` on; returns paths and counts (recorders.write_recordings)."""
        from ttjax.cell import recorders

        recs = [r for r in recordings if r is not None and len(r.hit)]
        if not recs:
            return {"episodes": 0}
        cat = lambda name: np.concatenate([getattr(r, name) for r in recs])  # noqa: E731
        rec = recorders.Recording(dt_s=recs[0].dt_s, **{n: cat(n) for n in ("ball_pos", "q", "qd", "cmd", "alive", "hit",
                                                                              "returned", "fault", "valid")})
        info = recorders.write_recordings(rec, self.cell_config.recorder, Path(out_dir), seed=seed, first_id=first_id)
        return {"episodes": int(len(rec.hit)), "hits": int(rec.hit.sum()), "returns": int(rec.returned.sum()), **info}

    def record_excitation(self, out_dir, seed: int = 0, first_id: int = 0, episodes: int = 16, duration_s: float = 2.4,
                          extra_steps=(0.1, 0.2, 0.3), extra_stairs=(0.08, 0.15)) -> dict:
        """A lab's robot identification run in the cell: the robot alone (no ball), from rest at home, driven
        by ttjax sysid-robot's excitation (ttjax.sysid_robot.record.commands: `episodes` smooth random
        sequences, one step sequence per joint, one more per fraction in extra_steps and one staircase per
        fraction in extra_stairs, all made safe by the safety layer), its controller's log written as
        out_dir/joints.csv (episode ids from first_id on, the recorder's joint noise on q) with the same
        columns as the fine-tuning rounds' joints.csv. Single-joint windows, which play hardly has, are what
        the coupled fit (`sysid_robot: {coupled: true}`) needs. The file appears whole or not at all."""
        import os
        import time

        from ttjax.cell import config as cellcfg
        from ttjax.cell.robot import CellRobot
        from ttjax.robot import default_limits, home_q
        from ttjax.robot.joint_log import write_joint_log
        from ttjax.sysid_robot import record

        t0 = time.perf_counter()
        cfg, rcfg = self.cell_config, self.cell_config.recorder
        rob = CellRobot(cellcfg.hidden_values(cfg), cfg.robot.dt_s, default_limits(), tick_steps=cfg.log_every_steps)
        tick = rcfg.joint_log_dt_s
        cmds = record.commands(default_limits(), home_q(), int(seed), int(episodes), float(duration_s), dt_s=tick,
                               extra_step_fractions=tuple(extra_steps), extra_stair_fractions=tuple(extra_stairs))
        q, qd = rob.drive(cmds)
        if rcfg.joint_noise > 0:
            q = q + np.random.default_rng(int(seed) + 1).normal(0.0, rcfg.joint_noise, q.shape)
        t = np.broadcast_to(np.arange(cmds.shape[1]) * tick, cmds.shape[:2])
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        tmp = out / "joints.csv.tmp"
        write_joint_log(tmp, t, cmds, q, qd, episode=[int(first_id) + i for i in range(cmds.shape[0])])
        os.replace(tmp, out / "joints.csv")
        return {"joints_csv": str(out / "joints.csv"), "episodes": int(cmds.shape[0]), "ticks": int(t.size),
                "duration_s": float(duration_s), "wall_s": time.perf_counter() - t0}


def _recording_rollout(env, flat, horizon: int, scale, obs_clip: float, use_obs_norm: bool, keys):
    """rollout(theta, obs_norm, key) -> (es.Rollout, per-robot-step arrays (T * S, ...), outcomes):
    ttjax.learners.es's masked episode (the same start and body, so the returns equal its
    make_rollout's) as a lax.scan over the horizon that also emits the cell's recorder arrays
    (CellEnv(record=True)'s info['record']) and the robot step's alive mask."""
    import jax
    import jax.numpy as jnp

    from ttjax.learners import es

    start, body = es._episode(env, flat, scale, obs_clip, use_obs_norm, keys)
    S = env.n_substeps

    def rollout(theta, obs_norm, key):
        c0 = start(key)

        def step(c, _):
            alive = c[3] > 0
            c2 = body(theta, obs_norm, c)
            m = c2[0].metrics
            return c2, (c2[0].info["record"], alive, alive & (m["hit"] > 0), alive & (m["land_opponent"] > 0))

        c, (rec, alive, hit, land) = jax.lax.scan(step, c0, None, length=horizon)
        _, ret, sparse, _, faulted, steps, moments = c
        flat_rec = {k: v.reshape((-1,) + v.shape[2:]) for k, v in rec.items()}
        flat_rec["alive"] = jnp.repeat(alive, S)
        out = {"hit": hit.any() & ~faulted, "returned": land.any() & ~faulted, "fault": faulted,
               "valid": c0[0].info["throw"].valid}
        return es.Rollout(ret, sparse, faulted, steps, moments), flat_rec, out

    return rollout
