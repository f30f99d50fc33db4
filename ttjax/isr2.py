"""Iterative Sim-to-Real (seed 000 C): train in sim, fine-tune on a reality target, update the
human model from what was seen there, adapt in sim from the fine-tuned weights, repeat.

The reality target is pluggable (`RealityTarget`: what a real robot cell implements); the default
is a separate simulator that differs as a real cell does. The S2R, S2R+FT and S2R-Oracle baselines
run from the same command, and every iteration writes its player model, checkpoint and evaluation.
"""

from __future__ import annotations

import dataclasses
import importlib
import time
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np

from ttjax import config
from ttjax.errors import InputError


# ------------------------------------------------------------------ config
@dataclasses.dataclass(frozen=True)
class Budgets:
    """Update counts (seed 000 C: 3 iterations; 30k-45k first sim round, 5k adapting rounds;
    60 + 70 + 70 = 200 real fine-tuning updates; S2R-Oracle+FT gets 35 % of that budget, K)."""

    iterations: int = config.bounded(3, lo=1, hi=10)
    sim_updates_first: int = config.bounded(4, lo=1, doc="seed: 30k-45k")
    sim_updates_adapt: int = config.bounded(2, lo=1, doc="seed: 5k")
    finetune_updates: tuple[int, ...] = (2, 2, 2)  # seed: (60, 70, 70), one per iteration
    seeds: int = config.bounded(3, lo=1, doc="C.1: 3 seeds per sim round")
    select_episodes: int = config.bounded(50, lo=1, doc="C.1: 50 episodes on the reality target per seed")
    oracle_finetune_fraction: float = config.bounded(0.35, lo=0.0, hi=1.0)


@dataclasses.dataclass(frozen=True)
class RealityConfig:
    """The reality target. `target: sim` is a separate simulator instance that differs from the
    training one as a real cell does; `module:Class` names any `RealityTarget` implementation."""

    target: str = "sim"
    ball_model: str = dataclasses.field(default="gao", metadata={
        "doc": "the reality's ball (the ttjax sysid ball_model.json of the cell; 'gao' has spin and Magnus)"})
    players: tuple[str, ...] | None = None   # the human's behaviour per fine-tuning round;
    # None: <player>_M1, <player>_M2, <player>_M2 ... (seed 000 Table 1: how each player changed)
    obs_noise_ball_m: float = config.bounded(0.003, lo=0.0, hi=0.1, doc="vision noise (std, m)")
    obs_noise_joint: float = config.bounded(0.0005, lo=0.0, hi=0.1, doc="encoder noise (std, rad or m)")
    latency: bool = True                     # its own Table 4 draws (its own random stream)
    key_offset: int = config.bounded(100_003, lo=0, doc="reality's random stream differs from training's")
    env: dict = dataclasses.field(default_factory=dict)  # further env-config keys of the reality


@dataclasses.dataclass(frozen=True)
class EvalSettings:
    rallies: int = config.bounded(50, lo=1, doc="seed 000 H: 50 rallies")
    max_robot_turns: int = config.bounded(30, lo=1)
    batch: int = config.bounded(128, lo=1)


SYSID_OPTIONS = ("frame", "transform", "folds", "search_trajectories", "max_rounds", "seed", "fit_step_ms",
                 "timestamps", "same_time", "fit_contacts")
SYSID_ROBOT_OPTIONS = ("folds", "seed", "window_s", "coupled", "servo_dt_s")
EXCITATION_OPTIONS = ("episodes", "duration_s", "extra_steps", "extra_stairs")


@dataclasses.dataclass(frozen=True)
class IdentificationConfig:
    """Each iteration's identification from the reality's recordings (issue 35): after the
    fine-tuning round, `ttjax sysid` on the cameras' ball tracks and `ttjax sysid-robot` on the
    joint logs of every round so far; the next sim round trains on the fitted ball_model.json and
    servo_model.json. A reality that hands back no recordings (SimReality) skips it (reported)."""

    enabled: bool = False
    max_throws: int = config.bounded(300, lo=1, hi=100_000,
                                     doc="episodes recorded per fine-tuning round (the fits use all rounds so far, up to fit_max_throws)")
    fit_max_throws: int = config.bounded(0, lo=0, doc="most episodes one fit uses, an equal share of each round "
                                                    "so far (the first of each); 0: all")
    sysid: dict = dataclasses.field(default_factory=dict, metadata={
        "doc": f"ttjax.sysid.pipeline.identify options ({', '.join(SYSID_OPTIONS)})"})
    sysid_robot: dict = dataclasses.field(default_factory=dict, metadata={
        "doc": f"ttjax.sysid_robot.entry.identify_file options ({', '.join(SYSID_ROBOT_OPTIONS)})"})
    excitation: dict = dataclasses.field(default_factory=dict, metadata={
        "doc": "a robot identification run each iteration, on a reality that has one (CellReality.record_excitation "
               f"options: {', '.join(EXCITATION_OPTIONS)}); its joint log joins the fine-tuning rounds' in "
               "sysid-robot's fit, uncapped. Empty: none, the fit sees play only"})
    spin: bool = dataclasses.field(default=True, metadata={
        "doc": "the next human model carries the spin of the fitted throws (where the fit names magnus_spin)"})
    racket: bool = dataclasses.field(default=True, metadata={
        "doc": "also read the paddle's restitution from the rounds' racket hits (`ttjax sysid-racket`: ball tracks "
               "and joint logs); the next sim round's ball model carries it (the sysid fit's, paddle_restitution "
               "replaced where enough hits agree)"})

    def __post_init__(self):
        for name, known in (("sysid", SYSID_OPTIONS), ("sysid_robot", SYSID_ROBOT_OPTIONS),
                            ("excitation", EXCITATION_OPTIONS)):
            bad = sorted(set(getattr(self, name)) - set(known))
            if bad:
                raise ValueError(f"identification.{name}: unknown option {bad[0]!r} (known: {', '.join(known)})")


VARIANTS = ("isr2", "s2r", "s2r_ft", "s2r_oracle")


@dataclasses.dataclass(frozen=True)
class ISR2Speed:
    """Speed switches of the loop (recorded in isr2.json)."""

    batch_first_rounds: bool = dataclasses.field(default=True, metadata={
        "doc": "train the first sim rounds that start from the same policy (i-S2R's on D_0, S2R's on "
               "s2r_distribution, S2R-Oracle's) as one compiled player batch (ttjax.trainers.rally."
               "build_player_batch: their throw boxes an env parameter; the same seeds and keys as one by "
               "one), where their distributions allow it; else one after the other"})


@dataclasses.dataclass(frozen=True)
class ISR2Config:
    """`experiments/isr2_*.yaml`: the whole i-S2R run of one player."""

    player: str = "player3"                 # seed 000's player 1-5: D_0 is its Table 1 M0
    initial_model: str | None = None        # None: <player>_M0 of the ball tables; else a player-model file
    seed: int = config.bounded(0, lo=0)
    env: dict = dataclasses.field(default_factory=dict)   # the training sim's env config (trainer's env:)
    policy: dict = dataclasses.field(default_factory=dict)
    sim_learner: dict = dataclasses.field(default_factory=lambda: {"preset": "bgs_sim"})
    real_learner: dict = dataclasses.field(default_factory=lambda: {"preset": "bgs_real"})
    budgets: Budgets = config.nested(Budgets)
    reality: RealityConfig = config.nested(RealityConfig)
    evaluation: EvalSettings = config.nested(EvalSettings)
    baselines: tuple[str, ...] = ("s2r", "s2r_ft", "s2r_oracle")   # + "isr2": i-S2R without identification
    oracle_distribution: str = "s2r_oracle"   # seed 000 Table 9
    s2r_distribution: str = dataclasses.field(default="", metadata={
        "doc": "S2R's own sim round (from init_from, sim_updates_first updates) on this distribution, e.g. a "
               "Table 9 column; empty: S2R is i-S2R's first sim round (trained on D_0)"})
    identification: IdentificationConfig = config.nested(IdentificationConfig)
    compare_seed: int = config.bounded(7, lo=0, doc="the final comparison plays every variant on these throws")
    init_from: str = dataclasses.field(default="", metadata={
        "doc": "a rally run folder (e.g. ttjax pretrain's): the first sim round of i-S2R and the "
               "S2R-Oracle sim round start from its policy; empty = random init (seed 000)"})
    coverage: float = config.bounded(0.98, lo=0.5, hi=1.0, doc="central share of each estimated range")
    min_throws: int = config.bounded(10, lo=2, doc="fewer throws seen: keep the previous human model")
    speed: ISR2Speed = config.nested(ISR2Speed)

    def __post_init__(self):
        if len(self.budgets.finetune_updates) < self.budgets.iterations:
            raise ValueError(f"budgets.finetune_updates needs {self.budgets.iterations} entries")
        unknown = set(self.baselines) - set(VARIANTS)
        if unknown:
            raise ValueError(f"unknown baseline {sorted(unknown)[0]!r} ({', '.join(VARIANTS)})")


# ------------------------------------------------------------------ the reality target
class EpisodeBatch(NamedTuple):
    """What a cell reports for a batch of episodes (candidates x repeats)."""

    reward: np.ndarray        # (K, m) episode reward (Table 5 real weights)
    sparse: np.ndarray        # (K, m) C.1 sparse reward
    faulted: np.ndarray       # (K, m) bool: the robot faulted or stopped
    obs_moments: Any          # policies.ObsMoments summed over the non-faulted episodes
    throws: Any               # human_models.Throws: the incoming balls seen (start state, landing)
    recordings: Any = None    # the recorders' arrays of the first `record` episodes (a cell's
    #                           ttjax.cell.recorders.Recording), None where the target records nothing


class RealityTarget(Protocol):
    """The interface a real robot cell implements for i-S2R (and the default sim reality does).

    `episodes` plays each candidate parameter vector for `repeats` episodes against the human
    and reports rewards, faults, observation statistics and the balls the human played (from the
    vision system's trajectories); `evaluate` plays rallies (seed 000 H) and returns the
    `ttjax.eval` report. Everything the learner does between calls is pure and lives here.

    Optional, for the identification step: `episodes(..., record=n)` also hands back the recorder
    arrays of its first n episodes (EpisodeBatch.recordings), and `write_recordings(list, out_dir,
    seed, first_id) -> dict` writes them as the cell's files (ball.csv for `ttjax sysid`,
    joints.csv for `ttjax sysid-robot`). A target without them is identified from nothing: the
    step is skipped and says so.
    """

    name: str

    def episodes(self, thetas, obs_norm, repeats: int, round_index: int, seed: int) -> EpisodeBatch: ...

    def evaluate(self, theta, obs_norm, round_index: int, seed: int, settings: EvalSettings,
                 out_png: Path | None = None) -> dict: ...


def _rally_cfg(cfg: ISR2Config, distribution: str, learner: dict, updates: int, env_over: dict | None = None,
               seed: int | None = None):
    """The rally trainer's config for one sim round on `distribution`."""
    from ttjax.trainers import rally

    env = dict(cfg.env)
    env["ball_distribution"] = distribution
    if env_over:
        env.update(env_over)
    data = {"task": "rally", "player": distribution, "seed": cfg.seed if seed is None else seed,
            "updates": int(updates), "checkpoint_every": max(1, min(int(updates), 10)),
            "env": env, "policy": dict(cfg.policy), "learner": dict(learner), "progress_every_s": 5.0}
    return config.from_dict(rally.RallyConfig, data, file="isr2 config")


class SimReality:
    """Default reality: a separate rally-env instance with the cell's ball model, its own latency
    draws and random stream, observation noise, and the human's changing behaviour per round."""

    name = "sim"

    def __init__(self, cfg: ISR2Config):
        self.cfg = cfg
        r = cfg.reality
        self.players = list(r.players) if r.players else [
            f"{cfg.player}_M{min(i + 1, 2)}" for i in range(cfg.budgets.iterations + 1)]
        self._groups: dict[int, Any] = {}
        self._runners: dict[int, Any] = {}

    def env_overrides(self) -> dict:
        r = self.cfg.reality
        return {"ball_model": r.ball_model, "obs_noise_ball_m": r.obs_noise_ball_m,
                "obs_noise_joint": r.obs_noise_joint, "latency": r.latency, "reward_weights": "real", **r.env}

    def player(self, round_index: int) -> str:
        return self.players[min(round_index, len(self.players) - 1)]

    def _group(self, round_index: int):
        import jax

        from ttjax import policies
        from ttjax.learners import es
        from ttjax.trainers import rally

        player = self.player(round_index)
        if player not in self._groups:
            rcfg = _rally_cfg(self.cfg, player, self.cfg.real_learner, 1, self.env_overrides())
            env = rally.make_env(rcfg, player)
            pol = policies.make(rcfg.policy, tuple(env.observation_size), int(env.action_size))
            flat = policies.flat(pol, jax.random.PRNGKey(0))
            es_cfg = rcfg.learner.resolved()
            rollout = es.make_rollout(env, flat, es_cfg.horizon, rally.action_scale(env), rcfg.policy.obs_clip,
                                      es_cfg.obs_norm, es.EnvKeys(rcfg.fault_metric, rcfg.sparse_metric))
            run = jax.jit(jax.vmap(jax.vmap(rollout, in_axes=(None, None, 0)), in_axes=(0, None, 0)))
            throws = jax.jit(jax.vmap(lambda k: env.reset(k).info["throw"]))
            self._groups[player] = (rcfg, env, run, throws)
        return self._groups[player]

    def _keys(self, k: int, repeats: int, round_index: int, seed: int):
        import jax

        key = jax.random.PRNGKey(self.cfg.reality.key_offset + 7919 * round_index + seed)
        return jax.random.split(key, k * repeats).reshape(k, repeats, -1)

    def _seen(self, env, throws_of, keys, round_index: int):
        from ttjax import human_models as hm

        th = throws_of(keys.reshape(-1, keys.shape[-1]))
        valid = np.asarray(th.valid)
        pos, vel, spin = (np.asarray(a)[valid] for a in (th.pos_m, th.vel_mps, th.spin_radps))
        # The cell sees each ball's flight: where it bounced comes from its own (reality's) ball.
        land = hm.landing_points(pos, vel, spin, (env.ball_model, env.ball_params)) if len(pos) else np.zeros((0, 2))
        return hm.Throws(pos, vel, land, np.zeros(len(pos), np.int32), source=f"reality round {round_index}")

    def episodes(self, thetas, obs_norm, repeats, round_index, seed, record: int = 0) -> EpisodeBatch:
        """`record` is ignored: this reality hands back no recordings."""
        import jax.numpy as jnp

        from ttjax.learners.es import _sum_moments

        rcfg, env, run, throws_of = self._group(round_index)
        thetas = jnp.asarray(thetas)
        keys = self._keys(thetas.shape[0], repeats, round_index, seed)
        res = run(thetas, obs_norm, keys)
        moments = _sum_moments(res.moments, ~res.faulted)
        seen = self._seen(env, throws_of, keys, round_index)
        return EpisodeBatch(np.asarray(res.ret), np.asarray(res.sparse_ret), np.asarray(res.faulted), moments, seen)

    def evaluate(self, theta, obs_norm, round_index, seed, settings, out_png=None) -> dict:
        from ttjax import eval as ev

        rcfg, env, _, _ = self._group(round_index)
        ecfg = ev.EvalConfig(rallies=settings.rallies, max_robot_turns=settings.max_robot_turns,
                             batch=settings.batch, seed=self.cfg.reality.key_offset + 31 * round_index + seed)
        report, rallies = ev.evaluate_policy(rcfg, theta, obs_norm, self.player(round_index), ecfg, env=env)
        if out_png is not None:
            ev.heatmap_figure(ev.heatmaps(rallies.turns), out_png, f"reality ({self.player(round_index)})")
        report.pop("lengths_raw", None)
        t = rallies.turns
        n = int(len(t))
        report["hit_ci95"] = list(ev.wilson_interval(int(t.hit.sum()), n))
        report["return_ci95"] = list(ev.wilson_interval(int(t.returned.sum()), n))
        # Per robot turn, in the order played (turn i has the same throw key in every call with this
        # seed): what paired comparisons between policies pair on.
        report["turns"] = {"hit": t.hit.astype(int).tolist(), "returned": t.returned.astype(int).tolist()}
        report["eval_seed"] = int(ecfg.seed)
        return report


def make_reality(cfg: ISR2Config) -> RealityTarget:
    if cfg.reality.target == "sim":
        return SimReality(cfg)
    spec = cfg.reality.target
    if ":" not in spec:
        raise InputError(f"'{spec}' is not 'sim' or module:Class", field="reality.target")
    mod, cls = spec.split(":", 1)
    try:
        return getattr(importlib.import_module(mod), cls)(cfg)
    except (ImportError, AttributeError) as err:
        raise InputError(f"cannot load reality target {spec!r} ({err})", field="reality.target") from None


# ------------------------------------------------------------------ the steps of one iteration
def _load_learner(d: dict):
    from ttjax.learners import es

    return config.from_dict(es.ESConfig, d, file="isr2 config", prefix="learner.")


def _sim_seeds(cfg: ISR2Config) -> list[int]:
    """C.1: the seeds of a sim round (different seeds per player)."""
    return [cfg.seed * 1000 + s for s in range(cfg.budgets.seeds)]


def _with_init(states, init):
    """Every run of `states` (leading run axis) started from `init = (theta, obs_norm)`; None: as they are."""
    import jax
    import jax.numpy as jnp

    if init is None:
        return states
    theta, norm = init
    n = states.theta.shape[0]
    return states.replace(theta=jnp.broadcast_to(jnp.asarray(theta), states.theta.shape),
                          obs_norm=jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), norm))


def train_sim(cfg: ISR2Config, distribution: str, updates: int, out_dir: Path, init=None, label: str = "",
              env_over: dict | None = None):
    """C.1: train `budgets.seeds` seeds in sim on `distribution` (vmapped), optionally from
    `init = (theta, obs_norm)`; `env_over`: env-config keys over cfg.env (the identified
    ball_model / servo_model); returns (group, rally config, states, seeds)."""
    from ttjax.checkpoint import Checkpointer
    from ttjax.runs import RunDir, write_json
    from ttjax.trainers import rally

    rcfg = _rally_cfg(cfg, distribution, cfg.sim_learner, updates, env_over)
    group = rally.build_group(rcfg, distribution, rcfg.learner)
    seeds = _sim_seeds(cfg)
    states = _with_init(rally.init_states(group, seeds), init)
    ckpt = Checkpointer(out_dir)
    cfg_dict = rally.config_dict(rcfg)
    meta = {"config": cfg_dict, "seeds": seeds, "update": 0, "wall_s": 0.0}
    resumed = ckpt.latest() is not None
    if resumed:  # a rerun continues the round from its last checkpoint (same seeds, same keys)
        states, meta = ckpt.restore(states)
    run = RunDir(out_dir, resume=resumed)
    if resumed:
        run.truncate("update", int(meta["update"]))
    write_json(out_dir / "config.json", {**cfg_dict, "seeds": seeds})
    states, _ = rally.train_group(rcfg, group, seeds, run, ckpt, states, meta, label=label)
    run.learning_curve("update", ["return_mean"] + [f"return_mean_seed{s}" for s in seeds], title=label)
    run.close()
    ckpt.close()
    return group, rcfg, states, seeds


def train_sim_batch(cfg: ISR2Config, rounds: list[tuple[str, Path]], updates: int, ckpt_dir: Path, init=None,
                    label: str = "") -> list | None:
    """C.1 sim rounds on several distributions from the same `init`, as one compiled player batch
    (lanes distribution-major, `budgets.seeds` seeds each, the seeds and training keys train_sim gives
    each alone); `rounds`: (distribution, its sim folder, which gets its metrics). Checkpoints in
    `ckpt_dir`; a rerun resumes. Returns per round (rally config, states of its seeds, seeds), or None
    where the distributions cannot share one compile (then train each with train_sim)."""
    import jax

    from ttjax.checkpoint import Checkpointer
    from ttjax.runs import RunDir, write_json
    from ttjax.trainers import rally

    dists = [d for d, _ in rounds]
    rcfgs = [_rally_cfg(cfg, d, cfg.sim_learner, updates) for d in dists]
    # The batch's config: the rounds' own without a ball_distribution (each lane's boxes are an env parameter).
    base = dataclasses.replace(rcfgs[0], env={k: v for k, v in dict(rcfgs[0].env).items() if k != "ball_distribution"})
    seeds = _sim_seeds(cfg)
    n = len(seeds)
    group = rally.build_player_batch(base, dists, n, base.learner)
    if group is None:
        return None
    lanes = [s for _ in dists for s in seeds]
    states = _with_init(rally.init_states(group, lanes), init)
    ckpt = Checkpointer(ckpt_dir)
    meta = {"config": rally.config_dict(rcfgs[0]), "players": dists, "seeds": lanes, "update": 0, "wall_s": 0.0}
    resumed = ckpt.latest() is not None
    if resumed:
        states, meta = ckpt.restore(states)
    logs = []
    for i, ((d, sim_dir), rcfg) in enumerate(zip(rounds, rcfgs)):
        run = RunDir(sim_dir, resume=resumed)
        if resumed:
            run.truncate("update", int(meta["update"]))
        write_json(sim_dir / "config.json", {**rally.config_dict(rcfg), "seeds": seeds, "batched_with": dists})
        logs.append(rally.RunLog(run, range(i * n, (i + 1) * n), seeds))
    states, _ = rally.train_batch(base, group, lanes, logs, ckpt, states, meta, label=label)
    out = []
    for i, (log, rcfg) in enumerate(zip(logs, rcfgs)):
        log.run.learning_curve("update", ["return_mean"] + [f"return_mean_seed{s}" for s in seeds],
                               title=f"{label}: {dists[i]}")
        log.run.close()
        out.append((rcfg, jax.tree_util.tree_map(lambda x, i=i: x[i * n:(i + 1) * n], states), seeds))
    ckpt.close()
    return out


def select_seed(reality: RealityTarget, states, seeds, round_index: int, episodes: int,
                log=print) -> tuple[int, list]:
    """C.1: each seed's model plays `episodes` episodes on the reality target (with its own
    observation statistics, so one call per seed); the highest mean sparse reward wins."""
    import jax

    scores = []
    t0 = time.perf_counter()
    for i in range(len(seeds)):
        theta = states.theta[i]
        norm = jax.tree_util.tree_map(lambda x: x[i], states.obs_norm)
        batch = reality.episodes(theta[None], norm, episodes, round_index, seed=seeds[i])
        sparse = np.where(batch.faulted, -2.0, batch.sparse)
        scores.append(float(sparse.mean()))
        # (the first call on a cell compiles it: minutes on a GPU, with nothing else to show)
        log(f"[isr2] seed selection: seed {seeds[i]} ({i + 1} of {len(seeds)}), {episodes} episodes in the reality: "
            f"mean sparse reward {scores[-1]:.3f} [{time.perf_counter() - t0:.0f} s]")
    return int(np.argmax(scores)), scores


def fine_tune(cfg: ISR2Config, reality: RealityTarget, theta, obs_norm, updates: int, round_index: int,
              out_dir: Path, rcfg, record: int = 0, first_id: int = 0) -> tuple[Any, Any, Any]:
    """BGS with the real-fine-tuning preset (Table 3) against the reality target.

    Returns (theta, obs_norm, throws seen). ask/tell are the learner's pure functions; each
    update's episodes are one call to the target, as on a real cell. `record` > 0: the first
    `record` episodes of the round come back with the recorders' arrays; the target writes them
    into out_dir/recordings (ball.csv, joints.csv; episode ids from `first_id`) and
    out_dir/recordings.json says what is there (episodes 0 where the target records nothing).
    """
    import jax
    import jax.numpy as jnp

    from ttjax import human_models as hm
    from ttjax.learners import es
    from ttjax.policies import merge_moments
    from ttjax.runs import RunDir

    from ttjax.checkpoint import Checkpointer
    from ttjax.runs import write_json

    es_cfg = _load_learner(cfg.real_learner).resolved()
    strategy = es.Strategy(es_cfg)
    state = strategy.init(jax.random.PRNGKey(0), theta, int(obs_norm.mean.shape[-1])).replace(obs_norm=obs_norm)
    seen, recs = [], []
    asked = int(record)
    rec_seed = cfg.seed * 7 + round_index
    writer = getattr(reality, "write_recordings", None)

    def write_recordings(why: str | None = None) -> None:
        info = {"episodes": 0, "why": why or "the reality target handed back no recordings"}
        if recs and writer is not None:
            info = writer(recs, out_dir / "recordings", seed=rec_seed, first_id=first_id)
        write_json(out_dir / "recordings.json", {"round": round_index, "asked": asked, **info})

    # Resumable per update (a GPU call is minutes): progress/ holds the learner's state after each update
    # once the round's recordings are written (before that, a rerun starts the round again).
    prog = Checkpointer(out_dir / "progress", max_to_keep=2)
    start = 0
    if prog.latest() is not None:
        state, meta = prog.restore(state)
        start = int(meta["update"])
        if (out_dir / "progress" / "throws.npz").is_file():
            seen = [_load_throws(out_dir / "progress" / "throws.npz")]
        record = 0
    run = RunDir(out_dir, resume=start > 0)
    if start:
        run.truncate("update", start)
    n = es_cfg.n_directions
    key = jax.random.PRNGKey(cfg.seed * 7 + round_index)
    t0 = time.perf_counter()
    for u in range(start, updates):
        state, pert = strategy.ask(state, jax.random.fold_in(key, u))
        thetas = jnp.concatenate([state.theta + pert, state.theta - pert])
        left = record - sum(len(r.hit) for r in recs)
        if left > 0:
            batch = reality.episodes(thetas, state.obs_norm, es_cfg.n_repeats, round_index, seed=u, record=left)
            if batch.recordings is not None:
                recs.append(batch.recordings)
            else:
                record = 0            # this target records nothing
        else:
            batch = reality.episodes(thetas, state.obs_norm, es_cfg.n_repeats, round_index, seed=u)
        mean = batch.reward.mean(axis=1)
        faulted = batch.faulted.any(axis=1)
        valid = ~(faulted[:n] | faulted[n:])
        new, info = strategy.tell_info(state, jnp.asarray(mean[:n]), jnp.asarray(mean[n:]), jnp.asarray(valid))
        if es_cfg.obs_norm:
            new = new.replace(obs_norm=merge_moments(state.obs_norm, batch.obs_moments))
        state = new
        seen.append(batch.throws)
        run.log({"update": u + 1, "return_mean": float(mean.mean()), "sparse_mean": float(batch.sparse.mean()),
                 "fault_frac": float(faulted.mean()), "elites_used": float(info.n_used),
                 "throws_seen": int(sum(len(t) for t in seen)), "wall_s": time.perf_counter() - t0})
        if asked and record and sum(len(r.hit) for r in recs) >= record:
            write_recordings()          # the quota is full: the files now, the arrays freed
            recs, record = [], 0
        if not record:
            _save_throws(out_dir / "progress" / "throws.npz", hm.merge(*seen))
            prog.save(u + 1, state, {"update": u + 1})
    run.close()
    prog.close()
    # A rally run folder, so `ttjax eval` and `ttjax export` read the fine-tuned policy.
    save_policy(out_dir, rcfg, state.theta, state.obs_norm, updates)
    throws = hm.merge(*seen) if seen else None
    if asked and not (out_dir / "recordings.json").is_file():
        write_recordings("fewer episodes than asked" if recs else None)
    return state.theta, state.obs_norm, throws


def save_policy(out_dir: Path, rcfg, theta, obs_norm, update: int) -> Path:
    """A rally run folder (config.json + checkpoint) holding one policy."""
    from ttjax.trainers import rally

    return rally.save_policy(out_dir, rcfg, theta, obs_norm, update)


# ------------------------------------------------------------------ identification
def _concat_csv(parts: list[Path], out: Path, keep_per_part=None) -> int:
    """The CSVs `parts` (one header each, the same header) as one file; returns the data rows.
    `keep_per_part`: only the first that many ids (column 0: traj_id / episode) of each part; one
    number for all, or one per part (None: all of that part)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    header, rows = None, 0
    caps = list(keep_per_part) if isinstance(keep_per_part, (list, tuple)) else [keep_per_part] * len(parts)
    with open(out, "w") as fh:
        for p, keep_this in zip(parts, caps):
            ids: set = set()
            with open(p) as src:
                head = src.readline()
                if header is None:
                    header = head
                    fh.write(head)
                elif head != header:
                    raise InputError(f"header differs from {parts[0]}'s", file=str(p))
                for line in src:
                    if keep_this is not None:
                        key = line.split(",", 1)[0]
                        if key not in ids:
                            if len(ids) >= keep_this:
                                continue
                            ids.add(key)
                    fh.write(line)
                    rows += 1
    return rows


def excitations_so_far(out: Path, iteration: int) -> list[Path]:
    """The robot identification runs' joint logs (record_excitation) of iterations 1..iteration."""
    paths = [out / f"iter{i}" / "finetune" / "excitation" / "joints.csv" for i in range(1, iteration + 1)]
    return [p for p in paths if p.is_file()]


def record_excitation(cfg: "ISR2Config", reality, out: Path, iteration: int, log=print) -> dict | None:
    """Iteration `iteration`'s (1-based) robot identification run on the reality, where the config asks
    for one and the reality has one; cached (its joints.csv is written whole)."""
    opts = cfg.identification.excitation
    if not opts or not hasattr(reality, "record_excitation"):
        return None
    d = out / f"iter{iteration}" / "finetune" / "excitation"
    if (d / "joints.csv").is_file():
        return {"joints_csv": str(d / "joints.csv"), "cached": True}
    log(f"[isr2] iteration {iteration}: the robot's identification run on the reality ({opts})")
    return reality.record_excitation(d, seed=1000 * cfg.seed + iteration, first_id=100_000 * iteration + 50_000,
                                     **opts)


def recordings_so_far(out: Path, iteration: int) -> list[Path]:
    """The recordings folders (ball.csv + joints.csv) of iterations 1..iteration's fine-tuning rounds."""
    dirs = [out / f"iter{i}" / "finetune" / "recordings" for i in range(1, iteration + 1)]
    return [d for d in dirs if (d / "ball.csv").is_file() and (d / "joints.csv").is_file()]


def fitted_spins(sysid_dir: Path) -> np.ndarray | None:
    """(N, 3) spins (rad/s, world) at the first detection of the fitted throws coming to the robot,
    from fit.npz of a `ttjax sysid` report whose final effects free a spin per trajectory; None else."""
    from ttjax.sysid import effects as E

    f = np.load(sysid_dir / "fit.npz")
    if "magnus_spin" not in [str(e) for e in f["final_effects"]]:
        return None
    local = np.asarray(f["final_local"], np.float64)
    spin = local[:, E.LOCAL_INDEX["spin0_radps"]]
    vel = local[:, E.LOCAL_INDEX["vel0_mps"]]
    keep = (vel[:, 1] < 0) & np.all(np.isfinite(spin), axis=1)
    return spin[keep]


def spin_distribution_doc(spins: np.ndarray, source: str) -> dict:
    """The spin_tables.yaml form (per-component quantiles at its levels + the normal scores'
    correlation) of measured spins (N, 3): what ttjax.samplers draws a player-model file's spin from."""
    from scipy.stats import norm as normal

    from ttjax import samplers

    levels = np.asarray(samplers.load_spin_tables()["levels"], np.float64)
    q = np.quantile(spins, levels, axis=0)
    ranks = (np.argsort(np.argsort(spins, axis=0), axis=0) + 0.5) / len(spins)
    corr = np.corrcoef(normal.ppf(ranks), rowvar=False) if len(spins) > 3 else np.eye(3)
    corr = np.where(np.isfinite(corr), corr, np.eye(3))
    w, v = np.linalg.eigh(0.5 * (corr + corr.T))          # nearest positive-definite, unit diagonal
    corr = v @ np.diag(np.maximum(w, 1e-3)) @ v.T
    d = np.sqrt(np.diag(corr))
    corr = corr / np.outer(d, d)
    return {"n_states": int(len(spins)), "source": source,
            "mean_radps": np.round(spins.mean(0), 2).tolist(), "std_radps": np.round(spins.std(0), 2).tolist(),
            "quantiles_radps": {c: np.round(q[:, i], 3).tolist() for i, c in enumerate("xyz")},
            "normal_score_correlation": np.round(corr, 4).tolist()}


def identify(cfg: ISR2Config, out: Path, iteration: int, previous: dict | None, log=print) -> dict:
    """The identification step of iteration `iteration` (1-based): both fits on every round's
    recordings so far (each round capped at identification.max_throws episodes when recorded);
    writes iter<i>/identification/{data,sysid,sysid_robot,identification.json}. Returns its summary,
    {"skipped": why} where there is nothing to fit."""
    from ttjax.runs import write_json
    from ttjax.sysid.pipeline import identify as sysid_identify
    from ttjax.sysid_robot.entry import identify_file

    d = out / f"iter{iteration}" / "identification"
    if (d / "identification.json").is_file():
        import json

        return json.loads((d / "identification.json").read_text())
    dirs = recordings_so_far(out, iteration)
    if not dirs:
        res = {"skipped": "no recordings: the reality target hands none back (e.g. target: sim)"}
        write_json(d / "identification.json", res)
        return res
    t0 = time.perf_counter()
    idc = cfg.identification
    # At most fit_max_throws episodes in a fit, the same share of every round so far (a fit's time grows
    # with its trajectories; a GPU call is 9 minutes).
    share = None if not idc.fit_max_throws else max(1, idc.fit_max_throws // len(dirs))
    ball_rows = _concat_csv([p / "ball.csv" for p in dirs], d / "data" / "ball.csv", share)
    excite = excitations_so_far(out, iteration)
    joint_rows = _concat_csv([p / "joints.csv" for p in dirs] + excite, d / "data" / "joints.csv",
                             [share] * len(dirs) + [None] * len(excite))
    log(f"[isr2] iteration {iteration}: ttjax sysid on {len(dirs)} rounds' ball tracks ({ball_rows} detections)")
    ball = sysid_identify(d / "data" / "ball.csv", d / "sysid", log=log, **idc.sysid)
    t_ball = time.perf_counter() - t0
    log(f"[isr2] iteration {iteration}: ttjax sysid-robot on {joint_rows} joint ticks "
        f"({len(excite)} identification runs among them)")
    prev_servo = (previous or {}).get("servo_model")
    if prev_servo and (Path(prev_servo).parent / "servo_model_per_joint.json").is_file():
        # A coupled fit's servo_model.json is format 2; the previous fit is scored as its per-joint surrogate.
        prev_servo = str(Path(prev_servo).parent / "servo_model_per_joint.json")
    robot = identify_file(d / "data" / "joints.csv", d / "sysid_robot", previous=prev_servo, progress=log,
                          **idc.sysid_robot)
    t_robot = time.perf_counter() - t0 - t_ball
    ball_model = d / "sysid" / "ball_model.json"
    racket_res = None
    if idc.racket:
        from ttjax.sysid import racket

        log(f"[isr2] iteration {iteration}: ttjax sysid-racket on the rounds' racket hits")
        t_r = time.perf_counter()
        rk = racket.identify(d / "data" / "ball.csv", d / "data" / "joints.csv", d / "racket",
                             ball_model=str(ball_model), log=log)
        e = rk["paddle_restitution"]
        racket_res = {k: e.get(k) for k in ("identified", "value", "prior", "ci95", "hits", "used", "refused",
                                            "holdout_departure_rmse_mps", "why")}
        racket_res["wall_s"] = time.perf_counter() - t_r
        ball_model = d / "racket" / "ball_model.json"

    def mm(x):
        return None if x is None else float(x) * 1e3

    b, f = ball["baseline"], ball["final"]
    per = robot["per_joint"]
    q_def = {n: per[n]["holdout_rmse"]["default"]["q"] for n in per}
    q_fin = {n: per[n]["holdout_rmse"]["final"]["q"] for n in per}
    res = {
        "rounds": [str(p) for p in dirs], "per_round_cap": share, "ball_detections": ball_rows, "joint_ticks": joint_rows,
        "identification_runs": [str(p) for p in excite],
        "ball_model": str(ball_model.resolve()),
        "servo_model": str((d / "sysid_robot" / "servo_model.json").resolve()),
        "sysid": {"trajectories": ball.get("n_trajectories"),
                  "before": {"effects": list(b["terms"]["effects"]), "holdout_mm": mm(b["holdout_rmse_m"]),
                             "forecast_mm": mm(b["forecast_rmse_m"])},
                  "after": {"effects": list(f["terms"]["effects"]), "holdout_mm": mm(f["holdout_rmse_m"]),
                            "forecast_mm": mm(f["forecast_rmse_m"])},
                  "noise_floor_mm": mm(ball["noise_floor_m"]), "unexplained": ball["unexplained"],
                  "forecast_cut": 1.0 - f["forecast_rmse_m"] / b["forecast_rmse_m"] if b["forecast_rmse_m"] else None,
                  "warm_start": "none: ttjax sysid's search always starts from the training default (the ISR "
                                "preset); each iteration refits on the recordings so far",
                  "wall_s": t_ball},
        "robot": {"terms": robot["summary"]["terms"],
                  "before_q_rmse": q_def, "after_q_rmse": q_fin,
                  "before_q_rmse_median": float(np.median(list(q_def.values()))),
                  "after_q_rmse_median": float(np.median(list(q_fin.values()))),
                  "final_over_default_q_median": robot["summary"]["final_over_default_q_median"],
                  "final_over_default_q_max": robot["summary"]["final_over_default_q_max"],
                  "warm_start": "none: ttjax sysid-robot starts from its own grid; the previous iteration's "
                                "fit is scored on these windows (previous_fit_q_rmse)",
                  "wall_s": t_robot},
    }
    loaded = {n: per[n]["loaded_model"] for n in per if "loaded_model" in per[n]}
    if loaded:
        # What servo_model.json holds and the next sim round steps (the coupled model where fitted).
        res["robot"]["loaded_model"] = {"format": robot["summary"].get("loaded_model", {}).get("format"),
                                        "per_joint": loaded}
    if "previous_fit" in robot:
        pq = robot["previous_fit"]["rmse"]["q"]
        res["robot"]["previous_fit_q_rmse"] = pq
        res["robot"]["previous_fit_q_rmse_median"] = float(np.median(list(pq.values())))
    if racket_res is not None:
        res["racket"] = racket_res
    if idc.spin:
        spins = fitted_spins(d / "sysid")
        res["spin"] = None if spins is None or len(spins) < 8 else spin_distribution_doc(
            spins, f"ttjax sysid fit of iteration {iteration}'s recordings (spin0 of {len(spins)} incoming throws)")
    res["wall_s"] = time.perf_counter() - t0
    write_json(d / "identification.json", res)
    return res


def next_env(ident: dict | None) -> dict:
    """The env-config keys the next sim round trains with after an identification (none if skipped)."""
    if not ident or "skipped" in ident:
        return {}
    return {"ball_model": ident["ball_model"], "servo_model": ident["servo_model"]}


# ------------------------------------------------------------------ paired comparison
def paired_difference(a, b, z: float = 1.96) -> dict:
    """Difference of two success rates measured on the same trials (a[i], b[i] in {0, 1}: the same
    throw and seed for both): p_a - p_b with Newcombe's (1998, method 10) score interval for paired
    proportions, built from the Wilson intervals of each rate and the phi correlation of the pairs."""
    a = np.asarray(a, bool)
    b = np.asarray(b, bool)
    if a.shape != b.shape or a.ndim != 1:
        raise InputError(f"paired outcomes need two equal 1-d arrays, got {a.shape} and {b.shape}")
    n = len(a)
    if n == 0:
        raise InputError("paired outcomes: no trials")
    from ttjax.eval import wilson_interval

    n11, n10 = int(np.sum(a & b)), int(np.sum(a & ~b))
    n01, n00 = int(np.sum(~a & b)), int(np.sum(~a & ~b))
    pa, pb = (n11 + n10) / n, (n11 + n01) / n
    la, ua = wilson_interval(n11 + n10, n, z)
    lb, ub = wilson_interval(n11 + n01, n, z)
    den = (n11 + n10) * (n01 + n00) * (n11 + n01) * (n10 + n00)
    if den == 0:
        phi = 0.0
    else:
        num = n11 * n00 - n10 * n01
        phi = (max(num - n / 2, 0.0) if num > 0 else num) / np.sqrt(den)   # continuity-corrected
    d = pa - pb
    lo = d - np.sqrt(max((pa - la) ** 2 - 2 * phi * (pa - la) * (ub - pb) + (ub - pb) ** 2, 0.0))
    hi = d + np.sqrt(max((ua - pa) ** 2 - 2 * phi * (ua - pa) * (pb - lb) + (pb - lb) ** 2, 0.0))
    return {"n": n, "rate_a": pa, "rate_b": pb, "difference": d, "ci95": [max(lo, -1.0), min(hi, 1.0)],
            "discordant": {"a_only": n10, "b_only": n01}, "excludes_zero": bool(lo > 0 or hi < 0)}


def compare_variants(reports: dict, reference: str) -> dict:
    """`reference`'s return rate minus each other variant's, paired on the turns both played (the
    common prefix of their turn sequences: turn i had the same throw key in every evaluation)."""
    out = {}
    ref = reports[reference]["turns"]["returned"]
    for name, rep in reports.items():
        if name == reference:
            continue
        other = rep["turns"]["returned"]
        n = min(len(ref), len(other))
        out[f"{reference} - {name}"] = paired_difference(ref[:n], other[:n])
    return out


# ------------------------------------------------------------------ the whole procedure
def _pick(states, i):
    import jax

    return states.theta[i], jax.tree_util.tree_map(lambda x: x[i], states.obs_norm)


def _cached(path: Path, make):
    """JSON at `path` if a finished stage wrote it, else make() written there (a rerun skips the stage)."""
    import json

    from ttjax.runs import write_json

    if path.is_file():
        return json.loads(path.read_text())
    value = make()
    write_json(path, value)
    return value


def _save_throws(path: Path, throws) -> None:
    if throws is None:
        return
    np.savez(path, start_pos_m=throws.start_pos_m, start_vel_mps=throws.start_vel_mps, land_pos_m=throws.land_pos_m,
             round_index=throws.round_index, source=np.array(throws.source))


def _load_throws(path: Path):
    from ttjax import human_models as hm

    if not path.is_file():
        return None
    f = np.load(path)
    return hm.Throws(f["start_pos_m"], f["start_vel_mps"], f["land_pos_m"], f["round_index"], str(f["source"]))


def write_player_model_with_spin(path: Path, player: str, rounds, provenance, spin: dict | None) -> Path:
    """The player model (ttjax.human_models) plus, where the fits measured it, the throws' spin
    (`spin_distribution:` in spin_tables.yaml form, which the rally env's `throw_spin: player` draws
    from for a player-model file)."""
    from ttjax import human_models as hm

    p = hm.write_player_model(path, player, rounds, provenance)
    if spin:
        import yaml

        from ttjax.runs import atomic_write_text

        text = Path(p).read_text()
        atomic_write_text(p, text + yaml.safe_dump({"spin_distribution": spin}, sort_keys=False,
                                                   default_flow_style=None, width=200))
    return Path(p)


def _iteration(cfg: ISR2Config, reality, out: Path, d: Path, it: int, rounds: list, init, env_over: dict,
               spin: dict | None, identification: bool, log, label: str) -> tuple[dict, tuple, list, dict | None]:
    """One i-S2R iteration in folder `d` (0-based `it`): sim round on D_it (with `env_over`), seed
    selection, fine-tuning on the reality (recorded when `identification`), the human model's update,
    and (with `identification`) both fits. Every stage writes its result; a rerun skips finished ones.
    Returns (entry, fine-tuned (theta, obs_norm), human-model rounds, identification summary)."""
    from ttjax import eval as ev
    from ttjax import human_models as hm
    from ttjax.runs import write_json

    b = cfg.budgets
    d.mkdir(parents=True, exist_ok=True)
    model_path = write_player_model_with_spin(d / "player_model.yaml", cfg.player, rounds,
                                              [f"D_{it} = D_0 + ... + dD_{it} (seed 000 C.3, Fig. 13)"], spin)
    dist = f"file:{model_path.resolve()}"
    updates = b.sim_updates_first if it == 0 else b.sim_updates_adapt
    sel_path = d / "selection.json"
    if sel_path.is_file() and (d / "sim_selected" / "config.json").is_file():
        import json

        sel = json.loads(sel_path.read_text())
        rcfg, theta, norm, _ = ev.load_run(d / "sim_selected")
    else:
        log(f"[isr2] {label} {it + 1}: sim training on D_{it} ({updates} updates x {b.seeds} seeds"
            f"{'; fitted ' + ', '.join(sorted(env_over)) if env_over else ''})")
        group, rcfg, states, seeds = train_sim(cfg, dist, updates, d / "sim", init, label=f"{label} sim {it + 1}",
                                               env_over=env_over)
        best, scores = select_seed(reality, states, seeds, it, b.select_episodes, log=log)
        theta, norm = _pick(states, best)
        save_policy(d / "sim_selected", rcfg, theta, norm, updates)
        sel = {"seeds": seeds, "selection_scores": scores, "selected_seed": seeds[best], "env_over": env_over}
        write_json(sel_path, sel)
    sim_eval = _cached(d / "eval_sim.json", lambda: _strip(reality.evaluate(theta, norm, it, 0, cfg.evaluation,
                                                                            d / "eval_sim_heatmaps.png")))
    ft_dir = d / "finetune"
    if (ft_dir / "done.json").is_file():
        _, theta, norm, _ = ev.load_run(ft_dir)
        seen = _load_throws(ft_dir / "throws_seen.npz")
    else:
        log(f"[isr2] {label} {it + 1}: fine-tuning on the reality ({b.finetune_updates[it]} updates)")
        record = cfg.identification.max_throws if identification else 0
        theta, norm, seen = fine_tune(cfg, reality, theta, norm, b.finetune_updates[it], it, ft_dir, rcfg,
                                      record=record, first_id=100_000 * (it + 1))
        _save_throws(ft_dir / "throws_seen.npz", seen)
        write_json(ft_dir / "done.json", {"updates": b.finetune_updates[it]})
    ft_eval = _cached(d / "eval_finetuned.json", lambda: _strip(reality.evaluate(theta, norm, it, 1, cfg.evaluation,
                                                                                 d / "eval_finetuned_heatmaps.png")))
    rounds = list(rounds)
    n_seen = 0 if seen is None else int(seen.lands_on_robot_half.sum())
    ident = None
    if identification:
        record_excitation(cfg, reality, out, it + 1, log)
        ident = identify(cfg, out, it + 1, None if it == 0 else _previous_identification(out, it), log)
    spin_next = (ident or {}).get("spin") if cfg.identification.spin else None
    if seen is not None and n_seen >= cfg.min_throws:
        rounds.append(hm.estimate(seen, cfg.coverage))
        write_player_model_with_spin(d / "player_model_next.yaml", cfg.player, rounds,
                                     [f"D_{it + 1}: D_{it} + dD_{it + 1} from {n_seen} balls seen on the reality"],
                                     spin_next)
    entry = {"iteration": it + 1, "sim_updates": updates, **sel, "finetune_updates": b.finetune_updates[it],
             "throws_seen": n_seen, "human_model_rounds": len(rounds), "player_model": str(model_path),
             "eval_sim": sim_eval, "eval_finetuned": ft_eval,
             "reality_player": getattr(reality, "player", lambda i: "")(it)}
    if (ft_dir / "recordings.json").is_file():
        import json

        entry["recordings"] = json.loads((ft_dir / "recordings.json").read_text())
    if identification:
        entry["identification"] = ident
        entry["env_next"] = next_env(ident)
        entry["spin_next"] = bool(spin_next)
    write_json(d / "iteration.json", entry)  # written last: marks the iteration finished
    return entry, (theta, norm), rounds, spin_next


def _previous_identification(out: Path, it: int) -> dict | None:
    """Identification summary of iteration `it` (1-based) if it has one."""
    import json

    p = out / f"iter{it}" / "identification" / "identification.json"
    return json.loads(p.read_text()) if p.is_file() else None


def _finished(d: Path):
    """(entry, (theta, obs_norm)) of a finished iteration folder, else None."""
    import json

    from ttjax import eval as ev

    if not (d / "iteration.json").is_file() or not (d / "finetune" / "config.json").is_file():
        return None
    entry = json.loads((d / "iteration.json").read_text())
    _, theta, norm, _ = ev.load_run(d / "finetune")
    return entry, (theta, norm)


def _chain(cfg: ISR2Config, reality, out: Path, start: int, rounds: list, init, env_over: dict, spin,
           identification: bool, log, label: str, entries: list) -> tuple:
    """Iterations start..iterations-1 under `out` (iter<i>/); appends their entries; returns the
    last fine-tuned (theta, obs_norm) and the human-model rounds."""
    from ttjax import human_models as hm

    for it in range(start, cfg.budgets.iterations):
        d = out / f"iter{it + 1}"
        done = _finished(d)
        if done is not None:
            entry, init = done
            log(f"[isr2] {label} {it + 1}: already done, loaded from {d}")
            if (d / "player_model_next.yaml").is_file():
                rounds = list(hm.read_player_model(d / "player_model_next.yaml").values())
            env_over = entry.get("env_next", env_over) if identification else env_over
            spin = _spin_of(d / "player_model_next.yaml") if identification and cfg.identification.spin else spin
        else:
            entry, init, rounds, spin_next = _iteration(cfg, reality, out, d, it, rounds, init, env_over, spin,
                                                        identification, log, label)
            if identification:
                env_over = entry.get("env_next") or env_over
                spin = spin_next or spin
        entries.append(entry)
    return init, rounds


def _spin_of(path: Path) -> dict | None:
    import yaml

    if not path.is_file():
        return None
    return (yaml.safe_load(path.read_text()) or {}).get("spin_distribution")


def first_rounds_batched(cfg: ISR2Config, reality, out: Path, rounds0: list, warm, log=print) -> list[str]:
    """The first sim rounds that start from the same policy, as one player batch (train_sim_batch):
    i-S2R's on D_0 (iter1/), S2R's on s2r_distribution (s2r/) and S2R-Oracle's (s2r_oracle/), those of
    them the config runs and that are not done yet (at least two). Each is then seed-selected and
    written where the run's own stages look for it (sim_selected/, selection.json), so they skip
    their training. The batch's members are fixed when it starts (first_rounds/rounds.json): a rerun
    resumes that batch, whichever of its selections were written. Returns the folders trained
    together ([] where nothing was batched)."""
    import json

    from ttjax.runs import write_json

    b = cfg.budgets
    last = b.iterations - 1
    d1 = out / "iter1"
    options = {}    # folder name -> (distribution, sim folder, selection round, where the selection goes)
    d1.mkdir(parents=True, exist_ok=True)
    model_path = write_player_model_with_spin(d1 / "player_model.yaml", cfg.player, rounds0,
                                              ["D_0 = D_0 + ... + dD_0 (seed 000 C.3, Fig. 13)"], None)
    options["iter1"] = (f"file:{model_path.resolve()}", d1 / "sim", 0, d1)
    if {"s2r", "s2r_ft"} & set(cfg.baselines) and cfg.s2r_distribution:
        options["s2r"] = (cfg.s2r_distribution, out / "s2r" / "sim", last, out / "s2r")
    if "s2r_oracle" in cfg.baselines:
        options["s2r_oracle"] = (cfg.oracle_distribution, out / "s2r_oracle" / "sim", last, out / "s2r_oracle")

    def selected(name):
        where = options[name][3]
        return (where / "sim_selected" / "config.json").is_file() and (where / "selection.json").is_file()

    manifest = out / "first_rounds" / "rounds.json"
    if manifest.is_file():
        names = [n for n in json.loads(manifest.read_text())["rounds"] if n in options]
    else:
        names = [n for n in options if not selected(n)]
        if len(names) < 2:
            return []
        write_json(manifest, {"rounds": names, "updates": b.sim_updates_first, "seeds": b.seeds})
    if all(selected(n) for n in names):
        _drop_batch_checkpoints(out / "first_rounds", log)
        return names
    log(f"[isr2] first sim rounds batched: {', '.join(names)} ({b.sim_updates_first} updates x {b.seeds} seeds each)")
    trained = train_sim_batch(cfg, [options[n][:2] for n in names], b.sim_updates_first, out / "first_rounds", warm,
                              label="first sim rounds")
    if trained is None:
        log("[isr2] first sim rounds: their distributions cannot share one compile; one after the other")
        manifest.unlink()
        return []
    for name, (rcfg, states, seeds) in zip(names, trained):
        if selected(name):
            continue
        _, _, round_index, where = options[name]
        best, scores = select_seed(reality, states, seeds, round_index, b.select_episodes, log=log)
        save_policy(where / "sim_selected", rcfg, *_pick(states, best), b.sim_updates_first)
        sel = {"seeds": seeds, "selection_scores": scores, "selected_seed": seeds[best], "batched_with": names}
        write_json(where / "selection.json", {**sel, "env_over": {}} if name == "iter1" else sel)
    _drop_batch_checkpoints(out / "first_rounds", log)
    return names


def _drop_batch_checkpoints(d: Path, log=print) -> None:
    """The batch's training checkpoints once every member's selection is written (sim_selected/ holds each
    chosen policy; nothing trains the batch on): 9 lanes of policy state, ~6.5 MB per step, that a run folder
    carried between lent GPUs would otherwise take along."""
    import shutil

    if (d / "checkpoints").is_dir():
        shutil.rmtree(d / "checkpoints")
        log(f"[isr2] first sim rounds selected: their batch's checkpoints removed ({d / 'checkpoints'})")


def run(cfg: ISR2Config, out_dir, log=print) -> dict:
    """i-S2R for `cfg.player` (with identification where enabled) plus the variants of
    cfg.baselines; writes everything under `out_dir`; a rerun on the folder resumes."""
    from ttjax import eval as ev
    from ttjax import human_models as hm
    from ttjax.runs import atomic_write_text, write_json

    out = Path(out_dir)
    if cfg.init_from:  # checked before anything is written
        from ttjax.trainers import rally

        rally.check_run_folder(cfg.init_from)
    # D_0: the player's initial ball distribution (seed 000 C.3 M_0) as round 0 of its model;
    # found (or refused) before anything is written.
    if cfg.initial_model:
        rounds0 = [next(iter(hm.read_player_model(cfg.initial_model).values()))]
    else:
        rounds0 = [hm.seed_tables()[f"{cfg.player}_M0"]] if f"{cfg.player}_M0" in hm.seed_tables() else None
        if rounds0 is None:
            known = sorted(k[:-3] for k in hm.seed_tables() if k.endswith("_M0"))
            raise InputError(f"no {cfg.player!r}_M0 in the ball tables (players: {', '.join(known)}); give "
                             "initial_model", field="player")
    reality = make_reality(cfg)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "isr2_config.json", config.to_dict(cfg))
    b = cfg.budgets
    ident_on = cfg.identification.enabled
    main = "isr2_id" if ident_on else "isr2"
    t_start = time.perf_counter()
    results = {"player": cfg.player, "reality": reality.name, "iterations": [], "baselines": {},
               "init_from": cfg.init_from or None, "identification": ident_on, "main_variant": main}
    warm = None
    if cfg.init_from:
        _, th0, nm0, _ = ev.load_run(cfg.init_from)
        warm = (th0, nm0)
    label = "i-S2R+id" if ident_on else "i-S2R"
    results["speed"] = config.to_dict(cfg.speed)
    if cfg.speed.batch_first_rounds:
        results["speed"]["first_rounds_batched"] = first_rounds_batched(cfg, reality, out, rounds0, warm, log)
    final_main, _ = _chain(cfg, reality, out, 0, rounds0, warm, {}, None, ident_on, log, label, results["iterations"])
    finals = {main: final_main}
    last = b.iterations - 1

    # i-S2R without identification (the seed's loop) where identification is on: it shares iteration 1
    # (identification only acts after it) and branches from iteration 2 on, in isr2_noid/.
    if ident_on and "isr2" in cfg.baselines:
        entries = [results["iterations"][0]]
        rounds1 = list(hm.read_player_model(out / "iter1" / "player_model_next.yaml").values()) \
            if (out / "iter1" / "player_model_next.yaml").is_file() else rounds0
        init1 = _finished(out / "iter1")[1]
        if b.iterations > 1:
            finals["isr2"], _ = _chain(cfg, reality, out / "isr2_noid", 1, rounds1, init1, {}, None, False, log,
                                       "i-S2R", entries)
        else:
            finals["isr2"] = init1
        results["baselines"]["isr2"] = {"iterations": entries[1:], "final": entries[-1]["eval_finetuned"]}

    total_ft = int(sum(b.finetune_updates[:b.iterations]))
    bdir = out / "baselines"
    wants_s2r = {"s2r", "s2r_ft"} & set(cfg.baselines)
    if wants_s2r:
        if cfg.s2r_distribution:
            sdir = out / "s2r" / "sim_selected"
            if not (sdir / "config.json").is_file():
                log(f"[isr2] S2R: sim training on {cfg.s2r_distribution} ({b.sim_updates_first} updates)")
                group, rcfg, states, seeds = train_sim(cfg, cfg.s2r_distribution, b.sim_updates_first,
                                                       out / "s2r" / "sim", warm, label="S2R sim")
                best, scores = select_seed(reality, states, seeds, last, b.select_episodes, log=log)
                save_policy(sdir, rcfg, *_pick(states, best), b.sim_updates_first)
                write_json(out / "s2r" / "selection.json", {"seeds": seeds, "selection_scores": scores,
                                                            "selected_seed": seeds[best]})
        else:
            sdir = out / "iter1" / "sim_selected"
        rcfg_s2r, th_s2r, nm_s2r, _ = ev.load_run(sdir)
        finals["s2r"] = (th_s2r, nm_s2r)
    if "s2r" in cfg.baselines:
        results["baselines"]["s2r"] = _cached(bdir / "s2r.json", lambda: _strip(
            reality.evaluate(th_s2r, nm_s2r, last, cfg.compare_seed, cfg.evaluation)))
    if "s2r_ft" in cfg.baselines:
        fdir = out / "s2r_ft" / "final"
        if not (fdir / "config.json").is_file():
            log(f"[isr2] S2R+FT: fine-tuning the S2R model for {total_ft} updates")
            th, nm = th_s2r, nm_s2r
            # S2R+FT sees the same humans in the same order, without going back to sim.
            for it in range(b.iterations):
                th, nm, _ = fine_tune(cfg, reality, th, nm, b.finetune_updates[it], it, out / "s2r_ft" / f"ft{it + 1}",
                                      rcfg_s2r)
            save_policy(fdir, rcfg_s2r, th, nm, total_ft)
        _, th, nm, _ = ev.load_run(fdir)
        finals["s2r_ft"] = (th, nm)
        results["baselines"]["s2r_ft"] = _cached(bdir / "s2r_ft.json", lambda: _strip(reality.evaluate(
            th, nm, last, cfg.compare_seed, cfg.evaluation, out / "s2r_ft" / "eval_heatmaps.png")))
    if "s2r_oracle" in cfg.baselines:
        odir = out / "s2r_oracle"
        if not (odir / "sim_selected" / "config.json").is_file():
            log(f"[isr2] S2R-Oracle: sim training on {cfg.oracle_distribution}")
            group, rcfg, states, seeds = train_sim(cfg, cfg.oracle_distribution, b.sim_updates_first, odir / "sim",
                                                   warm, label="S2R-Oracle sim")
            best, scores = select_seed(reality, states, seeds, last, b.select_episodes, log=log)
            save_policy(odir / "sim_selected", rcfg, *_pick(states, best), b.sim_updates_first)
        rcfg_o, th_o, nm_o, _ = ev.load_run(odir / "sim_selected")
        finals["s2r_oracle"] = (th_o, nm_o)
        results["baselines"]["s2r_oracle"] = _cached(bdir / "s2r_oracle.json", lambda: _strip(
            reality.evaluate(th_o, nm_o, last, cfg.compare_seed, cfg.evaluation)))
        ft_updates = max(1, int(round(b.oracle_finetune_fraction * total_ft)))
        if not (odir / "final" / "config.json").is_file():
            th, nm, _ = fine_tune(cfg, reality, th_o, nm_o, ft_updates, last, odir / "finetune", rcfg_o)
            save_policy(odir / "final", rcfg_o, th, nm, ft_updates)
        _, th, nm, _ = ev.load_run(odir / "final")
        finals["s2r_oracle_ft"] = (th, nm)
        results["baselines"]["s2r_oracle_ft"] = _cached(bdir / "s2r_oracle_ft.json", lambda: _strip(
            reality.evaluate(th, nm, last, cfg.compare_seed, cfg.evaluation, odir / "eval_heatmaps.png")))

    # The final comparison: every variant's final policy on the same throws and seeds (compare_seed; the
    # baselines' evaluations above are these already).
    reports = {}
    for name, (th, nm) in finals.items():
        if name in results["baselines"] and name != "isr2":
            reports[name] = results["baselines"][name]
        else:
            reports[name] = _cached(out / "comparison" / f"{name}.json", lambda th=th, nm=nm: _strip(
                reality.evaluate(th, nm, last, cfg.compare_seed, cfg.evaluation)))
    results["comparison"] = {"seed": cfg.compare_seed, "player": getattr(reality, "player", lambda i: "")(last),
                             "rallies": cfg.evaluation.rallies,
                             "reports": {k: _summary(v) for k, v in reports.items()},
                             "paired": compare_variants(reports, main) if len(reports) > 1 else {}}
    for k in results["baselines"]:
        if k != "isr2":
            results["baselines"][k] = _summary(results["baselines"][k])
    results["final"] = results["iterations"][-1]["eval_finetuned"]
    results["wall_s"] = time.perf_counter() - t_start
    results["device"] = _device()
    write_json(out / "isr2.json", results)
    atomic_write_text(out / "isr2.md", markdown(results))
    figure(results, out / "isr2.png")
    return results


def _summary(r: dict) -> dict:
    """A comparison row: Table 8 statistics, rates and their Wilson intervals (no per-turn lists)."""
    return {k: v for k, v in r.items() if k not in ("turns", "lengths")}


def _device() -> str:
    from ttjax.trainers import rally

    return rally.device_name()


def _strip(report: dict) -> dict:
    return {k: v for k, v in report.items() if k != "heatmaps"}


NAMES = {"isr2_id": "i-S2R+id", "isr2": "i-S2R", "s2r": "S2R", "s2r_ft": "S2R+FT", "s2r_oracle": "S2R-Oracle",
         "s2r_oracle_ft": "S2R-Oracle+FT"}


def _racket_cell(rk: dict | None) -> str:
    """isr2.md's paddle column: the fitted restitution with its interval and hits, or why the prior stays."""
    if not rk:
        return "-"
    if not rk.get("identified"):
        return f"{rk['prior']:.2f} kept ({rk.get('used', 0)} hits)"
    lo, hi = rk["ci95"]
    return f"{rk['value']:.3f} ({lo:.3f}-{hi:.3f}; {rk['used']} hits; prior {rk['prior']:.2f})"


def _ci(r: dict, key: str) -> str:
    ci = r.get(f"{key}_ci95")
    return f" ({ci[0]:.2f}-{ci[1]:.2f})" if ci else ""


def markdown(results: dict) -> str:
    """Table 8-style rows for every i-S2R round and variant (all against the reality target), the
    identification of each iteration and the paired comparison."""
    rows = []
    label = NAMES.get(results.get("main_variant", "isr2"), "i-S2R")
    for e in results["iterations"]:
        rows.append((f"{label} sim {e['iteration']}", e["eval_sim"]))
        rows.append((f"{label} fine-tuned {e['iteration']}", e["eval_finetuned"]))
    for k, v in results["baselines"].items():
        if k == "isr2":
            for e in v["iterations"]:
                rows.append((f"i-S2R sim {e['iteration']}", e["eval_sim"]))
                rows.append((f"i-S2R fine-tuned {e['iteration']}", e["eval_finetuned"]))
            continue
        rows.append((NAMES.get(k, k), v))
    lines = [f"i-S2R for {results['player']} against the '{results['reality']}' reality target "
             f"({results.get('device', '')}, {results.get('wall_s', 0):.0f} s).", "",
             "| model | opponent | rallies | min | 25th | mean (std) | 75th | max | ended by robot / human / cap | "
             "hit rate (95 %) | return rate (95 %) |", "|" + "---|" * 11]
    for name, r in rows:
        s, e = r["table8"], r["ended_by"]
        lines.append(f"| {name} | {r['player']} | {r['rallies']} | {s['min']:.0f} | {s['p25']:.1f} | "
                     f"{s['mean']:.1f} ({s['std']:.1f}) | {s['p75']:.1f} | {s['max']:.0f} | "
                     f"{e['robot']} / {e['human']} / {e['cap']} | {r['hit_rate']:.2f}{_ci(r, 'hit')} | "
                     f"{r['return_rate']:.2f}{_ci(r, 'return')} |")
    idents = [(e["iteration"], e["identification"]) for e in results["iterations"] if "identification" in e]
    if idents:
        lines += ["", "Identification after each fine-tuning round (ball: `ttjax sysid`, held-out and forecast RMSE, "
                  "before = the training default; robot: `ttjax sysid-robot`, median over joints of the held-out "
                  "q RMSE, before = the default surrogate):", "",
                  "| iteration | ball tracks | effects | held-out before / after (mm) | forecast before / after (mm) | "
                  "forecast cut | robot q RMSE before / after | previous fit | robot terms | paddle restitution |",
                  "|" + "---|" * 10]
        for i, idn in idents:
            if "skipped" in idn:
                lines.append(f"| {i} | skipped: {idn['skipped']} |" + " |" * 8)
                continue
            sy, ro = idn["sysid"], idn["robot"]
            terms = "; ".join(f"{j}: {'+'.join(t) or '-'}" for j, t in ro["terms"].items())
            prev = ro.get("previous_fit_q_rmse_median")
            lines.append(f"| {i} | {idn['ball_detections']} det. | {', '.join(sy['after']['effects']) or 'none'} | "
                         f"{sy['before']['holdout_mm']:.1f} / {sy['after']['holdout_mm']:.1f} | "
                         f"{sy['before']['forecast_mm']:.1f} / {sy['after']['forecast_mm']:.1f} | "
                         f"{100 * (sy['forecast_cut'] or 0):.0f} % | {ro['before_q_rmse_median']:.2e} / "
                         f"{ro['after_q_rmse_median']:.2e} | {'-' if prev is None else f'{prev:.2e}'} | {terms} | "
                         f"{_racket_cell(idn.get('racket'))} |")
    comp = results.get("comparison")
    if comp and comp.get("paired"):
        lines += ["", f"Final comparison on the same throws and seeds (seed {comp['seed']}, {comp['player']}, "
                  f"{comp['rallies']} rallies each): return-rate differences, paired 95 % interval "
                  "(Newcombe method 10) over the turns both played:", "",
                  "| difference | turns | rates | difference (95 %) | excludes 0 |", "|---|---|---|---|---|"]
        for k, p in comp["paired"].items():
            a, bb = k.split(" - ")
            lines.append(f"| {NAMES.get(a, a)} - {NAMES.get(bb, bb)} | {p['n']} | {p['rate_a']:.3f} vs {p['rate_b']:.3f} | "
                         f"{p['difference']:+.3f} ({p['ci95'][0]:+.3f} to {p['ci95'][1]:+.3f}) | "
                         f"{'yes' if p['excludes_zero'] else 'no'} |")
    return "\n".join(lines) + "\n"


def figure(results: dict, path: Path) -> Path | None:
    """isr2.png: per iteration the ball fit's held-out/forecast RMSE before and after, the robot's
    median q RMSE before and after, the policy's hit and return rates in the reality (Wilson 95 %),
    and the final comparison's return rates."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    its = results["iterations"]
    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    x = np.array([e["iteration"] for e in its])
    idn = [e.get("identification") or {} for e in its]
    ok = [("sysid" in i) for i in idn]
    ax = axes[0]
    if any(ok):
        for k, (key, mk) in enumerate((("holdout_mm", "o"), ("forecast_mm", "s"))):
            for phase, ls in (("before", ":"), ("after", "-")):
                ax.plot(x[ok], [i["sysid"][phase][key] for i, o in zip(idn, ok) if o], ls, marker=mk,
                        label=f"{key.split('_')[0]} {phase}")
        ax.set_yscale("log")
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no identification", ha="center", transform=ax.transAxes)
    ax.set_title("ball: sysid RMSE (mm)")
    ax.set_xlabel("iteration")
    ax = axes[1]
    if any(ok):
        ax.plot(x[ok], [i["robot"]["before_q_rmse_median"] for i, o in zip(idn, ok) if o], ":o", label="before (default)")
        ax.plot(x[ok], [i["robot"]["after_q_rmse_median"] for i, o in zip(idn, ok) if o], "-o", label="after (fit)")
        ax.set_yscale("log")
        ax.legend(fontsize=7)
    ax.set_title("robot: held-out q RMSE, median joint")
    ax.set_xlabel("iteration")
    ax = axes[2]
    for key, name, c in (("hit", "hit", "C0"), ("return", "return", "C1")):
        for stage, ls in (("eval_sim", ":"), ("eval_finetuned", "-")):
            rates = np.array([e[stage][f"{key}_rate"] for e in its])
            ax.plot(x, rates, ls, marker="o", color=c, label=f"{name} ({stage[5:]})")
            ci = [e[stage].get(f"{key}_ci95") for e in its]
            if all(ci):
                ax.fill_between(x, [c_[0] for c_ in ci], [c_[1] for c_ in ci], color=c, alpha=0.12)
    ax.set_ylim(0, 1)
    ax.set_title("policy in the reality (Wilson 95 %)")
    ax.set_xlabel("iteration")
    ax.legend(fontsize=7)
    ax = axes[3]
    comp = (results.get("comparison") or {}).get("reports") or {}
    names = list(comp)
    if names:
        r = np.array([comp[n]["return_rate"] for n in names])
        ci = np.array([comp[n].get("return_ci95") or [v, v] for n, v in zip(names, r)])
        ax.bar(range(len(names)), r, yerr=[r - ci[:, 0], ci[:, 1] - r], capsize=3)
        ax.set_xticks(range(len(names)), [NAMES.get(n, n) for n in names], rotation=30, fontsize=7)
        ax.set_ylim(0, 1)
    ax.set_title("final: return rate, same throws")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
