"""Warm start for the rally policy: imitate the scripted hitter (ttjax/scripted.py), then let BGS
take over from the imitated weights (`init_from:` in a rally config).

Why: seed 000 trains the 976-parameter CNN from scratch for 30k-45k BGS updates (App. C); a
user with one GPU-hour does not have that budget, and a policy that never touches the ball
gets no signal from the hit terms. The scripted controller hits most S2R-Oracle throws, so
its behaviour is a cheap prior. This is not in the seed: the seed's from-scratch path stays
the default, and every run that used a warm start says so in its summary (`init_from`).

Method: DAgger (Ross et al. 2011) with DART-style noise (Laskey et al. 2017). Round 0 rolls
out the expert with Gaussian noise on its commands, so the data covers the states a slightly
wrong policy visits; each later round rolls out a mixture (the expert's command with
probability beta, else the current policy's), always recording the expert's command for the
visited state (the scripted action is a function of the state and the throw's plan, so any
state can be labelled). The policy is fitted by Adam on the mean squared error of the
normalised command (command / qd_max, the tanh output's range) over all rounds' data.
The observation normaliser is the moments of the latest round's states (those the policy
itself visits, mostly), in the ObsNorm the ES update keeps refining.

Everything on the hot path is `jit(vmap(lax.scan))`: episodes are vmapped, steps scanned,
minibatch steps scanned. Rounds are the only Python loop.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ttjax import batching, config, policies, scripted
from ttjax.runs import Progress


@dataclasses.dataclass(frozen=True)
class PretrainConfig:
    """The `pretrain:` section of a rally config (used by `ttjax pretrain`)."""

    rounds: int = config.bounded(4, lo=1, hi=100, doc="DAgger rounds (round 0: the noisy expert alone)")
    episodes: int = config.bounded(256, lo=1, doc="episodes collected per round")
    noise: float = config.bounded(0.1, lo=0.0, hi=2.0, doc="std of command noise, in units of qd_max")
    beta0: float = config.bounded(0.5, lo=0.0, hi=1.0, doc="expert share of commands in round 1")
    beta_decay: float = config.bounded(0.5, lo=0.0, hi=1.0, doc="beta of round k = beta0 * decay^(k-1)")
    fit_steps: int = config.bounded(2000, lo=1, doc="Adam steps per round")
    batch: int = config.bounded(1024, lo=1, doc="samples per Adam step")
    learning_rate: float = config.bounded(3e-3, lo=0.0, lo_open=True)
    eval_episodes: int = config.bounded(256, lo=1, doc="episodes of the per-round evaluation")
    seed: int = config.bounded(0, lo=0)


def make_collect(env, fp: policies.FlatPolicy, horizon: int, action_scale, obs_clip: float):
    """collect(theta, norm, key, beta, noise) over a batch of keys ->
    (obs (E, T, 8, 11), expert command (E, T, 8), alive (E, T), hit (E,), valid (E,))."""
    scale = jnp.asarray(action_scale, jnp.float32)

    def episode(theta, norm, key, beta, noise):
        k_reset, k_run = jax.random.split(key)
        s = env.reset(k_reset)
        plan = scripted.plan(env, s.info["throw"])

        def body(carry, k):
            s, alive, hit = carry
            expert = scripted.action(env, s, plan)
            own = fp.apply(theta, norm.normalize(s.obs, obs_clip), scale)
            k_mix, k_noise = jax.random.split(k)
            a = jnp.where(jax.random.uniform(k_mix) < beta, expert, own)
            a = a + noise * scale * jax.random.normal(k_noise, a.shape)
            nxt = env.step(s, jnp.clip(a, -scale, scale))
            hit = hit | ((alive > 0) & (nxt.metrics["hit"] > 0))
            return (nxt, alive * (1.0 - nxt.done), hit), (s.obs, expert, alive)

        init = (s, jnp.ones((), jnp.float32), jnp.zeros((), bool))
        (_, _, hit), (obs, expert, alive) = jax.lax.scan(body, batching.batched_like(key, init),
                                                         jax.random.split(k_run, horizon))
        return obs, expert, alive, hit, s.info["throw"].valid

    return jax.jit(jax.vmap(episode, in_axes=(None, None, 0, None, None)))


def norm_from_data(obs: np.ndarray, weight: np.ndarray) -> policies.ObsNorm:
    """ObsNorm of the rows (frames) of obs (N, T, C) weighted 0/1 by weight (N,)."""
    rows = obs[weight > 0].reshape(-1, obs.shape[-1]).astype(np.float64)
    n = rows.shape[0]
    mean = rows.mean(0)
    m2 = ((rows - mean) ** 2).sum(0)
    return policies.ObsNorm(jnp.asarray(float(n), jnp.float32), jnp.asarray(mean, jnp.float32),
                            jnp.asarray(m2, jnp.float32))


def make_fit(fp: policies.FlatPolicy, action_scale, obs_clip: float, steps: int, batch: int, lr: float):
    """fit(theta, norm, obs (N, T, C), target (N, A), key) -> (theta, final loss): `steps` Adam
    steps on minibatches drawn with replacement, one lax.scan."""
    scale = jnp.asarray(action_scale, jnp.float32)
    opt = optax.adam(lr)

    def loss_fn(theta, norm, obs, target):
        pred = jax.vmap(lambda o: fp.apply(theta, norm.normalize(o, obs_clip), scale))(obs)
        return jnp.mean(((pred - target) / scale) ** 2)

    @jax.jit
    def fit(theta, norm, obs, target, key):
        n = obs.shape[0]

        def step(carry, k):
            theta, opt_state = carry
            idx = jax.random.randint(k, (batch,), 0, n)
            loss, g = jax.value_and_grad(loss_fn)(theta, norm, obs[idx], target[idx])
            upd, opt_state = opt.update(g, opt_state, theta)
            return (optax.apply_updates(theta, upd), opt_state), loss

        (theta, _), losses = jax.lax.scan(step, (theta, opt.init(theta)), jax.random.split(key, steps))
        return theta, losses[-max(1, steps // 20):].mean()

    return fit


def run(pcfg: PretrainConfig, env, fp: policies.FlatPolicy, theta0, horizon: int, action_scale,
        obs_clip: float, evaluate, log=None):
    """DAgger rounds; returns (theta, ObsNorm, history list of per-round dicts).

    `evaluate(theta, norm, key) -> dict` is the C.1 evaluation of the trainer (hit_rate, ...);
    `log(row)` receives each round's row.
    """
    collect = make_collect(env, fp, horizon, action_scale, obs_clip)
    fit = make_fit(fp, action_scale, obs_clip, pcfg.fit_steps, pcfg.batch, pcfg.learning_rate)
    key = jax.random.PRNGKey(pcfg.seed)
    theta = jnp.asarray(theta0, jnp.float32)
    norm = policies.ObsNorm.create(fp.obs_shape[-1])
    data_obs, data_act = [], []
    history = []
    progress = Progress(pcfg.rounds, unit="rounds", every_s=0.0)
    t0 = time.perf_counter()
    for r in range(pcfg.rounds):
        key, k_col, k_fit, k_ev = jax.random.split(key, 4)
        beta = 1.0 if r == 0 else pcfg.beta0 * pcfg.beta_decay ** (r - 1)
        obs, act, alive, hit, valid = jax.device_get(
            collect(theta, norm, jax.random.split(k_col, pcfg.episodes), beta, pcfg.noise))
        keep = (alive > 0) & valid[:, None]
        data_obs.append(obs[keep])
        data_act.append(act[keep])
        all_obs, all_act = np.concatenate(data_obs), np.concatenate(data_act)
        # The normaliser is that of the latest round's states, the ones the current policy (and,
        # after the warm start, BGS's perturbed copies of it) visits: BGS merges the statistics of
        # its own rollouts after every update, and a normaliser of the expert's states alone moved
        # so much there (joint stds 0.6x) that the imitated policy lost half its hits.
        norm = norm_from_data(obs[keep], np.ones(int(keep.sum()))) if keep.any() else norm
        theta, loss = fit(theta, norm, jnp.asarray(all_obs), jnp.asarray(all_act), k_fit)
        ev = jax.device_get(evaluate(theta, norm, k_ev))
        row = {"round": r, "beta": beta, "samples": int(len(all_obs)), "fit_mse": float(loss),
               "collect_hit_rate": float(hit[valid].mean()) if valid.any() else 0.0,
               **{f"eval_{k}": float(v) for k, v in ev.items()}, "wall_s": time.perf_counter() - t0}
        history.append(row)
        if log is not None:
            log(row)
        progress.update(r + 1, force=True, mse=row["fit_mse"], hit=row["eval_hit_rate"],
                        returned=row["eval_return_rate"])
    return theta, norm, history
