"""The rally trainer's configs (`task: rally`, `ttjax sweep`), and what a run records of one."""

from __future__ import annotations

import dataclasses

from ttjax import config, policies
from ttjax import pretrain as pretrain_mod
from ttjax.learners import es


@dataclasses.dataclass(frozen=True)
class TrainSpeed:
    """How the trainer runs a group's updates (the `speed:` section): speed only, each run's
    numbers are the same (returns to float round-off). A resumed run may change it."""

    lanes_one_batch: bool = dataclasses.field(default=True, metadata={
        "doc": "one device: a group's runs (seeds, or players x seeds) update as one batch of episodes "
               "(es.make_lanes_update, one compaction for all); false: a vmap of the one-run update (each "
               "run's loops under a per-run condition). Over a mesh always the vmap"})


@dataclasses.dataclass(frozen=True)
class RallyConfig:
    """The YAML schema of `task: rally` (experiments/rally_*.yaml)."""

    task: str = config.choice("rally", "rally")
    player: str = "s2r_oracle"          # ball distribution (ttjax.samplers.names()), e.g. player3_M0
    seed: int = config.bounded(0, lo=0)
    updates: int = config.bounded(100, lo=1)
    checkpoint_every: int = config.bounded(50, lo=1, doc="updates between orbax checkpoints")
    eval_every: int = config.bounded(0, lo=0, doc="updates between C.1 evaluations; 0 = final only")
    eval_episodes: int | None = config.bounded(None, lo=1, doc="None: seed 000 C.1 (es_presets.yaml)")
    env_class: str = "envs.rally:RallyEnv"   # module:Class of an env with the envs.base contract
    env: dict = dataclasses.field(default_factory=dict)  # the env's own config, passed through
    policy: policies.PolicyConfig = config.nested(policies.PolicyConfig)
    learner: es.ESConfig = config.nested(es.ESConfig)
    fault_metric: str = "physics_fault"
    sparse_metric: str = "sparse_reward"
    progress_every_s: float = config.bounded(2.0, lo=0.0)
    init_from: str = dataclasses.field(default="", metadata={
        "doc": "a rally run folder (ttjax train, ttjax pretrain): every seed starts from its policy "
               "and observation statistics; empty = the policy's own random init (seed 000)"})
    pretrain: pretrain_mod.PretrainConfig = config.nested(pretrain_mod.PretrainConfig)
    # Speed switches (also learner.speed, es.ESSpeed, and env.speed, e.g. envs.rally.RallySpeed): the
    # values a run used are in its summary.json ("speed").
    speed: TrainSpeed = config.nested(TrainSpeed)


@dataclasses.dataclass(frozen=True)
class SweepConfig(RallyConfig):
    """`ttjax sweep`: players x learner presets, the seeds of each pair vmapped as one training."""

    players: tuple[str, ...] = ("player1_M0", "player2_M0", "player3_M0", "player4_M0", "player5_M0")
    presets: tuple[str, ...] = ("bgs_sim",)
    seeds: tuple[int, ...] | None = None   # None: 0 .. C.1's count - 1
    vmap_players: bool = True              # all players in one compiled update where the env allows


def algo_of(preset: str) -> str:
    return "ars" if preset == "ars" else "bgs"


def config_dict(cfg) -> dict:
    d = config.to_dict(cfg)
    d["learner"] = config.to_dict(cfg.learner.resolved())
    return d
