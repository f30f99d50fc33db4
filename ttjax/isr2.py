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
    baselines: tuple[str, ...] = ("s2r", "s2r_ft", "s2r_oracle")
    oracle_distribution: str = "s2r_oracle"   # seed 000 Table 9
    init_from: str = dataclasses.field(default="", metadata={
        "doc": "a rally run folder (e.g. ttjax pretrain's): the first sim round of i-S2R and the "
               "S2R-Oracle sim round start from its policy; empty = random init (seed 000)"})
    coverage: float = config.bounded(0.98, lo=0.5, hi=1.0, doc="central share of each estimated range")
    min_throws: int = config.bounded(10, lo=2, doc="fewer throws seen: keep the previous human model")

    def __post_init__(self):
        if len(self.budgets.finetune_updates) < self.budgets.iterations:
            raise ValueError(f"budgets.finetune_updates needs {self.budgets.iterations} entries")
        unknown = set(self.baselines) - {"s2r", "s2r_ft", "s2r_oracle"}
        if unknown:
            raise ValueError(f"unknown baseline {sorted(unknown)[0]!r} (s2r, s2r_ft, s2r_oracle)")


# ------------------------------------------------------------------ the reality target
class EpisodeBatch(NamedTuple):
    """What a cell reports for a batch of episodes (candidates x repeats)."""

    reward: np.ndarray        # (K, m) episode reward (Table 5 real weights)
    sparse: np.ndarray        # (K, m) C.1 sparse reward
    faulted: np.ndarray       # (K, m) bool: the robot faulted or stopped
    obs_moments: Any          # policies.ObsMoments summed over the non-faulted episodes
    throws: Any               # human_models.Throws: the incoming balls seen (start state, landing)


class RealityTarget(Protocol):
    """The interface a real robot cell implements for i-S2R (and the default sim reality does).

    `episodes` plays each candidate parameter vector for `repeats` episodes against the human
    and reports rewards, faults, observation statistics and the balls the human played (from the
    vision system's trajectories); `evaluate` plays rallies (seed 000 H) and returns the
    `ttjax.eval` report. Everything the learner does between calls is pure and lives here.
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

    def episodes(self, thetas, obs_norm, repeats, round_index, seed) -> EpisodeBatch:
        import jax
        import jax.numpy as jnp

        from ttjax import human_models as hm
        from ttjax.learners.es import _sum_moments

        rcfg, env, run, throws_of = self._group(round_index)
        thetas = jnp.asarray(thetas)
        k = thetas.shape[0]
        key = jax.random.PRNGKey(self.cfg.reality.key_offset + 7919 * round_index + seed)
        keys = jax.random.split(key, k * repeats).reshape(k, repeats, -1)
        res = run(thetas, obs_norm, keys)
        moments = _sum_moments(res.moments, ~res.faulted)
        th = throws_of(keys.reshape(k * repeats, -1))
        valid = np.asarray(th.valid)
        pos, vel, spin = (np.asarray(a)[valid] for a in (th.pos_m, th.vel_mps, th.spin_radps))
        # The cell sees each ball's flight: where it bounced comes from its own (reality's) ball.
        land = hm.landing_points(pos, vel, spin, (env.ball_model, env.ball_params)) if len(pos) else np.zeros((0, 2))
        seen = hm.Throws(pos, vel, land, np.zeros(len(pos), np.int32), source=f"reality round {round_index}")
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


def train_sim(cfg: ISR2Config, distribution: str, updates: int, out_dir: Path, init=None, label: str = ""):
    """C.1: train `budgets.seeds` seeds in sim on `distribution` (vmapped), optionally from
    `init = (theta, obs_norm)`; returns (group, rally config, states, seeds)."""
    import jax
    import jax.numpy as jnp

    from ttjax.checkpoint import Checkpointer
    from ttjax.runs import RunDir, write_json
    from ttjax.trainers import rally

    rcfg = _rally_cfg(cfg, distribution, cfg.sim_learner, updates)
    group = rally.build_group(rcfg, distribution, rcfg.learner)
    seeds = [cfg.seed * 1000 + s for s in range(cfg.budgets.seeds)]   # C.1: different seeds per player
    states = rally.init_states(group, seeds)
    if init is not None:
        theta, norm = init
        n = len(seeds)
        states = states.replace(theta=jnp.broadcast_to(jnp.asarray(theta), states.theta.shape),
                                obs_norm=jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), norm))
    ckpt = Checkpointer(out_dir)
    cfg_dict = rally._config_dict(rcfg)
    meta = {"config": cfg_dict, "seeds": seeds, "update": 0, "wall_s": 0.0}
    resumed = ckpt.latest() is not None
    if resumed:  # a rerun continues the round from its last checkpoint (same seeds, same keys)
        states, meta = ckpt.restore(states)
    run = RunDir(out_dir, resume=resumed)
    if resumed:
        run.truncate("update", int(meta["update"]))
    write_json(out_dir / "config.json", {**cfg_dict, "seeds": seeds})
    states, _ = rally._train_group(rcfg, group, seeds, run, ckpt, states, meta, label=label)
    run.learning_curve("update", ["return_mean"] + [f"return_mean_seed{s}" for s in seeds], title=label)
    run.close()
    ckpt.close()
    return group, rcfg, states, seeds


def select_seed(reality: RealityTarget, states, seeds, round_index: int, episodes: int) -> tuple[int, list]:
    """C.1: each seed's model plays `episodes` episodes on the reality target (with its own
    observation statistics, so one call per seed); the highest mean sparse reward wins."""
    import jax

    scores = []
    for i in range(len(seeds)):
        theta = states.theta[i]
        norm = jax.tree_util.tree_map(lambda x: x[i], states.obs_norm)
        batch = reality.episodes(theta[None], norm, episodes, round_index, seed=seeds[i])
        sparse = np.where(batch.faulted, -2.0, batch.sparse)
        scores.append(float(sparse.mean()))
    return int(np.argmax(scores)), scores


def fine_tune(cfg: ISR2Config, reality: RealityTarget, theta, obs_norm, updates: int, round_index: int,
              out_dir: Path, rcfg) -> tuple[Any, Any, Any]:
    """BGS with the real-fine-tuning preset (Table 3) against the reality target.

    Returns (theta, obs_norm, throws seen). ask/tell are the learner's pure functions; each
    update's episodes are one call to the target, as on a real cell.
    """
    import jax
    import jax.numpy as jnp

    from ttjax import human_models as hm
    from ttjax.learners import es
    from ttjax.policies import merge_moments
    from ttjax.runs import RunDir

    es_cfg = _load_learner(cfg.real_learner).resolved()
    strategy = es.Strategy(es_cfg)
    state = strategy.init(jax.random.PRNGKey(0), theta, int(obs_norm.mean.shape[-1])).replace(obs_norm=obs_norm)
    run = RunDir(out_dir)
    seen = []
    n = es_cfg.n_directions
    key = jax.random.PRNGKey(cfg.seed * 7 + round_index)
    t0 = time.perf_counter()
    for u in range(updates):
        state, pert = strategy.ask(state, jax.random.fold_in(key, u))
        thetas = jnp.concatenate([state.theta + pert, state.theta - pert])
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
    run.close()
    # A rally run folder, so `ttjax eval` and `ttjax export` read the fine-tuned policy.
    save_policy(out_dir, rcfg, state.theta, state.obs_norm, updates)
    throws = hm.merge(*seen) if seen else None
    return state.theta, state.obs_norm, throws


def save_policy(out_dir: Path, rcfg, theta, obs_norm, update: int) -> Path:
    """A rally run folder (config.json + checkpoint) holding one policy."""
    from ttjax.trainers import rally

    return rally.save_policy(out_dir, rcfg, theta, obs_norm, update)


# ------------------------------------------------------------------ the whole procedure
def _pick(states, i):
    import jax

    return states.theta[i], jax.tree_util.tree_map(lambda x: x[i], states.obs_norm)


def run(cfg: ISR2Config, out_dir, log=print) -> dict:
    """i-S2R for `cfg.player` plus the baselines; writes everything under `out_dir`."""
    from ttjax import human_models as hm
    from ttjax.runs import atomic_write_text, write_json

    out = Path(out_dir)
    if cfg.init_from:  # checked before anything is written
        from ttjax.trainers import rally

        rally.check_run_folder(cfg.init_from)
    # D_0: the player's initial ball distribution (seed 000 C.3 M_0) as round 0 of its model;
    # found (or refused) before anything is written.
    if cfg.initial_model:
        rounds = [next(iter(hm.read_player_model(cfg.initial_model).values()))]
    else:
        rounds = [hm.seed_tables()[f"{cfg.player}_M0"]] if f"{cfg.player}_M0" in hm.seed_tables() else None
        if rounds is None:
            known = sorted(k[:-3] for k in hm.seed_tables() if k.endswith("_M0"))
            raise InputError(f"no {cfg.player!r}_M0 in the ball tables (players: {', '.join(known)}); give "
                             "initial_model", field="player")
    reality = make_reality(cfg)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "isr2_config.json", config.to_dict(cfg))
    b = cfg.budgets
    t_start = time.perf_counter()
    results = {"player": cfg.player, "reality": reality.name, "iterations": [], "baselines": {},
               "init_from": cfg.init_from or None}
    warm = None
    if cfg.init_from:
        from ttjax import eval as ev

        _, th0, nm0, _ = ev.load_run(cfg.init_from)
        warm = (th0, nm0)
    init = warm
    s2r = None
    for it in range(b.iterations):
        d = out / f"iter{it + 1}"
        d.mkdir(exist_ok=True)
        done = _finished_iteration(d)
        if done is not None:  # resume: a rerun on the same folder skips finished stages
            entry, (rcfg_ft, theta, norm), rounds_done, s2r_saved = done
            log(f"[isr2] iteration {it + 1}: already done, loaded from {d}")
            rounds = rounds_done or rounds
            if it == 0:
                s2r = s2r_saved
            results["iterations"].append(entry)
            init = (theta, norm)
            continue
        model_path = hm.write_player_model(d / "player_model.yaml", cfg.player, rounds,
                                           [f"D_{it} = D_0 + ... + dD_{it} (seed 000 C.3, Fig. 13)"])
        dist = f"file:{model_path.resolve()}"
        updates = b.sim_updates_first if it == 0 else b.sim_updates_adapt
        log(f"[isr2] iteration {it + 1}: sim training on D_{it} ({updates} updates x {b.seeds} seeds)")
        group, rcfg, states, seeds = train_sim(cfg, dist, updates, d / "sim", init, label=f"i-S2R sim {it + 1}")
        best, scores = select_seed(reality, states, seeds, it, b.select_episodes)
        theta, norm = _pick(states, best)
        save_policy(d / "sim_selected", rcfg, theta, norm, updates)
        sim_eval = reality.evaluate(theta, norm, it, 0, cfg.evaluation, d / "eval_sim_heatmaps.png")
        if it == 0:
            s2r = (rcfg, theta, norm, group)
        log(f"[isr2] iteration {it + 1}: fine-tuning on the reality ({b.finetune_updates[it]} updates)")
        theta, norm, seen = fine_tune(cfg, reality, theta, norm, b.finetune_updates[it], it, d / "finetune", rcfg)
        ft_eval = reality.evaluate(theta, norm, it, 1, cfg.evaluation, d / "eval_finetuned_heatmaps.png")
        n_seen = 0 if seen is None else int(seen.lands_on_robot_half.sum())
        if seen is not None and n_seen >= cfg.min_throws:
            rounds.append(hm.estimate(seen, cfg.coverage))
            hm.write_player_model(d / "player_model_next.yaml", cfg.player, rounds,
                                  [f"D_{it + 1}: D_{it} + dD_{it + 1} from {n_seen} balls seen on the reality"])
        entry = {"iteration": it + 1, "sim_updates": updates, "seeds": seeds, "selection_scores": scores,
                 "selected_seed": seeds[best], "finetune_updates": b.finetune_updates[it],
                 "throws_seen": n_seen, "human_model_rounds": len(rounds), "player_model": str(model_path),
                 "eval_sim": _strip(sim_eval), "eval_finetuned": _strip(ft_eval),
                 "reality_player": getattr(reality, "player", lambda i: "")(it)}
        write_json(d / "iteration.json", entry)  # written last: marks the iteration finished
        results["iterations"].append(entry)
        init = (theta, norm)

    total_ft = int(sum(b.finetune_updates[:b.iterations]))
    last = b.iterations - 1
    bdir = out / "baselines"
    for name in ("s2r", "s2r_ft", "s2r_oracle", "s2r_oracle_ft"):
        if (bdir / f"{name}.json").is_file():
            results["baselines"][name] = __import__("json").loads((bdir / f"{name}.json").read_text())
    if "s2r" in cfg.baselines and "s2r" not in results["baselines"]:
        rcfg, theta, norm, _ = s2r
        results["baselines"]["s2r"] = _strip(reality.evaluate(theta, norm, last, 2, cfg.evaluation))
        write_json(bdir / "s2r.json", results["baselines"]["s2r"])
    if "s2r_ft" in cfg.baselines and "s2r_ft" not in results["baselines"]:
        rcfg, theta, norm, _ = s2r
        log(f"[isr2] S2R+FT: fine-tuning the S2R model for {total_ft} updates")
        th, nm = theta, norm
        # S2R+FT sees the same humans in the same order, without going back to sim.
        done = 0
        for it in range(b.iterations):
            th, nm, _ = fine_tune(cfg, reality, th, nm, b.finetune_updates[it], it, out / "s2r_ft" / f"ft{it + 1}", rcfg)
            done += b.finetune_updates[it]
        save_policy(out / "s2r_ft" / "final", rcfg, th, nm, done)
        results["baselines"]["s2r_ft"] = _strip(reality.evaluate(th, nm, last, 3, cfg.evaluation,
                                                                 out / "s2r_ft" / "eval_heatmaps.png"))
        write_json(bdir / "s2r_ft.json", results["baselines"]["s2r_ft"])
    if "s2r_oracle" in cfg.baselines and "s2r_oracle_ft" not in results["baselines"]:
        log(f"[isr2] S2R-Oracle: sim training on {cfg.oracle_distribution}")
        group, rcfg, states, seeds = train_sim(cfg, cfg.oracle_distribution, b.sim_updates_first,
                                               out / "s2r_oracle" / "sim", warm, label="S2R-Oracle sim")
        best, scores = select_seed(reality, states, seeds, last, b.select_episodes)
        theta, norm = _pick(states, best)
        results["baselines"]["s2r_oracle"] = _strip(reality.evaluate(theta, norm, last, 4, cfg.evaluation))
        ft_updates = max(1, int(round(b.oracle_finetune_fraction * total_ft)))
        th, nm, _ = fine_tune(cfg, reality, theta, norm, ft_updates, last, out / "s2r_oracle" / "finetune", rcfg)
        results["baselines"]["s2r_oracle_ft"] = _strip(reality.evaluate(th, nm, last, 5, cfg.evaluation,
                                                                         out / "s2r_oracle" / "eval_heatmaps.png"))
        save_policy(out / "s2r_oracle" / "final", rcfg, th, nm, ft_updates)
        for name in ("s2r_oracle", "s2r_oracle_ft"):
            write_json(bdir / f"{name}.json", results["baselines"][name])
    results["final"] = results["iterations"][-1]["eval_finetuned"]
    results["wall_s"] = time.perf_counter() - t_start
    results["device"] = _device()
    write_json(out / "isr2.json", results)
    atomic_write_text(out / "isr2.md", markdown(results))
    return results


def _finished_iteration(d: Path):
    """(entry, fine-tuned (cfg, theta, obs_norm), human-model rounds, S2R policy) of a finished
    iteration folder, or None if it is not finished."""
    import json

    from ttjax import eval as ev
    from ttjax import human_models as hm

    if not (d / "iteration.json").is_file() or not (d / "finetune" / "config.json").is_file():
        return None
    entry = json.loads((d / "iteration.json").read_text())
    cfg_ft, theta, norm, _ = ev.load_run(d / "finetune")
    rounds = None
    if (d / "player_model_next.yaml").is_file():
        rounds = list(hm.read_player_model(d / "player_model_next.yaml").values())
    cfg_sim, th_sim, nm_sim, _ = ev.load_run(d / "sim_selected")
    return entry, (cfg_ft, theta, norm), rounds, (cfg_sim, th_sim, nm_sim, None)


def _device() -> str:
    from ttjax.trainers import rally

    return rally._device()


def _strip(report: dict) -> dict:
    return {k: v for k, v in report.items() if k != "heatmaps"}


def markdown(results: dict) -> str:
    """Table 8-style rows for every i-S2R round and baseline (all against the reality target)."""
    rows = []
    for e in results["iterations"]:
        rows.append((f"i-S2R sim {e['iteration']}", e["eval_sim"]))
        rows.append((f"i-S2R fine-tuned {e['iteration']}", e["eval_finetuned"]))
    names = {"s2r": "S2R", "s2r_ft": "S2R+FT", "s2r_oracle": "S2R-Oracle", "s2r_oracle_ft": "S2R-Oracle+FT"}
    for k, v in results["baselines"].items():
        rows.append((names.get(k, k), v))
    lines = [f"i-S2R for {results['player']} against the '{results['reality']}' reality target "
             f"({results.get('device', '')}, {results.get('wall_s', 0):.0f} s).", "",
             "| model | opponent | rallies | min | 25th | mean (std) | 75th | max | ended by robot / human / cap | "
             "hit rate | return rate |", "|" + "---|" * 11]
    for name, r in rows:
        s, e = r["table8"], r["ended_by"]
        lines.append(f"| {name} | {r['player']} | {r['rallies']} | {s['min']:.0f} | {s['p25']:.1f} | "
                     f"{s['mean']:.1f} ({s['std']:.1f}) | {s['p75']:.1f} | {s['max']:.0f} | "
                     f"{e['robot']} / {e['human']} / {e['cap']} | {r['hit_rate']:.2f} | {r['return_rate']:.2f} |")
    return "\n".join(lines) + "\n"
