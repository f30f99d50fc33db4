"""The rally task's trainer: BGS or ARS on the i-S2R rally env, checkpoints, resume, the C.1
evaluation, and sweeps over players x learners with the seeds of each vmapped in one training.

`train` follows ttjax/trainers/__init__.py. One code path for both: `_train_group` trains a batch
of seeds of one (player, learner), or of players x seeds, as one jitted update of all its runs
(on one device `es.make_lanes_update`: every run's episodes in one batch; over a mesh a vmap of
the one-run update); `train` is a group of one seed.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import importlib
import inspect
import platform
import shutil
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ttjax import config, distributed, policies
from ttjax import pretrain as pretrain_mod
from ttjax.errors import InputError, read_json
from ttjax.learners import es
from ttjax.runs import Progress, RunDir, write_json

# Config sections that fix what a checkpoint contains: a resumed run must not change them
# (except their speed switches, _RESUME_FREE: how the updates run, not what they compute).
_RESUME_FIXED = ("player", "seed", "env_class", "env", "policy", "learner", "init_from")
_RESUME_FREE = ("learner.speed", "env.speed")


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


CONFIG = RallyConfig


def algo_of(preset: str) -> str:
    return "ars" if preset == "ars" else "bgs"


# ------------------------------------------------------------------ building blocks
def _import_env_class(spec: str, file: str | None):
    if ":" not in spec:
        raise InputError(f"'{spec}' is not module:Class", file=file, field="env_class")
    mod_name, cls_name = spec.split(":", 1)
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as err:
        raise InputError(f"cannot import env module {mod_name!r} ({err})", file=file, field="env_class") from None
    if not hasattr(mod, cls_name):
        raise InputError(f"module {mod_name!r} has no {cls_name!r}", file=file, field="env_class")
    return mod, getattr(mod, cls_name)


def make_env(cfg: RallyConfig, player: str, file: str | None = None):
    """The env of `player`.

    An env class taking `config` (a dataclass, e.g. envs.rally.RallyConfig) gets it built from
    the `env:` mapping with ttjax.config (errors name `env.<field>`); `player` fills its
    `ball_distribution` unless `env:` sets one. Other classes get `env:` as keywords (plus
    `player` if they take it).
    """
    _, cls = _import_env_class(cfg.env_class, file)
    env_dict = dict(cfg.env)
    params = inspect.signature(cls).parameters
    cfg_param = params.get("config")
    if cfg_param is not None and dataclasses.is_dataclass(cfg_param.default):
        cfg_cls = type(cfg_param.default)
        names = {f.name for f in dataclasses.fields(cfg_cls)}
        if "ball_distribution" in names and "ball_distribution" not in env_dict:
            env_dict["ball_distribution"] = player
        env_cfg = config.from_dict(cfg_cls, config._Mapping(env_dict, getattr(cfg.env, "lines", {})),
                                   file=file, prefix="env.")
        return cls(env_cfg)
    if "player" in params:
        env_dict["player"] = player
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    unknown = [k for k in env_dict if k not in params and not takes_any]
    if unknown:
        raise InputError(f"unknown key (known: {', '.join(params)})", file=file, field=f"env.{unknown[0]}")
    return cls(**env_dict)


def action_scale(env) -> jax.Array:
    """Joint velocity limits qd_max (rad/s, m/s): the env's own `action_scale`, else the robot's."""
    scale = getattr(env, "action_scale", None)
    if scale is None:
        from ttjax.robot import default_limits

        scale = default_limits().qd_max
    return jnp.asarray(scale, jnp.float32)


@dataclasses.dataclass
class Group:
    """Compiled pieces of one (player, learner) training over a batch of seeds."""

    env: Any
    policy: policies.Policy
    flat: policies.FlatPolicy
    es_cfg: es.ESConfig
    update: Any          # jitted: (states, train_keys) -> (states, metrics), a leading run axis
    evaluate: Any        # jit(vmap(evaluate)): (theta, obs_norm, eval_keys) -> dict
    eval_episodes: int
    speed: dict = dataclasses.field(default_factory=dict)   # the speed switches it was built with (speed_used)


def speed_used(cfg: RallyConfig, env, es_cfg: es.ESConfig, mesh) -> dict:
    """The speed switches of a group, by config section, for summary.json: `speed`, `learner.speed`,
    `env.speed` (where the env's config has one) as set, and `resolved`: what they came to on this
    backend (`lanes_one_batch` is off over a mesh, where no batch is compacted either;
    `chain_products` "auto" is the backend's rule)."""
    from ttjax.robot import resolve_products

    out = {"speed": config.to_dict(cfg.speed), "learner.speed": config.to_dict(es_cfg.speed)}
    resolved = {"lanes_one_batch": mesh is None and cfg.speed.lanes_one_batch}
    env_speed = getattr(getattr(env, "config", None), "speed", None)
    if dataclasses.is_dataclass(env_speed):
        out["env.speed"] = config.to_dict(env_speed)
        if hasattr(env_speed, "chain_products"):
            resolved["chain_products"] = resolve_products(env_speed.chain_products)
    out["resolved"] = resolved
    return out


def _learner_parts(cfg: RallyConfig, env, learner: es.ESConfig):
    """Policy, its flat view, resolved ES config, action scale, metric names, eval episodes."""
    pol = policies.make(cfg.policy, tuple(env.observation_size), int(env.action_size))
    fp = policies.flat(pol, jax.random.PRNGKey(0))
    es_cfg = learner.resolved()
    scale = action_scale(env)
    keys = es.EnvKeys(cfg.fault_metric, cfg.sparse_metric)
    n_eval = cfg.eval_episodes or int(es.evaluation_protocol()["episodes"])
    return pol, fp, es_cfg, scale, keys, n_eval


def build_group(cfg: RallyConfig, player: str, learner: es.ESConfig, file: str | None = None) -> Group:
    env = make_env(cfg, player, file)
    pol, fp, es_cfg, scale, keys, n_eval = _learner_parts(cfg, env, learner)
    mesh = distributed.mesh_for(es_cfg.n_directions)
    if mesh is None and cfg.speed.lanes_one_batch:
        update = es.make_lanes_update(env, fp, es_cfg, scale, cfg.policy.obs_clip, keys)
    else:
        update = jax.vmap(es.make_update(env, fp, es_cfg, scale, cfg.policy.obs_clip, keys, mesh))
    evaluate = es.make_evaluate(env, fp, es_cfg.horizon, scale, n_eval, cfg.policy.obs_clip,
                                es_cfg.obs_norm, keys)
    return Group(env, pol, fp, es_cfg, jax.jit(update), jax.jit(jax.vmap(evaluate)), n_eval,
                 speed_used(cfg, env, es_cfg, mesh))


def _throw_hook(env):
    """`boxes -> sample_throw(key)` for an env that draws its throws like envs.rally.RallyEnv
    (attributes sample_throw, ball_model, ball_params, config.throw_candidates), else None."""
    if not all(hasattr(env, n) for n in ("sample_throw", "ball_model", "ball_params")) \
            or not hasattr(getattr(env, "config", None), "throw_candidates"):
        return None
    from ttjax import samplers

    def hook(boxes):
        return lambda key: samplers.sample_throw(key, boxes, env.ball_model, env.ball_params,
                                                 env.config.throw_candidates, spin=getattr(env, "throw_spin", None))
    return hook


def build_player_batch(cfg: RallyConfig, players, n_seeds: int, learner: es.ESConfig,
                       file: str | None = None) -> Group | None:
    """One compiled update for players x seeds (lanes player-major), or None if not possible.

    Players differ only in their throw boxes (seed 000 Table 1/9 rows), which become a batched
    input instead of a constant: one compile and one kernel for every run of a sweep. Needs
    table distributions with equal component counts and an env whose throws `_throw_hook` knows.
    """
    if len(players) < 2 or any(":" in p for p in players) or "ball_distribution" in cfg.env:
        return None
    from ttjax import samplers

    boxes = [samplers.distribution(p) for p in players]
    if len({b.n_components for b in boxes}) != 1:
        return None
    env = make_env(cfg, players[0], file)
    hook = _throw_hook(env)
    if hook is None:
        return None
    lanes = [b for b in boxes for _ in range(n_seeds)]
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *lanes)
    pol, fp, es_cfg, scale, keys, n_eval = _learner_parts(cfg, env, learner)

    def env_with(b):
        e = copy.copy(env)
        e.sample_throw = hook(b)
        return e

    mesh = distributed.mesh_for(es_cfg.n_directions)

    def update(b, state, key):
        return es.make_update(env_with(b), fp, es_cfg, scale, cfg.policy.obs_clip, keys, mesh)(state, key)

    def evaluate(b, theta, norm, key):
        return es.make_evaluate(env_with(b), fp, es_cfg.horizon, scale, n_eval, cfg.policy.obs_clip,
                                es_cfg.obs_norm, keys)(theta, norm, key)

    if mesh is None and cfg.speed.lanes_one_batch:
        lanes_update = jax.jit(es.make_lanes_update(env, fp, es_cfg, scale, cfg.policy.obs_clip, keys,
                                                    env_for=env_with, lane_params=stacked))
    else:
        upd = jax.jit(jax.vmap(update))
        lanes_update = lambda st, k: upd(stacked, st, k)
    ev = jax.jit(jax.vmap(evaluate))
    return Group(env, pol, fp, es_cfg, lanes_update, lambda th, n, k: ev(stacked, th, n, k), n_eval,
                 speed_used(cfg, env, es_cfg, mesh))


def seed_keys(seeds) -> dict[str, jax.Array]:
    """Per seed: the policy-init, training and evaluation keys (fixed by the seed alone)."""
    ks = jnp.stack([jax.random.split(jax.random.PRNGKey(int(s)), 3) for s in seeds])
    return {"init": ks[:, 0], "train": ks[:, 1], "eval": ks[:, 2]}


def init_states(group: Group, seeds, init_from: str = "", file: str | None = None) -> es.ESState:
    """Per seed: the policy's random init, or (init_from) the policy of that run folder."""
    keys = seed_keys(seeds)
    strategy = es.Strategy(group.es_cfg)
    theta0 = jax.vmap(lambda k: ravel_pytree(group.policy.init(k))[0])(keys["init"])
    states = jax.vmap(lambda k, th: strategy.init(k, th, group.flat.obs_shape[-1]))(keys["init"], theta0)
    if not init_from:
        return states
    theta, norm = warm_start(init_from, group, file)
    n = len(seeds)
    return states.replace(theta=jnp.broadcast_to(theta, states.theta.shape),
                          obs_norm=jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), norm))


def check_run_folder(run_dir: str, file: str | None = None, field: str = "init_from") -> Path:
    """`run_dir` as a Path if it is a rally run folder (config.json + checkpoints/), else one InputError."""
    from ttjax.checkpoint import Checkpointer

    d = Path(run_dir)
    if not (d / "config.json").is_file() or not (d / "checkpoints").is_dir():
        raise InputError(f"{run_dir!r} is not a rally run folder (config.json + checkpoints/)", file=file,
                         field=field)
    ckpt = Checkpointer(d, must_exist=True)
    try:
        ckpt.meta()                         # an empty or broken checkpoint: one error, before any build
    finally:
        ckpt.close()
    return d


def warm_start(run_dir: str, group: Group, file: str | None = None):
    """(theta (d,), ObsNorm) of the policy in a rally run folder, checked against this group's policy."""
    d = check_run_folder(run_dir, file)
    params, saved_cfg, norm = load_policy(d)
    theta = ravel_pytree(params)[0]
    want = jax.eval_shape(group.policy.init, jax.random.PRNGKey(0))
    same = jax.tree_util.tree_structure(params) == jax.tree_util.tree_structure(want) and all(
        a.shape == b.shape for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(want)))
    if not same:
        raise InputError(f"its policy ({saved_cfg.get('policy', {}).get('kind')}, {theta.shape[0]} parameters) "
                         f"is not this config's ({group.flat.dim} parameters)", file=file, field="init_from")
    return theta, norm


def _device() -> str:
    d = jax.devices()[0]
    kind = getattr(d, "device_kind", d.platform)
    if d.platform == "cpu":
        return f"CPU ({platform.processor() or platform.machine()}), {os.cpu_count()} cores"
    return f"{kind} x{jax.device_count()}"


# ------------------------------------------------------------------ the training loop
class RunLog:
    """Where the rows of some lanes of a batched training go: one RunDir per run."""

    def __init__(self, run: RunDir, lanes, seeds):
        self.run, self.lanes, self.seeds = run, np.asarray(lanes), list(seeds)


def _train_group(cfg: RallyConfig, group: Group, seeds: list[int], run: RunDir, ckpt,
                 state: es.ESState, meta: dict, label: str = "") -> tuple[es.ESState, dict]:
    """Run updates state.update .. cfg.updates for a batch of seeds; log, checkpoint, evaluate."""
    return _train_batch(cfg, group, seeds, [RunLog(run, range(len(seeds)), seeds)], ckpt, state, meta, label)


def _train_batch(cfg: RallyConfig, group: Group, seeds: list[int], logs: list[RunLog], ckpt,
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


def _evaluate(group: Group, state: es.ESState, seeds) -> list[dict]:
    ev = jax.device_get(group.evaluate(state.theta, state.obs_norm, seed_keys(seeds)["eval"]))
    return [{k: float(v[i]) for k, v in ev.items()} for i in range(len(seeds))]


def _config_dict(cfg) -> dict:
    d = config.to_dict(cfg)
    d["learner"] = config.to_dict(cfg.learner.resolved())
    return d


def _first_difference(a, b, prefix: str) -> str | None:
    if prefix in _RESUME_FREE:
        return None
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            found = _first_difference(a.get(k), b.get(k), f"{prefix}.{k}")
            if found:
                return found
        return None
    return None if a == b else prefix


def _lookup(d, dotted: str):
    for part in dotted.split("."):
        d = d.get(part) if isinstance(d, dict) else None
    return d


def _check_resume(cfg_dict: dict, saved: dict, saved_update: int, file: str | None):
    for key in _RESUME_FIXED:
        where = _first_difference(cfg_dict.get(key), saved.get(key), key)
        if where is not None:
            raise InputError(f"differs from the checkpointed run's ({_lookup(saved, where)!r} there, "
                             f"{_lookup(cfg_dict, where)!r} here); a resumed run keeps its config",
                             file=file, field=where)
    if cfg_dict["updates"] < saved_update:
        raise InputError(f"the checkpoint is already at update {saved_update}", file=file, field="updates")


def _prepare_out(out_dir: Path, resume: Path | None) -> None:
    if resume is not None and resume.resolve() != out_dir.resolve():
        out_dir.mkdir(parents=True, exist_ok=True)
        for name in ("metrics.csv",):
            if (resume / name).exists():
                shutil.copy2(resume / name, out_dir / name)
        if (resume / "checkpoints").is_dir() and not (out_dir / "checkpoints").exists():
            shutil.copytree(resume / "checkpoints", out_dir / "checkpoints")


def train(config_path, overrides, out_dir, resume=None) -> dict:
    from ttjax.checkpoint import Checkpointer

    file = str(config_path)
    cfg = config.load(RallyConfig, config_path, overrides)
    out_dir = Path(out_dir)
    resume = Path(resume) if resume is not None else None
    if resume is not None and not (resume / "checkpoints").is_dir():
        raise InputError("no checkpoints to resume from", file=str(resume / "checkpoints"))
    if cfg.init_from:                      # the warm start's folder, before the env is built
        check_run_folder(cfg.init_from, file)
    group = build_group(cfg, cfg.player, cfg.learner, file)  # env/config errors before any output
    cfg_dict = _config_dict(cfg)
    seeds = [cfg.seed]
    state = init_states(group, seeds, cfg.init_from, file)
    meta = {"config": cfg_dict, "seeds": seeds, "update": 0, "wall_s": 0.0}
    if resume is not None:
        saved_state, saved_meta = Checkpointer(resume, must_exist=True).restore(state)
        _check_resume(cfg_dict, saved_meta["config"], int(saved_meta["update"]), file)
        state, meta = saved_state, {**saved_meta, "config": cfg_dict}
    _prepare_out(out_dir, resume)
    run = RunDir(out_dir, resume=resume is not None)
    if resume is not None:
        run.truncate("update", int(meta["update"]))
    ckpt = Checkpointer(out_dir)
    write_json(out_dir / "config.json", cfg_dict)
    if "eval_initial" not in meta:  # the same 50 episodes before and after: the run's effect
        meta["eval_initial"] = _evaluate(group, state, seeds)[0]
    state, meta = _train_group(cfg, group, seeds, run, ckpt, state, meta)
    ev = _evaluate(group, state, seeds)[0]
    np.save(out_dir / "theta.npy", np.asarray(state.theta[0]))
    run.learning_curve("update", ["return_mean", "eval_mean_sparse_reward", "fault_frac"],
                       title=f"{algo_of(cfg.learner.preset)} on {cfg.player}, seed {cfg.seed}")
    summary = {"algo": algo_of(cfg.learner.preset), "player": cfg.player, "seed": cfg.seed,
               "updates": cfg.updates, "env_steps": cfg.updates * group.es_cfg.env_steps_per_update,
               "wall_s": meta["wall_s"],
               "eval": {"hit_rate": ev["hit_rate"], "return_rate": ev["return_rate"],
                        "mean_sparse_reward": ev["mean_sparse_reward"], "episodes": group.eval_episodes,
                        "mean_return": ev["mean_return"], "fault_rate": ev["fault_rate"]},
               "eval_initial": meta["eval_initial"],
               "preset": cfg.learner.preset, "policy": cfg.policy.kind, "n_params": group.flat.dim,
               "init_from": cfg.init_from or None,
               "speed": group.speed,
               "device": _device()}
    run.summary(summary)
    run.close()
    ckpt.close()
    return summary


def policy_spaces(cfg: RallyConfig, file: str | None = None) -> tuple[tuple[int, ...], int]:
    """(observation shape, action size) of `cfg`'s env: its class's `spaces()` where it has one
    (envs.rally.RallyEnv, ttjax.cell.env.CellEnv: fixed by the task), else those of a built env."""
    _, cls = _import_env_class(cfg.env_class, file)
    spaces = getattr(cls, "spaces", None)
    if callable(spaces):
        obs, act = spaces()
    else:
        env = make_env(cfg, cfg.player, file)
        obs, act = env.observation_size, env.action_size
    return tuple(int(x) for x in obs), int(act)


def load_policy(run_dir) -> tuple[dict, dict, policies.ObsNorm]:
    """(params pytree, config dict, obs normalizer) of a finished or checkpointed rally run. The
    policy is rebuilt from the config and the env class's sizes: no env is built or compiled."""
    from ttjax.checkpoint import Checkpointer

    run_dir = Path(run_dir)
    file = str(run_dir / "config.json")
    cfg_dict = read_json(run_dir / "config.json", what="run config")
    if not isinstance(cfg_dict, dict):
        raise InputError("top level must be a JSON object (a rally run's config)", file=file, line=1)
    cfg = config.from_dict(RallyConfig, cfg_dict, file=file)
    ckpt = Checkpointer(run_dir, must_exist=True)
    try:
        ckpt.meta()                 # a missing or unreadable checkpoint is refused before anything is built
        obs_shape, n_act = policy_spaces(cfg, file)
        flat = policies.flat(policies.make(cfg.policy, obs_shape, n_act), jax.random.PRNGKey(0))
        one = es.Strategy(cfg.learner.resolved()).init(jax.random.PRNGKey(0), flat.theta0, obs_shape[-1])
        state, _ = ckpt.restore(jax.tree_util.tree_map(lambda x: x[None], one))    # a run of one seed
    finally:
        ckpt.close()
    norm = jax.tree_util.tree_map(lambda x: x[0], state.obs_norm)
    return flat.unravel(state.theta[0]), cfg_dict, norm


def save_policy(out_dir: Path, cfg: RallyConfig, theta, obs_norm, update: int, wall_s: float = 0.0) -> Path:
    """A rally run folder (config.json + one checkpoint) holding one policy: what `load_policy`,
    `init_from`, `ttjax eval` and `ttjax export` read."""
    from ttjax.checkpoint import Checkpointer

    state = es.Strategy(cfg.learner.resolved()).init(jax.random.PRNGKey(0), theta, int(obs_norm.mean.shape[-1]))
    state = state.replace(obs_norm=obs_norm)
    cfg_dict = _config_dict(cfg)
    ckpt = Checkpointer(out_dir)
    ckpt.save(update, jax.tree_util.tree_map(lambda x: x[None], state),
              {"config": cfg_dict, "seeds": [cfg.seed], "update": update, "wall_s": wall_s})
    ckpt.close()
    write_json(Path(out_dir) / "config.json", cfg_dict)
    return Path(out_dir)


def pretrain(config_path, overrides, out_dir) -> dict:
    """`ttjax pretrain`: imitate the scripted hitter (ttjax/pretrain.py) with the config's policy,
    env and `pretrain:` section; writes a rally run folder that `init_from:` starts BGS from, plus
    metrics.csv (one row per DAgger round), a PNG and summary.json."""
    file = str(config_path)
    cfg = config.load(RallyConfig, config_path, overrides)
    group = build_group(cfg, cfg.player, cfg.learner, file)
    out_dir = Path(out_dir)
    run = RunDir(out_dir)
    keys = seed_keys([cfg.seed])
    theta0 = init_states(group, [cfg.seed]).theta[0]

    def evaluate(theta, norm, key):
        del key  # the trainer's own evaluation throws, as `ttjax train` uses for this seed
        out = group.evaluate(theta[None], jax.tree_util.tree_map(lambda x: x[None], norm), keys["eval"])
        return {k: v[0] for k, v in out.items()}

    t0 = time.perf_counter()
    theta, norm, history = pretrain_mod.run(cfg.pretrain, group.env, group.flat, theta0, group.es_cfg.horizon,
                                            action_scale(group.env), cfg.policy.obs_clip, evaluate,
                                            log=lambda row: run.log(row, step_key="round"))
    wall = time.perf_counter() - t0
    save_policy(out_dir, cfg, theta, norm, 0, wall)
    np.save(out_dir / "theta.npy", np.asarray(theta))
    run.learning_curve("round", ["eval_hit_rate", "eval_return_rate", "fit_mse"],
                       title=f"imitation of the scripted hitter on {cfg.player} (DAgger rounds)")
    last = history[-1]
    summary = {"algo": "dagger_scripted", "player": cfg.player, "seed": cfg.seed, "updates": 0,
               "rounds": cfg.pretrain.rounds, "samples": last["samples"],
               "env_steps": int(sum(cfg.pretrain.episodes * group.es_cfg.horizon for _ in history)),
               "wall_s": wall, "eval": {"hit_rate": last["eval_hit_rate"], "return_rate": last["eval_return_rate"],
                                        "mean_sparse_reward": last["eval_mean_sparse_reward"],
                                        "mean_return": last["eval_mean_return"], "episodes": group.eval_episodes},
               "policy": cfg.policy.kind, "n_params": group.flat.dim, "speed": group.speed, "device": _device()}
    run.summary(summary)
    run.close()
    return summary


# ------------------------------------------------------------------ sweeps
def sweep(config_path, overrides, out_dir) -> dict:
    from ttjax.checkpoint import Checkpointer

    file = str(config_path)
    cfg = config.load(SweepConfig, config_path, overrides)
    seeds = list(cfg.seeds) if cfg.seeds is not None else list(range(int(es.evaluation_protocol()["seeds"])))
    if len(set(seeds)) != len(seeds):
        raise InputError("seeds must be distinct", file=file, field="seeds")
    if len(set(cfg.players)) != len(cfg.players):
        raise InputError("players must be distinct", file=file, field="players")
    out_dir = Path(out_dir)
    # Every config error surfaces before training starts. A batch is (preset, players, Group):
    # all players in one compiled update when possible, else one batch per player.
    batches = []
    for preset_name in cfg.presets:
        learner = dataclasses.replace(cfg.learner, preset=preset_name)
        group = build_player_batch(cfg, cfg.players, len(seeds), learner, file) if cfg.vmap_players else None
        if group is not None:
            batches.append((preset_name, list(cfg.players), group))
        else:
            batches += [(preset_name, [p], build_group(cfg, p, learner, file)) for p in cfg.players]
    results = []
    t_sweep = time.perf_counter()
    for preset_name, players, group in batches:
        lanes_seeds = [s for _ in players for s in seeds]
        logs, cfg_dicts = [], {}
        for i, player in enumerate(players):
            run_cfg = dataclasses.replace(cfg, player=player, learner=dataclasses.replace(cfg.learner, preset=preset_name))
            sub = out_dir / preset_name / player
            cfg_dicts[player] = _config_dict(run_cfg)
            write_json(sub / "config.json", {**cfg_dicts[player], "seeds": seeds})
            logs.append(RunLog(RunDir(sub), range(i * len(seeds), (i + 1) * len(seeds)), seeds))
        ckpt_dir = out_dir / preset_name / (players[0] if len(players) == 1 else "")
        ckpt = Checkpointer(ckpt_dir)
        state = init_states(group, lanes_seeds, cfg.init_from, file)
        label = f"{preset_name}/{players[0] if len(players) == 1 else f'{len(players)} players'}"
        t0 = time.perf_counter()
        meta = {"config": cfg_dicts[players[0]], "players": players, "seeds": lanes_seeds, "update": 0, "wall_s": 0.0}
        state, meta = _train_batch(cfg, group, lanes_seeds, logs, ckpt, state, meta, label=label)
        wall = time.perf_counter() - t0
        evals_all = _evaluate(group, state, lanes_seeds)
        for log, player in zip(logs, players):
            evals = [evals_all[i] for i in log.lanes]
            best = int(np.argmax([e["mean_sparse_reward"] for e in evals]))  # C.1: highest average return
            run = log.run
            run.learning_curve("update", ["return_mean"] + [f"return_mean_seed{s}" for s in seeds],
                               title=f"{preset_name} on {player}, seeds {seeds}")
            results.append({"preset": preset_name, "algo": algo_of(preset_name), "player": player, "seeds": seeds,
                            "eval": evals, "best_seed": seeds[best], "best": evals[best],
                            "wall_s": wall, "batched_players": len(players), "speed": group.speed,
                            "updates": cfg.updates, "env_steps_per_seed": cfg.updates * group.es_cfg.env_steps_per_update,
                            # relative to the sweep folder, so a moved or committed folder still says where
                            "checkpoints": os.path.relpath(ckpt.dir, out_dir),
                            "curve": [r["return_mean"] for r in run.rows],
                            "curves": {s: [r.get(f"return_mean_seed{s}", r["return_mean"]) for r in run.rows]
                                       for s in seeds}})
            run.summary({k: v for k, v in results[-1].items() if k not in ("curve", "curves")})
            run.close()
        ckpt.close()
    table = {"seeds": seeds, "updates": cfg.updates, "device": _device(),
             "wall_s": time.perf_counter() - t_sweep, "runs": results}
    write_json(out_dir / "sweep.json", table)
    from ttjax.runs import atomic_write_text

    atomic_write_text(out_dir / "sweep.md", sweep_markdown(table))
    sweep_figure(table, out_dir / "sweep.png")
    return table


def sweep_markdown(table: dict) -> str:
    lines = [f"Sweep: seeds {table['seeds']}, {table['updates']} updates each; {table['device']}; "
             f"total wall {table['wall_s']:.1f} s. Best seed per C.1 (highest mean sparse reward over the "
             "evaluation episodes).", "",
             "| learner | player | best seed | hit rate | return rate | mean sparse reward | per-seed mean sparse reward "
             "| players in its compiled batch | batch wall (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in table["runs"]:
        b = r["best"]
        per = ", ".join(f"{e['mean_sparse_reward']:.3f}" for e in r["eval"])
        lines.append(f"| {r['preset']} | {r['player']} | {r['best_seed']} | {b['hit_rate']:.3f} | "
                     f"{b['return_rate']:.3f} | {b['mean_sparse_reward']:.3f} | {per} | {r['batched_players']} | "
                     f"{r['wall_s']:.1f} |")
    return "\n".join(lines) + "\n"


def sweep_figure(table: dict, path) -> None:
    from ttjax.runs import plt, save_figure

    pyplot = plt()
    runs = table["runs"]
    fig, (ax_c, ax_b) = pyplot.subplots(1, 2, figsize=(12, 4))
    colors = pyplot.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, r in enumerate(runs):
        c = colors[i % len(colors)]
        for s, curve in r["curves"].items():
            ax_c.plot(np.arange(1, len(curve) + 1), curve, color=c, alpha=0.3, lw=0.8)
        ax_c.plot(np.arange(1, len(r["curve"]) + 1), r["curve"], color=c, lw=1.8, label=f"{r['preset']} {r['player']}")
    ax_c.set_xlabel("update")
    ax_c.set_ylabel("mean rollout return (thin: seeds)")
    ax_c.grid(alpha=0.3)
    ax_c.legend(fontsize=7)
    x = np.arange(len(runs))
    ax_b.bar(x - 0.2, [r["best"]["hit_rate"] for r in runs], 0.4, label="hit rate")
    ax_b.bar(x + 0.2, [r["best"]["return_rate"] for r in runs], 0.4, label="return rate")
    ax_b.set_xticks(x, [f"{r['preset']}\n{r['player']}" for r in runs], fontsize=7)
    ax_b.set_ylim(0, 1)
    ax_b.set_title("best seed (C.1)")
    ax_b.legend(fontsize=7)
    save_figure(fig, path)
