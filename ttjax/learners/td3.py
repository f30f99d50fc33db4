"""DDPG / TD3 for one-step (bandit) tasks, with argmax exploration and the 3-D Q-value of seed 001.

`make_train(config, env, eval_env)(key)` runs a whole training (epochs x episodes, replay buffer,
per-epoch evaluation) as one `lax.scan`, so `jax.jit` compiles it whole and `jax.vmap` runs seeds.

Seed 001 Sec. 3.2 and Algorithm 1: the task is a bandit (one step, no next state), so a critic's
regression target is the reward itself (Eq. 8); with `vector_q` the critic has one output per
reward component (the 3-D Q) and the actor maximises ||Q|| (Eq. 9). Argmax exploration (Eq. 10)
draws several noisy actions and keeps the one whose Q scores highest. The TD3 backbone keeps two
critics and reads, per sample, the one whose Q scores lower (Eq. 15; for a 1-D Q that is TD3's
clipped double-Q minimum), and updates the actor every `policy_delay` critic updates.

"Score" of a Q: its Euclidean norm for a vector Q (Eq. 9, 10, 15; by default of its positive
part, `nonnegative_score`, since every reward component is >= 0), the value itself for a scalar
Q (so the 1-D baselines are plain DDPG/TD3: maximise Q, clip to the smaller twin).

Update schedule as Spinning Up (the seed's library) runs it: `update_every` episodes are played
with the current actor, then `update_every` gradient updates are made; none before
`update_after` episodes.
"""

from __future__ import annotations

import dataclasses
import functools
from importlib import resources
from typing import Any, Callable

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
import yaml
from flax import struct

from ttjax.config import bounded, choice


@functools.lru_cache(maxsize=1)
def _table3() -> dict:
    """Seed 001 Table 3 (and the Sec. 4.1 noise/buffer) from ttjax/data/stroke_tables.yaml."""
    text = resources.files("ttjax").joinpath("data/stroke_tables.yaml").read_text()
    return yaml.safe_load(text)["table3_hyperparameters"]


def _t3(column: str, key: str):
    return _table3()[column][key]


def _t3top(key: str):
    return _table3()[key]


@dataclasses.dataclass(frozen=True)
class TD3Config:
    """One learner of the DDPG/TD3 family; defaults are seed 001 Table 3, training column."""

    backbone: str = choice("td3", "ddpg", "td3", doc="ddpg: one critic; td3: twin critics (Eq. 15) + delayed actor")
    argmax: bool = True                       # Eq. 10 exploration; False: a single noisy action
    vector_q: bool = True                     # 3-D Q on the reward vector (Eq. 14); False: 1-D Q (Eq. 20)
    hidden: tuple[int, ...] = tuple(_t3top("layers")[:-1])
    batch_size: int = bounded(_t3("training", "batch_size"), lo=1)
    epochs: int = bounded(_t3("training", "epochs"), lo=1)
    episodes_per_epoch: int = bounded(_t3("training", "episodes_per_epoch"), lo=1)
    learning_rate: float = bounded(_t3("training", "learning_rate"), lo=0.0, lo_open=True)
    buffer_size: int = bounded(_t3top("replay_buffer_size"), lo=1)
    noise_std: float = bounded(_t3top("action_noise_std"), lo=0.0)
    eval_episodes: int = bounded(_t3top("evaluation_episodes"), lo=1)
    # Not fixed by the seed (each is a choice, kept configurable):
    argmax_samples: int = bounded(16, lo=1, doc="noisy candidates per argmax draw (Eq. 10)")
    update_every: int = bounded(50, lo=1, doc="Spinning Up default: play this many, then as many updates")
    update_after: int = bounded(1000, lo=0, doc="Spinning Up default: episodes before the first update")
    updates_per_episode: float = bounded(1.0, lo=0.0, lo_open=True, doc="gradient updates per played episode")
    policy_delay: int = bounded(2, lo=1, doc="TD3: critic updates per actor update (DDPG: always 1)")
    start_episodes: int = bounded(0, lo=0, doc="Spinning Up start_steps: uniform random actions for the first episodes")
    # Eq. 9/10/15 score a 3-D Q by ||Q||. Every reward component is >= 0 (Eq. 11-13: exp(-err),
    # 0 on failure), but a linear critic extrapolates below 0, and ||Q|| then rewards a large
    # NEGATIVE estimate as much as a large positive one: the actor ran to the action box's edges
    # (all long) in the first epochs. Scoring ||max(Q, 0)|| keeps the paper's norm on the
    # reachable values and removes that. False: the plain norm as printed.
    nonnegative_score: bool = True
    protocol: str = choice("training", "training", "retraining",
                           doc="retraining: batch, epochs, episodes/epoch, lr from Table 3's right column")

    def __post_init__(self):
        if self.protocol == "retraining":
            # Table 3 right column; updates start at once and follow every epoch's episodes.
            for key in ("batch_size", "epochs", "episodes_per_epoch", "learning_rate"):
                object.__setattr__(self, key, _t3("retraining", key))
            object.__setattr__(self, "update_after", 0)
            object.__setattr__(self, "update_every", self.episodes_per_epoch)
        if self.episodes_per_epoch % self.update_every and self.update_every % self.episodes_per_epoch:
            raise ValueError(f"episodes_per_epoch ({self.episodes_per_epoch}) and update_every "
                             f"({self.update_every}) must divide one another")

    @property
    def n_critics(self) -> int:
        return 2 if self.backbone == "td3" else 1

    @property
    def q_dim(self) -> int:
        return 3 if self.vector_q else 1

    @property
    def name(self) -> str:
        """The Table 4 row label."""
        return "+".join(["TD3" if self.backbone == "td3" else "DDPG"]
                        + (["argmax"] if self.argmax else []) + (["3D Q-value"] if self.vector_q else []))


# ------------------------------------------------------------------ networks
class MLP(nn.Module):
    """[hidden..., out] with relu; tanh output for the actor, linear for the critic (Table 3)."""

    hidden: tuple[int, ...]
    out: int
    tanh_out: bool

    @nn.compact
    def __call__(self, x):
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        x = nn.Dense(self.out)(x)
        return jnp.tanh(x) if self.tanh_out else x


def networks(config: TD3Config, action_size: int) -> tuple[MLP, MLP]:
    return (MLP(config.hidden, action_size, True), MLP(config.hidden, config.q_dim, False))


# ------------------------------------------------------------------ Q arithmetic (Eq. 9, 10, 15)
def q_score(q: jnp.ndarray, vector_q: bool, nonnegative: bool = False) -> jnp.ndarray:
    """How good a Q is: ||Q|| for the 3-D Q (Eq. 9; ||max(Q, 0)|| if `nonnegative`), Q itself
    for a 1-D Q. q: (..., q_dim)."""
    if not vector_q:
        return q[..., 0]
    q = jnp.maximum(q, 0.0) if nonnegative else q
    # the norm's gradient at Q = 0 (every component clipped) would be NaN
    return jnp.sqrt(jnp.sum(q * q, axis=-1) + 1e-12)


def twin_select(qs: jnp.ndarray, vector_q: bool, nonnegative: bool = False) -> jnp.ndarray:
    """Eq. 15: per sample, the critic whose Q scores lower. qs: (n_critics, ..., q_dim)."""
    if qs.shape[0] == 1:
        return qs[0]
    take_first = q_score(qs[0], vector_q, nonnegative) < q_score(qs[1], vector_q, nonnegative)
    return jnp.where(take_first[..., None], qs[0], qs[1])


def critic_q(critic: MLP, critic_params, obs, act) -> jnp.ndarray:
    """Every critic's Q for (obs, act): (n_critics, ..., q_dim); critic params are stacked."""
    x = jnp.concatenate([obs, act], axis=-1)
    return jax.vmap(lambda p: critic.apply(p, x))(critic_params)


def critic_loss(critic: MLP, critic_params, obs, act, reward) -> jnp.ndarray:
    """Eq. 8 / Algorithm 1 l. 11, summed over the critics: the target is the reward itself."""
    qs = critic_q(critic, critic_params, obs, act)
    return jnp.sum(jnp.mean(jnp.sum((qs - reward[None]) ** 2, axis=-1), axis=-1))


def actor_loss(actor: MLP, critic: MLP, actor_params, critic_params, obs, vector_q: bool,
               nonnegative: bool = False):
    """Eq. 9 / Algorithm 1 l. 15: minus the score of the Eq. 15 Q at the actor's action."""
    act = actor.apply(actor_params, obs)
    q = twin_select(critic_q(critic, critic_params, obs, act), vector_q, nonnegative)
    return -jnp.mean(q_score(q, vector_q, nonnegative))


def explore(actor: MLP, critic: MLP, actor_params, critic_params, obs, key, config: TD3Config):
    """One exploratory action for one observation, and the candidates it was chosen from.

    With `argmax`, Eq. 10: `argmax_samples` draws of mu(s) + N(0, noise_std), clipped to the
    action box, keep the one with the highest Q score (of the Eq. 15 Q). Without, one draw.
    Returns (action (A,), candidates (K, A), their scores (K,)).
    """
    mu = actor.apply(actor_params, obs)
    n = config.argmax_samples if config.argmax else 1
    noise = config.noise_std * jax.random.normal(key, (n,) + mu.shape)
    cands = jnp.clip(mu[None] + noise, -1.0, 1.0)
    q = twin_select(critic_q(critic, critic_params, jnp.broadcast_to(obs, (n,) + obs.shape), cands),
                    config.vector_q, config.nonnegative_score)
    scores = q_score(q, config.vector_q, config.nonnegative_score)
    return cands[jnp.argmax(scores)], cands, scores


# ------------------------------------------------------------------ agent state
@struct.dataclass
class Buffer:
    """A fixed-size ring of (obs, action, reward) transitions (a bandit has no next state)."""

    obs: jnp.ndarray
    act: jnp.ndarray
    rew: jnp.ndarray
    ptr: jnp.ndarray
    size: jnp.ndarray

    @classmethod
    def empty(cls, capacity, obs_size, act_size, q_dim):
        z = jnp.zeros
        return cls(z((capacity, obs_size)), z((capacity, act_size)), z((capacity, q_dim)),
                   jnp.int32(0), jnp.int32(0))

    def add(self, obs, act, rew):
        """Add a batch (n, ...) of transitions at the ring pointer."""
        cap = self.obs.shape[0]
        idx = (self.ptr + jnp.arange(obs.shape[0])) % cap
        return self.replace(obs=self.obs.at[idx].set(obs), act=self.act.at[idx].set(act),
                            rew=self.rew.at[idx].set(rew), ptr=(self.ptr + obs.shape[0]) % cap,
                            size=jnp.minimum(self.size + obs.shape[0], cap))

    def sample(self, key, batch_size):
        idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(self.size, 1))
        return self.obs[idx], self.act[idx], self.rew[idx]


@struct.dataclass
class AgentState:
    actor_params: Any
    critic_params: Any          # stacked over critics: leading axis n_critics
    actor_opt: Any
    critic_opt: Any
    buffer: Buffer
    updates: jnp.ndarray        # critic updates done
    episodes: jnp.ndarray       # episodes played


def _optimizers(config: TD3Config):
    return optax.adam(config.learning_rate), optax.adam(config.learning_rate)


def init(key, config: TD3Config, obs_size: int, action_size: int) -> AgentState:
    actor, critic = networks(config, action_size)
    ka, kc = jax.random.split(key)
    actor_params = actor.init(ka, jnp.zeros((obs_size,)))
    critic_params = jax.vmap(lambda k: critic.init(k, jnp.zeros((obs_size + action_size,))))(
        jax.random.split(kc, config.n_critics))
    aopt, copt = _optimizers(config)
    return AgentState(actor_params, critic_params, aopt.init(actor_params), copt.init(critic_params),
                      Buffer.empty(config.buffer_size, obs_size, action_size, config.q_dim),
                      jnp.int32(0), jnp.int32(0))


def _critic_step(state: AgentState, key, config: TD3Config, action_size: int):
    """One critic update (all critics) on a fresh minibatch; returns (state, obs of the batch, loss)."""
    _, critic = networks(config, action_size)
    _, copt = _optimizers(config)
    obs, act, rew = state.buffer.sample(key, config.batch_size)
    closs, cgrad = jax.value_and_grad(functools.partial(critic_loss, critic))(
        state.critic_params, obs, act, rew)
    cupd, copt_state = copt.update(cgrad, state.critic_opt, state.critic_params)
    critic_params = optax.apply_updates(state.critic_params, cupd)
    return state.replace(critic_params=critic_params, critic_opt=copt_state, updates=state.updates + 1), obs, closs


def _actor_step(state: AgentState, obs, config: TD3Config, action_size: int):
    """One actor update (Eq. 9 with the Eq. 15 Q of the current critics) on `obs`."""
    actor, critic = networks(config, action_size)
    aopt, _ = _optimizers(config)
    aloss, agrad = jax.value_and_grad(
        lambda p: actor_loss(actor, critic, p, state.critic_params, obs, config.vector_q,
                             config.nonnegative_score))(state.actor_params)
    aupd, aopt_state = aopt.update(agrad, state.actor_opt, state.actor_params)
    return state.replace(actor_params=optax.apply_updates(state.actor_params, aupd), actor_opt=aopt_state), aloss


def policy_delay(config: TD3Config) -> int:
    return config.policy_delay if config.backbone == "td3" else 1


def update(state: AgentState, key, config: TD3Config, action_size: int) -> tuple[AgentState, dict]:
    """One critic update (all critics) and, every `policy_delay` (TD3) updates, one actor update
    on the same minibatch, after the critic step. (Under `vmap` this `cond` has a batched
    predicate and runs both branches; `update_group` is what training scans.)"""
    new, obs, closs = _critic_step(state, key, config, action_size)

    def skip(s):
        return s, jnp.float32(jnp.nan)

    new, aloss = jax.lax.cond(state.updates % policy_delay(config) == 0,
                              lambda s: _actor_step(s, obs, config, action_size), skip, new)
    return new, {"critic_loss": closs, "actor_loss": aloss}


def update_group(state: AgentState, keys, config: TD3Config, action_size: int) -> tuple[AgentState, dict]:
    """`policy_delay` calls of `update` from an update count divisible by it, without a `cond`:
    critic, actor, critic, ... (the same arithmetic and keys as `update` one by one; `keys`:
    (policy_delay, 2)). The actor runs once per group, also under `vmap`."""
    closses = []
    aloss = jnp.float32(jnp.nan)
    for i in range(keys.shape[0]):
        state, obs, closs = _critic_step(state, keys[i], config, action_size)
        closses.append(closs)
        if i == 0:
            state, aloss = _actor_step(state, obs, config, action_size)
    return state, {"critic_loss": jnp.mean(jnp.stack(closses)), "actor_loss": aloss}


def act(state: AgentState, obs, config: TD3Config, action_size: int):
    """The deterministic policy mu(s) (evaluation)."""
    actor, _ = networks(config, action_size)
    return actor.apply(state.actor_params, obs)


def q_values(state: AgentState, obs, action, config: TD3Config, action_size: int):
    """The Eq. 15 Q of (obs, action) (Fig. 8's Q curves)."""
    _, critic = networks(config, action_size)
    return twin_select(critic_q(critic, state.critic_params, obs, action), config.vector_q,
                       config.nonnegative_score)


# ------------------------------------------------------------------ whole training
def _as_reward(reward, q_dim):
    return jnp.reshape(reward, reward.shape[:1] + (q_dim,))


def evaluate(state: AgentState, eval_states, env, config: TD3Config) -> dict:
    """Deterministic actions on pre-drawn evaluation episodes; means of every env metric + Q."""
    obs = eval_states.obs
    action = act(state, obs, config, env.action_size)
    out = jax.vmap(env.step)(eval_states, action)
    q = q_values(state, obs, action, config, env.action_size)
    metrics = {k: jnp.mean(v) for k, v in out.metrics.items()}
    for i in range(config.q_dim):
        metrics[f"q_{i}"] = jnp.mean(q[:, i])
    return metrics


def evaluation_states(env, key, n: int):
    """The fixed evaluation episodes: `env.evaluation_states(key, n)` where the env defines one
    (the stroke env: each pooled evaluation ball once), else n resets."""
    if hasattr(env, "evaluation_states"):
        return env.evaluation_states(key, n)
    return jax.vmap(env.reset)(jax.random.split(key, n))


def make_parts(config: TD3Config, env, eval_env=None, *, eval_key=None):
    """The pieces of `make_train`, for runs that checkpoint between blocks of epochs.

    Returns (start(key) -> (state, eval_states, epoch_keys), run_epochs(state, eval_states,
    epoch_keys, first_epoch=0) -> (state, per-epoch metrics)); `train` is
    `run_epochs(*start(key))`, and running the epoch keys in slices (each with its
    `first_epoch`) gives the same result as running them all at once. The schedule (updates
    from `update_after`, random actions before `start_episodes`) counts episodes from the
    start of the run, as `state.episodes` does from `init` and `for_retraining`.
    """
    eval_env = eval_env or env
    eval_key = jax.random.PRNGKey(0) if eval_key is None else eval_key
    A, q_dim = env.action_size, config.q_dim
    chunk = min(config.update_every, config.episodes_per_epoch)
    chunks_per_epoch = config.episodes_per_epoch // chunk
    updates_per_chunk = max(1, int(round(chunk * config.updates_per_episode)))
    actor, critic = networks(config, A)

    delay = policy_delay(config)
    grouped = updates_per_chunk % delay == 0

    def play_chunk(state, xs):
        # `index`: the chunk's number in the whole run, a counter that is NOT batched when
        # seeds are vmapped, so the `cond`s on it stay real branches (a predicate on the
        # per-seed `state.episodes` would run every update and then throw it away).
        key, index = xs
        k_reset, k_act, k_upd = jax.random.split(key, 3)
        env_states = jax.vmap(env.reset)(jax.random.split(k_reset, chunk))
        action, _, _ = jax.vmap(lambda o, k: explore(actor, critic, state.actor_params,
                                                     state.critic_params, o, k, config))(
            env_states.obs, jax.random.split(k_act, chunk))
        if config.start_episodes:
            # Spinning Up's start_steps: uniform random actions before the policy acts
            uniform = jax.random.uniform(jax.random.fold_in(k_act, 1), action.shape, minval=-1.0, maxval=1.0)
            action = jnp.where(index * chunk < config.start_episodes, uniform, action)
        out = jax.vmap(env.step)(env_states, action)
        rew = _as_reward(out.reward, q_dim)
        state = state.replace(buffer=state.buffer.add(env_states.obs, action, rew),
                              episodes=state.episodes + chunk)

        def do_updates(s):
            keys = jax.random.split(k_upd, updates_per_chunk)
            if grouped:
                s, logs = jax.lax.scan(lambda s, k: update_group(s, k, config, A), s,
                                       keys.reshape((updates_per_chunk // delay, delay) + keys.shape[1:]))
            else:
                s, logs = jax.lax.scan(lambda s, k: update(s, k, config, A), s, keys)
            return s, {"critic_loss": jnp.mean(logs["critic_loss"]),
                       "actor_loss": jnp.nanmean(logs["actor_loss"])}

        def no_updates(s):
            return s, {"critic_loss": jnp.float32(jnp.nan), "actor_loss": jnp.float32(jnp.nan)}

        played = (index + 1) * chunk   # episodes played after this chunk (runs start at 0)
        state, logs = jax.lax.cond(played > config.update_after, do_updates, no_updates, state)
        logs["train_reward"] = jnp.mean(jnp.sum(rew, axis=-1))
        logs["train_success"] = jnp.mean(out.metrics["success"]) if "success" in out.metrics else jnp.nan
        return state, logs

    def epoch(carry, xs):
        state, eval_states = carry
        key, index = xs
        chunk_index = index * chunks_per_epoch + jnp.arange(chunks_per_epoch, dtype=jnp.int32)
        state, logs = jax.lax.scan(play_chunk, state, (jax.random.split(key, chunks_per_epoch), chunk_index))
        row = {k: jnp.nanmean(v) for k, v in logs.items()}
        row.update({f"eval_{k}": v for k, v in evaluate(state, eval_states, eval_env, config).items()})
        row["episodes"], row["updates"] = state.episodes, state.updates
        return (state, eval_states), row

    def start(key, init_state: AgentState | None = None):
        k_init, k_run = jax.random.split(key)
        state = init(k_init, config, env.observation_size, A) if init_state is None else init_state
        eval_states = evaluation_states(eval_env, eval_key, config.eval_episodes)
        return state, eval_states, jax.random.split(k_run, config.epochs)

    def run_epochs(state, eval_states, epoch_keys, first_epoch=0):
        """`first_epoch`: the number of the first of these epochs in the run (a block after
        a checkpoint); keep it unbatched under `vmap` (in_axes None)."""
        index = jnp.asarray(first_epoch, jnp.int32) + jnp.arange(epoch_keys.shape[0], dtype=jnp.int32)
        (state, _), rows = jax.lax.scan(epoch, (state, eval_states), (epoch_keys, index))
        return state, rows

    return start, run_epochs


def make_train(config: TD3Config, env, eval_env=None, *, eval_key=None,
               init_state: AgentState | None = None) -> Callable:
    """`train(key) -> (AgentState, per-epoch metrics)`; jit it whole, vmap it over keys.

    env: a one-step env (`reset(key) -> State`, `step(state, action) -> State` with `obs`,
    `reward` of shape (q_dim,) or (), `metrics` a dict of scalars). eval_env (default env) is
    reset on `config.eval_episodes` keys drawn from `eval_key` (default PRNGKey(0)), the same
    episodes for every epoch, seed and algorithm: the seed's fixed 1000-ball evaluation set.
    init_state: start from a trained agent (retraining) instead of a fresh one.
    """
    start, run_epochs = make_parts(config, env, eval_env, eval_key=eval_key)

    def train(key):
        return run_epochs(*start(key, init_state))

    return train


def for_retraining(state: AgentState, config: TD3Config) -> AgentState:
    """A pretrained agent readied for retraining (seed 001 Sec. 4.3): same networks, an empty
    buffer (only data of the new racket), fresh Adam moments at the retraining rate, counters 0."""
    aopt, copt = _optimizers(config)
    obs_size, act_size = state.buffer.obs.shape[-1], state.buffer.act.shape[-1]
    return state.replace(
        actor_opt=aopt.init(state.actor_params), critic_opt=copt.init(state.critic_params),
        buffer=Buffer.empty(config.buffer_size, obs_size, act_size, config.q_dim),
        updates=jnp.int32(0), episodes=jnp.int32(0))
