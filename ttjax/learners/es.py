"""Antithetic evolution strategies shared by BGS (seed 000 App. B) and ARS (Mania et al. 2018):
orthogonal or i.i.d. perturbations, repeat-averaged rollouts, elite ranking, fault filtering.

Pure and jit-able. `Strategy(cfg)` has evosax-style `init/ask/tell`; `make_update` fuses ask,
all N x 2 x m rollouts (vmapped, a `lax.while_loop` over at most the horizon) and tell into one function,
which the rally trainer (ttjax/trainers) scans and vmaps over seeds. Numbers live in ttjax/data/es_presets.yaml.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from importlib import resources
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jax.custom_batching import sequential_vmap

from ttjax import batching, config, distributed
from ttjax.errors import InputError
from ttjax.policies import FlatPolicy, ObsMoments, ObsNorm, merge_moments

RANKINGS = ("abs_diff", "diff", "max")


@dataclasses.dataclass(frozen=True)
class ESSpeed:
    """How one device plays an update's batch of episodes (`make_batch_rollout`): speed only, the
    numbers are the plain vmap's (returns, faults, steps equal; observation moments to float
    round-off). Not part of a preset, and a resumed run may change it. Over a mesh the batch is
    never compacted (a compaction would gather across devices).

    A batch of at least `compact_min_batch` episodes steps until at most 1 / `compact_fraction`
    of them are still playing; those go on in a batch of that size, `compact_stages` times, and
    once more while a stage still holds at least `compact_more_above` episodes: a sweep's 15
    paper-size runs (90,000 episodes) play 90,000 -> 11,250 -> 1,407; one run 6,000 -> 750. H100,
    from the trained policy (experiments/bench/bgs_update_h100_s22_*.json): 15 runs 0.295 s per
    update with one stage, 0.288 s with two; one run 0.088 s with one, 0.092 s with two at 1/4.
    """

    compact_min_batch: float | None = config.bounded(
        1024.0, lo=1.0, doc="episodes; smaller batches (CPU tests, small runs) play the plain vmap; "
                            "null or .inf: never compact")
    compact_fraction: int = config.bounded(
        8, lo=1, doc="a stage goes on once at most 1 / this of its episodes still play (1: no compaction)")
    compact_stages: int = config.bounded(1, lo=0, doc="compactions of a batch (more while compact_more_above holds)")
    compact_more_above: float | None = config.bounded(
        8192.0, lo=1.0, doc="episodes; one more compaction while a stage holds at least this many "
                            "(null or .inf: none)")
    compact_group: bool = dataclasses.field(default=True, metadata={
        "doc": "the first stage steps the m repeats of one perturbed policy as a group (its weights read "
               "once per step for the group); false: every episode with its own weights"})


_SPEED = ESSpeed()      # the defaults, for make_batch_rollout's and compact_stages' keywords


@dataclasses.dataclass(frozen=True)
class ESConfig:
    """One ES run's hyperparameters. Fields left None come from `preset` (es_presets.yaml);
    `speed` (ESSpeed) is not a preset's: how the update runs, not what it computes."""

    preset: str = config.choice("bgs_sim", "bgs_sim", "bgs_real", "ars",
                                doc="seed 000 Table 3 'Simulation' / 'Real fine-tuning', or ARS V2-t")
    step_size: float | None = config.bounded(None, lo=0.0, lo_open=True, doc="alpha")
    sigma: float | None = config.bounded(None, lo=0.0, lo_open=True, doc="perturbation std")
    n_directions: int | None = config.bounded(None, lo=1, doc="N, antithetic pairs per update")
    n_repeats: int | None = config.bounded(None, lo=1, doc="m, rollouts per direction and sign")
    top_frac: float | None = config.bounded(None, lo=0.0, hi=1.0, lo_open=True, doc="elites k = frac N")
    horizon: int | None = config.bounded(None, lo=1, doc="max env steps per rollout")
    orthogonal: bool | None = None
    obs_norm: bool | None = None
    ranking: str | None = config.choice(None, None, *RANKINGS)
    filter_faults: bool | None = None
    common_env_keys: bool | None = None
    speed: ESSpeed = config.nested(ESSpeed)

    def resolved(self) -> "ESConfig":
        """This config with every None filled from its preset."""
        base = preset_values(self.preset)
        return dataclasses.replace(self, **{k: base[k] for k, v in dataclasses.asdict(self).items()
                                            if v is None})

    @property
    def n_elites(self) -> int:
        return max(1, int(round(self.top_frac * self.n_directions)))

    @property
    def rollouts_per_update(self) -> int:
        return self.n_directions * 2 * self.n_repeats

    @property
    def env_steps_per_update(self) -> int:
        return self.rollouts_per_update * self.horizon


@functools.lru_cache(maxsize=None)
def _presets() -> dict:
    return config.load_yaml(Path(str(resources.files("ttjax") / "data" / "es_presets.yaml")))


NON_PRESET_KEYS = ("evaluation",)
NON_PRESET_FIELDS = ("preset", "speed")     # ESConfig fields a preset does not set


def evaluation_protocol() -> dict:
    """Seed 000 C.1: {"episodes": 50, "seeds": 3} from es_presets.yaml."""
    return dict(_presets()["evaluation"])


def preset_values(name: str) -> dict:
    presets = {k: v for k, v in _presets().items() if k not in NON_PRESET_KEYS}
    if name not in presets:
        raise InputError(f"unknown ES preset {name!r} (known: {', '.join(presets)})", field="preset")
    values = dict(presets[name])
    fields = {f.name for f in dataclasses.fields(ESConfig)} - set(NON_PRESET_FIELDS)
    if set(values) != fields:
        raise InputError(f"preset {name!r} must set exactly {sorted(fields)}",
                         file="ttjax/data/es_presets.yaml", field=name)
    return values


def preset(name: str, **overrides) -> ESConfig:
    """A fully resolved config: `preset('bgs_sim', n_directions=8)`."""
    return dataclasses.replace(ESConfig(preset=name), **overrides).resolved()


# ------------------------------------------------------------------ perturbations
# A QR per matrix, also under vmap (a sweep's runs, blocks): batched, XLA's GPU QR is an unblocked
# kernel (geqr2_batch) that took 73 ms of a 15-run paper-size update's 385 ms on an H200, where one
# run's QR does not show among its kernels.
_qr_reduced = sequential_vmap(lambda g: jnp.linalg.qr(g, mode="reduced"))


def _cholesky_qr2(g):
    """Q of the QR of a tall g (d, b) with diag R > 0, by CholeskyQR2 (Fukaya et al. 2014): twice
    Q = g R^-1 with R = chol(g^T g). GEMMs, a b x b Cholesky and a triangular solve, which batch
    well (a sweep's runs) where the Householder QR does not. Accurate to round-off while
    cond(g)^2 eps << 1: a Gaussian d x b has cond ~ (sqrt d + sqrt b) / (sqrt d - sqrt b),
    <= 5.8 for d >= 2 b (2.6 for the 976 x 200 blocks of the paper-size update)."""
    def once(a):
        r = jnp.linalg.cholesky(a.T @ a).T                        # upper, positive diagonal
        return jax.scipy.linalg.solve_triangular(r, a.T, trans="T", lower=False).T
    return once(once(g))


def orthogonal_directions(key, n: int, d: int) -> jax.Array:
    """(n, d) Gaussian directions, pairwise orthogonal within blocks of at most d (REFERENCE.md).

    Per block: reduced QR of a d x b Gaussian (CholeskyQR2 where d >= 2 b, else Householder),
    column signs fixed by sign(diag R) so Q is Haar distributed, each row rescaled by the norm of
    an independent N(0, I_d) vector, so every direction has the chi_d norm of a plain Gaussian
    (E||delta||^2 = d).
    """
    block = min(n, d)
    n_blocks = -(-n // block)
    k_q, k_norm = jax.random.split(key)

    def one_block(k):
        g = jax.random.normal(k, (d, block), jnp.float32)
        if d >= 2 * block:       # well conditioned: the same Q (diag R > 0) by CholeskyQR2
            return _cholesky_qr2(g).T
        q, r = _qr_reduced(g)
        q = q * jnp.where(jnp.diagonal(r) < 0, -1.0, 1.0)[None, :]
        return q.T

    rows = jax.vmap(one_block)(jax.random.split(k_q, n_blocks)).reshape(n_blocks * block, d)[:n]
    norms = jnp.linalg.norm(jax.random.normal(k_norm, (n, d), jnp.float32), axis=1)
    return rows * norms[:, None]


def gaussian_directions(key, n: int, d: int) -> jax.Array:
    return jax.random.normal(key, (n, d), jnp.float32)


# ------------------------------------------------------------------ ranking and step
def rank_scores(r_plus, r_minus, ranking: str):
    """The score elites are picked by (higher is better)."""
    if ranking == "abs_diff":
        return jnp.abs(r_plus - r_minus)
    if ranking == "diff":
        return r_plus - r_minus
    if ranking == "max":
        return jnp.maximum(r_plus, r_minus)
    raise ValueError(f"ranking must be one of {RANKINGS}, got {ranking!r}")


class StepInfo(NamedTuple):
    elites: jax.Array       # (k,) indices of the elite directions
    elite_valid: jax.Array  # (k,) which of them count (valid directions)
    sigma_r: jax.Array      # std of the 2k elite rewards
    n_used: jax.Array       # number of elites used
    step: jax.Array         # (d,) parameter change


def es_step(deltas, r_plus, r_minus, valid, *, step_size, n_elites, ranking):
    """theta change alpha / (k sigma_R) sum_elites (R+ - R-) delta (seed 000 Eq. 3, ARS V2-t).

    Invalid directions (faulted or non-finite) are never elites; if fewer than k are valid, the
    valid ones are used and k counts only them. sigma_R is the std of the elites' R+ and R-:
    dividing by it is the reward normalization of ARS (seed 000 App. B cites it as [68]), so the
    step is invariant to the scale of the reward.
    """
    valid = valid & jnp.isfinite(r_plus) & jnp.isfinite(r_minus)
    r_plus = jnp.where(valid, r_plus, 0.0)
    r_minus = jnp.where(valid, r_minus, 0.0)
    score = jnp.where(valid, rank_scores(r_plus, r_minus, ranking), -jnp.inf)
    _, elites = jax.lax.top_k(score, n_elites)
    used = valid[elites].astype(jnp.float32)
    n_used = used.sum()
    both = jnp.concatenate([r_plus[elites], r_minus[elites]])
    w2 = jnp.concatenate([used, used])
    mean = (w2 * both).sum() / jnp.maximum(w2.sum(), 1.0)
    sigma_r = jnp.sqrt((w2 * (both - mean) ** 2).sum() / jnp.maximum(w2.sum(), 1.0))
    # Equal elite rewards give a zero difference anyway; guard the division, not the update.
    sigma_r_safe = jnp.where(sigma_r > 1e-8, sigma_r, 1.0)
    weights = used * (r_plus[elites] - r_minus[elites])
    step = step_size / (jnp.maximum(n_used, 1.0) * sigma_r_safe) * (weights @ deltas[elites])
    return StepInfo(elites, used > 0, sigma_r, n_used, step)


# ------------------------------------------------------------------ evosax-style strategy
@struct.dataclass
class ESState:
    theta: jax.Array        # (d,) current parameters
    obs_norm: ObsNorm       # running observation statistics (frozen within an update)
    deltas: jax.Array       # (N, d) directions of the last ask (unit-sigma)
    update: jax.Array       # int32, updates done


class Strategy:
    """BGS or ARS by its config; every method is pure (state in, state out)."""

    def __init__(self, cfg: ESConfig):
        self.cfg = cfg.resolved()

    def init(self, key, theta, obs_channels: int = 1) -> ESState:
        del key  # the initial parameters come from the policy init
        theta = jnp.asarray(theta, jnp.float32)
        return ESState(theta, ObsNorm.create(obs_channels),
                       jnp.zeros((self.cfg.n_directions, theta.shape[0]), jnp.float32),
                       jnp.zeros((), jnp.int32))

    def ask(self, state: ESState, key) -> tuple[ESState, jax.Array]:
        """New directions; returns (state, perturbations (N, d)); candidates are theta +- pert."""
        d = state.theta.shape[0]
        make = orthogonal_directions if self.cfg.orthogonal else gaussian_directions
        deltas = make(key, self.cfg.n_directions, d)
        return state.replace(deltas=deltas), self.cfg.sigma * deltas

    def tell(self, state: ESState, r_plus, r_minus, valid=None) -> ESState:
        """Update theta from repeat-averaged rewards (N,) of theta + pert and theta - pert."""
        return self.tell_info(state, r_plus, r_minus, valid)[0]

    def tell_info(self, state, r_plus, r_minus, valid=None):
        if valid is None or not self.cfg.filter_faults:
            valid = jnp.ones_like(r_plus, dtype=bool) if valid is None else jnp.ones_like(valid)
        info = es_step(state.deltas, r_plus, r_minus, valid, step_size=self.cfg.step_size,
                       n_elites=self.cfg.n_elites, ranking=self.cfg.ranking)
        return state.replace(theta=state.theta + info.step, update=state.update + 1), info


# ------------------------------------------------------------------ rollouts
@dataclasses.dataclass(frozen=True)
class EnvKeys:
    """Names of the env's per-step metrics the learner reads (env contract: State.metrics)."""

    fault: str = "physics_fault"
    sparse_reward: str = "sparse_reward"


class Rollout(NamedTuple):
    ret: jax.Array          # () sum of training rewards until done
    sparse_ret: jax.Array   # () sum of the sparse (C.1) reward until done
    faulted: jax.Array      # () bool: physics fault or non-finite state while alive
    steps: jax.Array        # () env steps while alive
    moments: ObsMoments     # observation moments while alive (for ObsNorm)


def _episode(env, policy: FlatPolicy, action_scale, obs_clip: float, use_obs_norm: bool, keys: EnvKeys,
             env_for: Callable | None = None):
    """(start(key, params) -> carry, body(theta, obs_norm, carry) -> carry) of one masked episode.

    `env_for(params)`: the env an episode with those (per-episode) params resets in, e.g. one
    player's throw boxes (ttjax.trainers.rally.build_player_batch); steps are `env`'s. Without it
    every episode resets in `env` and params is None.
    """
    action_scale = jnp.asarray(action_scale, jnp.float32)
    channels = policy.obs_shape[-1]
    # `alive` masks everything a finished episode would add, so an env's step without its
    # absorbing freeze (a select of the whole state per step) serves, where the env has one.
    env_step = getattr(env, "step_unfrozen", env.step)

    def start(key, params=None):
        z = jnp.zeros((), jnp.float32)
        e = env if env_for is None or params is None else env_for(params)
        return (e.reset(key), z, z, jnp.ones((), jnp.float32), jnp.zeros((), bool), z, ObsMoments.zeros(channels))

    def body(theta, obs_norm: ObsNorm, carry):
        state, ret, sparse, alive, faulted, steps, moments = carry
        obs = state.obs
        obs_ok = jnp.all(jnp.isfinite(obs))
        moments = moments.add(obs, obs_norm.mean, alive * obs_ok)
        x = obs_norm.normalize(obs, obs_clip) if use_obs_norm else obs
        action = policy.apply(theta, jnp.where(obs_ok, x, 0.0), action_scale)
        nxt = env_step(state, action)
        reward = jnp.asarray(nxt.reward, jnp.float32)
        fault = (jnp.asarray(nxt.metrics.get(keys.fault, 0.0)) > 0) | ~jnp.isfinite(reward) \
            | ~jnp.all(jnp.isfinite(nxt.obs))
        sparse_r = jnp.asarray(nxt.metrics.get(keys.sparse_reward, 0.0), jnp.float32)
        ret = ret + alive * jnp.where(jnp.isfinite(reward), reward, 0.0)
        sparse = sparse + alive * jnp.where(jnp.isfinite(sparse_r), sparse_r, 0.0)
        faulted = faulted | ((alive > 0) & fault)
        steps = steps + alive
        alive = alive * (1.0 - jnp.asarray(nxt.done, jnp.float32))
        return (nxt, ret, sparse, alive, faulted, steps, moments)

    return start, body


def make_rollout(env, policy: FlatPolicy, horizon: int, action_scale, obs_clip: float,
                 use_obs_norm: bool, keys: EnvKeys = EnvKeys(), env_for: Callable | None = None) -> Callable:
    """rollout(theta, obs_norm, key, params=None) -> Rollout: one episode of at most `horizon` steps
    (`params`: its env's, see `_episode`).

    Under vmap the loop runs until the last episode of the batch is done (or the horizon); a
    lane that is done steps on (by the env's `step_unfrozen` where it has one) and `alive` masks
    it, so returns, faults and statistics count its episode only.
    """
    start, body = _episode(env, policy, action_scale, obs_clip, use_obs_norm, keys, env_for)

    def rollout(theta, obs_norm: ObsNorm, key, params=None) -> Rollout:
        init = start(key, params)
        # A while loop stops once every episode of the (vmapped) batch is done, instead of
        # stepping finished episodes to the horizon; what it returns equals the masked scan's.
        _, (_, ret, sparse, _, faulted, steps, moments) = jax.lax.while_loop(
            lambda c: (c[0] < horizon) & (c[1][3] > 0),
            lambda c: (c[0] + 1, body(theta, obs_norm, c[1])),
            batching.batched_like(key, (jnp.zeros((), jnp.int32), init)))
        return Rollout(ret, sparse, faulted, steps, moments)

    return rollout


def compact_stages(b: int, fraction: int = _SPEED.compact_fraction, stages: int = _SPEED.compact_stages,
                   more_above: float = _SPEED.compact_more_above) -> list[int]:
    """Batch sizes the compaction plays a batch of `b` episodes in: b, ceil(b / f), ... (`stages`
    compactions, more while the last stage holds at least `more_above` episodes, fewer where a
    stage would hold a single episode)."""
    sizes = [b]
    while (len(sizes) <= stages or sizes[-1] >= more_above) and fraction > 1 and sizes[-1] > 1:
        sizes.append(-(-sizes[-1] // fraction))
    return sizes


def make_batch_rollout(env, policy: FlatPolicy, horizon: int, action_scale, obs_clip: float,
                       use_obs_norm: bool, keys: EnvKeys = EnvKeys(), min_batch: float = _SPEED.compact_min_batch,
                       fraction: int = _SPEED.compact_fraction, stages: int = _SPEED.compact_stages,
                       group: int = 1, per_episode: bool = False, env_for: Callable | None = None,
                       more_above: float = _SPEED.compact_more_above) -> Callable:
    """rollouts(thetas (B, d), obs_norm, keys (B,), params=None) -> Rollout (B,): `make_rollout`
    over a batch, compacted as its episodes end: the same returns, faults and steps (observation
    moments to float round-off: other compiled loops sum them).

    `per_episode`: obs_norm (and `params`, for `env_for`) come with a leading axis B, one per
    episode: the episodes of several runs (a sweep's seeds x players, `make_lanes_update`) in
    one batch, so one compaction serves them all and no loop runs under a batched predicate.

    Episodes end at different steps (the rally env's mean is ~70 of at most 200; the longest of
    6000 ran 115-150), and a vmapped loop steps every lane until the last one is done. Here a batch
    steps only until at most 1 / `fraction` of its episodes are still playing; those are gathered
    (alive first, a fixed size) and go on in a batch of that size, `stages` times (the last batch
    plays to the end); each stage's episodes are scattered back. Finished lanes are masked in every
    loop, as in the plain vmap. Each stage is one more compiled env step: on the CPU (2-core VM,
    paper-size update, back to back) one compaction at 1/8 took 28.7 s per update (compile 71 s),
    two at 1/4 28.1 s (88 s), six halvings 25.5 s (164 s); session 17's plain vmap took 21.7 / 14.8 s
    against 11.3 / 9.6 s for one compaction on a faster VM.
    Batches under `min_batch` (CPU tests, small runs) run the plain vmap. The defaults are
    ESSpeed's (make_update and make_lanes_update pass the config's `speed`).

    `group`: the rows of `thetas` come in runs of `group` equal rows (the m repeats of one
    perturbed policy). The first stage then steps the batch as (B / group, group) episodes, the
    policy's weights batched over the B / group policies only, so each is read once per step for
    its group (per-episode weights make every conv a tiny batched GEMM per episode). Later stages
    hold episodes of any group and take per-episode weights.
    """
    start, body = _episode(env, policy, action_scale, obs_clip, use_obs_norm, keys, env_for)
    rollout = make_rollout(env, policy, horizon, action_scale, obs_clip, use_obs_norm, keys, env_for)
    ax = 0 if per_episode else None
    step = jax.vmap(body, in_axes=(0, ax, 0))
    grouped_step = jax.vmap(jax.vmap(body, in_axes=(None, None, 0)), in_axes=(0, ax, 0))

    def run(t, thetas, obs_norm, carry, limit, step=step):
        def cond(c):
            return (c[0] < horizon) & (jnp.sum(c[1][3] > 0) > limit)

        return jax.lax.while_loop(cond, lambda c: (c[0] + 1, step(thetas, obs_norm, c[1])), (t, carry))

    def run_grouped(t, thetas, obs_norm, carry, limit):
        b = thetas.shape[0]
        split = lambda x: x.reshape((b // group, group) + x.shape[1:])
        first = lambda x: split(x)[:, 0]                 # one row per group
        t, carry = run(t, first(thetas), jax.tree.map(first, obs_norm) if per_episode else obs_norm,
                       jax.tree.map(split, carry), limit, step=grouped_step)
        return t, jax.tree.map(lambda x: x.reshape((b,) + x.shape[2:]), carry)

    def rollouts(thetas, obs_norm: ObsNorm, ep_keys, params=None) -> Rollout:
        b = thetas.shape[0]
        if b < min_batch:
            return jax.vmap(rollout, in_axes=(0, ax, 0, 0))(thetas, obs_norm, ep_keys, params)
        sizes = compact_stages(b, fraction, stages, more_above)
        t, carry = batching.batched_like(ep_keys[0], (jnp.zeros((), jnp.int32), jax.vmap(start)(ep_keys, params)))
        full, where = carry, jnp.arange(b)           # every episode's state; the stage's rows in it
        for k, size in enumerate(sizes):
            nxt = sizes[k + 1] if k + 1 < len(sizes) else 0
            grouped = k == 0 and group > 1 and b % group == 0
            t, carry = (run_grouped if grouped else run)(t, thetas, obs_norm, carry, nxt)
            full = jax.tree.map(lambda x, y: x.at[where].set(y), full, carry)
            if not nxt:
                break
            order = jnp.argsort(carry[3] <= 0, stable=True)[:nxt]     # every episode still playing
            where, thetas = where[order], thetas[order]
            if per_episode:
                obs_norm = jax.tree.map(lambda x: x[order], obs_norm)
            carry = jax.tree.map(lambda x: x[order], carry)
        _, ret, sparse, _, faulted, steps, moments = full
        return Rollout(ret, sparse, faulted, steps, moments)

    return rollouts


def _compaction(speed: ESSpeed, n_repeats: int, mesh=None) -> dict:
    """make_batch_rollout's compaction keywords from an ESSpeed: over a mesh each device's directions
    play in the plain vmap (a compaction would gather across devices)."""
    never = lambda x: math.inf if x is None else x    # noqa: E731  (null: JSON's inf)
    return dict(min_batch=never(speed.compact_min_batch) if mesh is None else math.inf,
                fraction=speed.compact_fraction, stages=speed.compact_stages,
                group=n_repeats if speed.compact_group else 1, more_above=never(speed.compact_more_above))


def _sum_moments(m: ObsMoments, weight) -> ObsMoments:
    w = weight.astype(jnp.float32)
    return ObsMoments((m.count * w).sum(), (m.sum * w[..., None]).reshape(-1, m.sum.shape[-1]).sum(0),
                      (m.sumsq * w[..., None]).reshape(-1, m.sumsq.shape[-1]).sum(0))


def _update_parts(cfg: ESConfig, strategy: "Strategy"):
    """(prepare, finish) of one update, around its N x 2 x m rollouts (make_update, make_lanes_update).

    prepare(state, seed_key) -> (state after ask, thetas (N 2 m, d), env keys (N 2 m,)), rows
    direction-major, then sign, then repeat (so a mesh splits them by direction and the m repeats
    of one perturbation are adjacent rows); finish(asked state, Rollout (N 2 m,)) -> (state, metrics).
    """
    n, m = cfg.n_directions, cfg.n_repeats
    signs = jnp.array([1.0, -1.0], jnp.float32)

    def prepare(state: ESState, seed_key):
        k_dir, k_env = jax.random.split(jax.random.fold_in(seed_key, state.update))
        state, pert = strategy.ask(state, k_dir)
        if cfg.common_env_keys:  # + and - of one repeat face the same throw: a paired difference
            env_keys = jax.random.split(k_env, n * m).reshape(n, 1, m, -1)
            env_keys = jnp.broadcast_to(env_keys, (n, 2, m, env_keys.shape[-1]))
        else:
            env_keys = jax.random.split(k_env, n * 2 * m).reshape(n, 2, m, -1)
        # All N x 2 x m rollouts under one flat vmap: nested vmaps give the same numbers but trace
        # the episode's while loop once per level, and tracing it is most of the update's compile
        # time on CPU.
        thetas = state.theta + signs[None, :, None] * pert[:, None, :]             # (N, 2, d)
        thetas = jnp.broadcast_to(thetas[:, :, None], (n, 2, m, thetas.shape[-1])).reshape(n * 2 * m, -1)
        return state, thetas, env_keys.reshape(n * 2 * m, env_keys.shape[-1])

    def finish(state: ESState, res: Rollout):
        res = jax.tree.map(lambda x: x.reshape((n, 2, m) + x.shape[1:]), res)
        direction_faulted = res.faulted.any(axis=(1, 2))
        mean_ret = res.ret.mean(axis=2)
        new_state, info = strategy.tell_info(state, mean_ret[:, 0], mean_ret[:, 1], ~direction_faulted)
        if cfg.obs_norm:
            rollout_ok = ~res.faulted if cfg.filter_faults else jnp.ones_like(res.faulted)
            new_state = new_state.replace(obs_norm=merge_moments(state.obs_norm,
                                                                 _sum_moments(res.moments, rollout_ok)))
        finite = jnp.isfinite(res.ret)
        metrics = {
            "return_mean": jnp.where(finite, res.ret, 0.0).sum() / jnp.maximum(finite.sum(), 1),
            "return_max": jnp.max(jnp.where(finite, res.ret, -jnp.inf)),
            "sparse_mean": res.sparse_ret.mean(),
            "fault_frac": direction_faulted.mean(),
            "elites_used": info.n_used,
            "sigma_r": info.sigma_r,
            "step_norm": jnp.linalg.norm(info.step),
            "theta_norm": jnp.linalg.norm(new_state.theta),
            "episode_steps": res.steps.mean(),
            # The longest episode: how many steps the batch's while loop ran.
            "episode_steps_max": res.steps.max(),
        }
        return new_state, metrics

    return prepare, finish


def make_update(env, policy: FlatPolicy, cfg: ESConfig, action_scale, obs_clip: float = 5.0,
                keys: EnvKeys = EnvKeys(), mesh=None) -> Callable:
    """update(state, seed_key) -> (state, metrics): ask, N x 2 x m rollouts, tell, obs stats.

    The update's randomness is fold_in(seed_key, state.update), so a resumed run draws the same
    directions and throws as an uninterrupted one. The observation statistics are merged after
    tell: every rollout of one update (both signs) saw the same normalization.

    `mesh` (ttjax.distributed): the N directions' rollouts are split over its devices and their
    results all-gathered before ranking and tell, so the update is the single-device one.
    Several runs on one device: `make_lanes_update` (one batch for all) rather than a vmap of this.
    """
    cfg = cfg.resolved()
    distributed.check_divisible(cfg.n_directions, mesh, "learner.n_directions")
    prepare, finish = _update_parts(cfg, Strategy(cfg))
    # One device: the batch is compacted as episodes end. Over a mesh each device's directions
    # play in the plain vmap (a compaction would gather across devices).
    batch_rollout = make_batch_rollout(env, policy, cfg.horizon, action_scale, obs_clip, cfg.obs_norm, keys,
                                       **_compaction(cfg.speed, cfg.n_repeats, mesh))

    def update(state: ESState, seed_key):
        state, thetas, flat_keys = prepare(state, seed_key)
        thetas, flat_keys = distributed.shard_leading((thetas, flat_keys), mesh)
        res = distributed.replicate(batch_rollout(thetas, state.obs_norm, flat_keys), mesh)
        return finish(state, res)

    return update


def make_lanes_update(env, policy: FlatPolicy, cfg: ESConfig, action_scale, obs_clip: float = 5.0,
                      keys: EnvKeys = EnvKeys(), env_for: Callable | None = None, lane_params=None) -> Callable:
    """update(states (L,), seed_keys (L,)) -> (states, metrics (L,)): L runs' updates (a sweep's
    seeds x players) on one device, their L x N x 2 x m episodes played as one batch.

    Per lane the numbers are `jax.vmap(make_update(...))`'s (returns to float round-off: another
    compiled program), but the batch is compacted as a whole, and its while loops run on one
    scalar condition: a vmapped loop with a per-lane condition steps every lane until the last
    is done and selects every lane's whole carry at every step.

    `env_for(p)`, `lane_params` (leading axis L): lane l's episodes reset in `env_for(lane_params[l])`
    (players that differ in their throws); without them every lane plays `env`.
    """
    cfg = cfg.resolved()
    prepare, finish = _update_parts(cfg, Strategy(cfg))
    batch_rollout = make_batch_rollout(env, policy, cfg.horizon, action_scale, obs_clip, cfg.obs_norm, keys,
                                       per_episode=True, env_for=env_for if lane_params is not None else None,
                                       **_compaction(cfg.speed, cfg.n_repeats))

    def update(states: ESState, seed_keys):
        states, thetas, flat_keys = jax.vmap(prepare)(states, seed_keys)
        lanes, per_lane = thetas.shape[:2]
        flat = lambda x: x.reshape((lanes * per_lane,) + x.shape[2:])
        spread = lambda x: flat(jnp.broadcast_to(x[:, None], (lanes, per_lane) + x.shape[1:]))
        params = None if lane_params is None else jax.tree.map(spread, lane_params)
        res = batch_rollout(flat(thetas), jax.tree.map(spread, states.obs_norm), flat(flat_keys), params)
        res = jax.tree.map(lambda x: x.reshape((lanes, per_lane) + x.shape[1:]), res)
        return jax.vmap(finish)(states, res)

    return update


def make_evaluate(env, policy: FlatPolicy, horizon: int, action_scale, n_episodes: int,
                  obs_clip: float = 5.0, use_obs_norm: bool = True, keys: EnvKeys = EnvKeys()):
    """evaluate(theta, obs_norm, key) -> dict over `n_episodes` unperturbed episodes.

    Sparse reward of seed 000 C.1 per episode: +1 hit, +1 more if it lands on the opponent
    side, -2 for a fault, so hit = sparse >= 1, returned = sparse >= 2 (faults count as misses).
    """
    rollout = make_rollout(env, policy, horizon, action_scale, obs_clip, use_obs_norm, keys)

    def evaluate(theta, obs_norm, key):
        res = jax.vmap(rollout, in_axes=(None, None, 0))(theta, obs_norm, jax.random.split(key, n_episodes))
        sparse = jnp.where(res.faulted, -2.0, res.sparse_ret)
        return {"mean_return": res.ret.mean(), "mean_sparse_reward": sparse.mean(),
                "hit_rate": (sparse >= 1.0).mean(), "return_rate": (sparse >= 2.0).mean(),
                "fault_rate": res.faulted.mean(), "episode_steps": res.steps.mean()}

    return evaluate
