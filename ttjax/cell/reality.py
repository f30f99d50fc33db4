"""The robot cell as `ttjax isr2`'s reality target: `reality: {target: "ttjax.cell.reality:CellReality",
env: {cell: experiments/cells/default.yaml}}`. Fine-tuning episodes and evaluations run in CellEnv
(the rally env's contract), on the human's changing throws of each round.
"""

from __future__ import annotations

from ttjax.isr2 import SimReality, _rally_cfg


class CellReality(SimReality):
    """SimReality with the robot cell in place of the second rally sim."""

    name = "cell"

    def __init__(self, cfg):
        super().__init__(cfg)
        from ttjax.cell import config as cellcfg

        self.cell_file = dict(cfg.reality.env).get("cell") or str(cellcfg.DEFAULT_CELL)
        self.cell_config = cellcfg.load(self.cell_file)

    def _group(self, round_index: int):
        import jax

        from ttjax import policies
        from ttjax.cell.env import CellEnv
        from ttjax.learners import es
        from ttjax.trainers import rally

        player = self.player(round_index)
        if player not in self._groups:
            rcfg = _rally_cfg(self.cfg, player, self.cfg.real_learner, 1)
            env = CellEnv(self.cell_config, file=self.cell_file, distribution=player)
            pol = policies.make(rcfg.policy, tuple(env.observation_size), int(env.action_size))
            flat = policies.flat(pol, jax.random.PRNGKey(0))
            es_cfg = rcfg.learner.resolved()
            rollout = es.make_rollout(env, flat, es_cfg.horizon, rally.action_scale(env), rcfg.policy.obs_clip,
                                      es_cfg.obs_norm, es.EnvKeys(rcfg.fault_metric, rcfg.sparse_metric))
            run = jax.jit(jax.vmap(jax.vmap(rollout, in_axes=(None, None, 0)), in_axes=(0, None, 0)))
            throws = jax.jit(jax.vmap(lambda k: env.reset(k).info["throw"]))
            self._groups[player] = (rcfg, env, run, throws)
        return self._groups[player]
