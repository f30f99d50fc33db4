"""Evaluation as seed 000 App. H-K: rallies in sim against a simulated player, Table 8 statistics.

The robot's episodes (one incoming ball each, robot reset to home, seed 000 D.1) are run in
batches by `jax.vmap` + `lax.scan`; rallies are assembled from them in order (each ball is a
fresh throw from the player's distribution, so episodes are exchangeable), with a skill-dependent
chance that the simulated human misses a ball the robot landed on its half.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import yaml

from ttjax import constants
from ttjax.errors import InputError

OPPONENTS_PATH = Path(__file__).resolve().parent / "data" / "opponents.yaml"
GRID = 3  # Figures 16/17: 3 x 3 cells per half


# ------------------------------------------------------------------ opponents
def opponents() -> dict:
    """`ttjax/data/opponents.yaml`: skills, players -> skill, Table 8 rows."""
    return yaml.safe_load(OPPONENTS_PATH.read_text())


def miss_probability(player: str, override: float | None = None) -> float:
    """The simulated human's miss probability for a player name like 'player3' or 'player3_D2'."""
    if override is not None:
        if not 0.0 <= override < 1.0:
            raise InputError(f"must be in [0, 1), got {override}", field="human_miss_probability")
        return float(override)
    opp = opponents()
    base = player.split("_")[0]
    skill = opp["players"].get(base, {}).get("skill", "intermediate")
    return float(opp["skills"][skill]["miss_probability"])


# ------------------------------------------------------------------ per-episode outcomes
@dataclasses.dataclass(frozen=True)
class Outcomes:
    """One row per robot turn (an incoming ball), numpy arrays in the order they were played.

    valid: the throw was solvable (Table 7 filters the others); hit: the paddle touched the ball
    and the episode did not fault; returned: it then landed on the opponent half; fault: the
    robot or the physics faulted (a -2 episode in C.1, counted as a miss); start_xy_m, in_land_xy_m: the throw's
    start and its bounce on the robot half; return_xy_m: where the robot's return came down on
    the opponent's side (NaN if it never did); sparse_reward: C.1's evaluation reward.
    """

    valid: np.ndarray
    hit: np.ndarray
    returned: np.ndarray
    fault: np.ndarray
    start_xy_m: np.ndarray
    in_land_xy_m: np.ndarray
    return_xy_m: np.ndarray
    sparse_reward: np.ndarray

    def __len__(self):
        return int(self.valid.shape[0])

    def subset(self, mask) -> "Outcomes":
        return Outcomes(**{f.name: getattr(self, f.name)[mask] for f in dataclasses.fields(self)})

    @staticmethod
    def concat(parts: Sequence["Outcomes"]) -> "Outcomes":
        return Outcomes(**{f.name: np.concatenate([getattr(p, f.name) for p in parts])
                           for f in dataclasses.fields(Outcomes)})


@dataclasses.dataclass(frozen=True)
class Rallies:
    """Rallies assembled from outcomes: length (paddle touches of both players), who ended them."""

    length: np.ndarray          # (R,) int
    ended_by: np.ndarray        # (R,) str: "robot", "human" or "cap" (max_robot_turns reached)
    turns: Outcomes             # the robot turns the rallies used, in order
    rally_of_turn: np.ndarray   # (len(turns),) which rally each turn belongs to


def assemble_rallies(outcomes: Outcomes, human_u: np.ndarray, n_rallies: int, miss_prob: float,
                     max_robot_turns: int) -> Rallies | None:
    """Rallies from consecutive valid turns (None if the outcomes run out first).

    Seed 000 H: the human starts (1 touch); each robot turn adds a touch if the paddle hit the
    ball; a return that lands on the human's half is returned by the human (1 touch) unless
    `human_u < miss_prob`. The rally ends at the first turn that is not followed by both a
    robot return and a human return, or after `max_robot_turns` turns.
    """
    keep = outcomes.valid
    turns = outcomes.subset(keep)
    u = np.asarray(human_u)[keep]
    human_returns = u >= miss_prob
    cont = turns.returned & human_returns
    ends = []
    start = 0
    # Scan the boundaries (not the turns): at most n_rallies iterations of vectorized search.
    for _ in range(n_rallies):
        window = cont[start:start + max_robot_turns]
        stop = np.flatnonzero(~window)
        if stop.size:
            end = start + int(stop[0])
        elif len(window) == max_robot_turns:
            end = start + max_robot_turns - 1
        else:
            return None
        ends.append(end)
        start = end + 1
    ends = np.asarray(ends)
    starts = np.concatenate([[0], ends[:-1] + 1])
    k = ends - starts + 1
    last_hit = turns.hit[ends].astype(int)
    capped = cont[ends]
    # 1 serve + 2 per continued turn + the last turn's robot touch (+1 human touch if capped).
    length = 1 + 2 * (k - 1) + last_hit + capped.astype(int)
    ended_by = np.where(capped, "cap", np.where(turns.returned[ends] & ~human_returns[ends], "human", "robot"))
    used = turns.subset(np.arange(len(turns)) <= ends[-1])
    rally_of_turn = np.repeat(np.arange(n_rallies), k)
    return Rallies(length.astype(int), ended_by, used, rally_of_turn)


# ------------------------------------------------------------------ statistics
def table8_stats(length) -> dict:
    """Seed 000 Table 8 columns: min, 25th, mean (std), 75th, max of rally length."""
    x = np.asarray(length, float)
    return {"n": int(x.size), "min": float(x.min()), "p25": float(np.percentile(x, 25)),
            "mean": float(x.mean()), "std": float(x.std(ddof=0)), "p75": float(np.percentile(x, 75)),
            "max": float(x.max())}


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a rate (z = 1.96: 95 %): how far a hit rate measured on n throws
    can be from the policy's own."""
    if n <= 0:
        return (float("nan"), float("nan"))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (float(max(0.0, centre - half)), float(min(1.0, centre + half)))


def normalized(length, mean: float, std: float) -> np.ndarray:
    """Seed 000 App. J, Eq. 6: (x - mu_x) / sigma_x."""
    return (np.asarray(length, float) - mean) / max(std, 1e-9)


def _cell(xy, y_lo, y_hi):
    """3 x 3 cell (row along y from the net outward, column along x) of points on one half."""
    w = constants.TABLE_HALF_WIDTH_M
    col = np.clip(np.floor((xy[:, 0] + w) / (2 * w) * GRID), 0, GRID - 1)
    frac = (np.abs(xy[:, 1]) - y_lo) / (y_hi - y_lo)
    row = np.clip(np.floor(frac * GRID), 0, GRID - 1)
    return np.where(np.isfinite(xy).all(1), (row * GRID + col), -1).astype(int)


def heatmaps(turns: Outcomes) -> dict:
    """Figures 16 and 17: per incoming-landing cell (3x3, robot half) x small cell (3x3).

    fig16 small cells: the throw's start on the player's half; fig17: where the robot's return
    came down on the player's side. Each map: share (% of the map's balls) and return_rate per
    (big, small) cell, arrays (9, 9) indexed [big cell, small cell], NaN where no ball.
    """
    half = constants.TABLE_HALF_LENGTH_M
    big = _cell(turns.in_land_xy_m, 0.0, half)
    out = {}
    for name, small_xy, mask in (("fig16", turns.start_xy_m, np.ones(len(turns), bool)),
                                 ("fig17", turns.return_xy_m, turns.hit)):
        small = _cell(small_xy, 0.0, half)
        ok = mask & (big >= 0) & (small >= 0)
        count = np.zeros((GRID * GRID, GRID * GRID))
        ret = np.zeros_like(count)
        np.add.at(count, (big[ok], small[ok]), 1)
        np.add.at(ret, (big[ok], small[ok]), turns.returned[ok].astype(float))
        total = max(count.sum(), 1.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            rate = np.where(count > 0, ret / count, np.nan)
        out[name] = {"share_pct": 100 * count / total, "return_rate": rate, "n": int(count.sum())}
    return out


def heatmap_figure(maps: Mapping[str, dict], path, title: str = ""):
    """PNG of Figures 16/17: a 3x3 grid of 3x3 blocks, colour = return rate, text = % of balls."""
    from ttjax.runs import plt, save_figure

    pyplot = plt()
    fig, axes = pyplot.subplots(1, len(maps), figsize=(6.2 * len(maps), 6.4), squeeze=False)
    for ax, (name, m) in zip(axes[0], maps.items()):
        img = np.full((GRID * GRID, GRID * GRID), np.nan)
        for b in range(GRID * GRID):
            br, bc = divmod(b, GRID)
            for s in range(GRID * GRID):
                sr, sc = divmod(s, GRID)
                r, c = br * GRID + sr, bc * GRID + sc
                img[r, c] = m["return_rate"][b, s]
                if m["share_pct"][b, s] > 0:
                    ax.text(c, r, f"{m['share_pct'][b, s]:.1f}", ha="center", va="center", fontsize=7,
                            color="w" if (np.nan_to_num(m["return_rate"][b, s]) > 0.6) else "k")
        im = ax.imshow(img, cmap="Blues", vmin=0, vmax=1)
        for k in range(1, GRID):
            ax.axhline(k * GRID - 0.5, color="k", lw=2)
            ax.axvline(k * GRID - 0.5, color="k", lw=2)
        ax.set_xticks([1, 4, 7], ["left (-x)", "centre", "right (+x)"])
        ax.set_yticks([1, 4, 7], ["near net", "middle", "far end"])
        small = "start on the player's half" if name == "fig16" else "return's landing on the player's half"
        ax.set_title(f"{'Figure 16' if name == 'fig16' else 'Figure 17'}: big = incoming bounce on robot half,\n"
                     f"small = {small} (n={m['n']})", fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.046, label="robot return rate")
    if title:
        fig.suptitle(title)
    save_figure(fig, path)
    return Path(path)


# ------------------------------------------------------------------ running the robot's turns
# A ball below this height (centre, m) is at the table plane: within one 13 ms policy step of its
# bounce (or of passing the table's edge) at rally speeds.
LOW_Z_M = constants.BALL_RADIUS_M + 0.05


def make_turn_runner(env, flat_policy, horizon: int, action_scale, obs_clip: float, use_obs_norm: bool = True,
                     fault_metric: str = "physics_fault", sparse_metric: str = "sparse_reward", controller=None):
    """run(theta, obs_norm, keys (B, 2)) -> dict of (B,) arrays: one robot turn per key.

    Reads the rally env's state: `info['throw']` (the sampled throw, `valid`), `data.ball.pos`
    (to find where the incoming ball bounced and where the return came down) and the metrics
    `hit`, `sparse_reward`, `physics_fault`. `jax.vmap` over keys, `lax.scan` over steps.
    `controller`: (plan(env_state) -> ctx, act(env_state, ctx) -> action) played instead of the
    policy (e.g. ttjax.scripted's plan and action; theta and obs_norm are then unused).
    """
    import jax
    import jax.numpy as jnp

    from ttjax import batching

    scale = jnp.asarray(action_scale, jnp.float32)

    def one(theta, obs_norm, key):
        state = env.reset(key)
        throw = state.info["throw"]
        ctx = controller[0](state) if controller is not None else None

        def body(carry, _):
            s, alive, hit, sparse, fault, in_xy, in_found, ret_xy, ret_found = carry
            if controller is not None:
                action = controller[1](s, ctx)
            else:
                obs = s.obs
                x = obs_norm.normalize(obs, obs_clip) if use_obs_norm else obs
                action = flat_policy.apply(theta, jnp.where(jnp.isfinite(x), x, 0.0), scale)
            nxt = env.step(s, action)
            m = nxt.metrics
            hit_now = hit | ((alive > 0) & (m["hit"] > 0))
            sparse = sparse + alive * jnp.nan_to_num(m[sparse_metric])
            fault = fault | ((alive > 0) & ((m[fault_metric] > 0) | ~jnp.isfinite(nxt.reward)))
            pos = nxt.data.ball.pos
            low = (pos[2] < LOW_Z_M) & (alive > 0)
            new_in = low & ~hit & ~in_found & (pos[1] < 0)
            in_xy = jnp.where(new_in, pos[:2], in_xy)
            new_ret = low & hit_now & ~ret_found & (pos[1] > 0)
            ret_xy = jnp.where(new_ret, pos[:2], ret_xy)
            alive = alive * (1.0 - jnp.asarray(nxt.done, jnp.float32))
            return (nxt, alive, hit_now, sparse, fault, in_xy, in_found | new_in, ret_xy, ret_found | new_ret), None

        nan2 = jnp.full(2, jnp.nan, jnp.float32)
        f = jnp.zeros((), bool)
        init = (state, jnp.ones((), jnp.float32), f, jnp.zeros((), jnp.float32), f, nan2, f, nan2, f)
        (_, _, hit, sparse, fault, in_xy, _, ret_xy, _), _ = jax.lax.scan(body, batching.batched_like(key, init),
                                                                           None, length=horizon)
        sparse_eval = jnp.where(fault, -2.0, sparse)   # seed 000 C.1
        # A faulted turn is a miss, not a dropped ball: the robot did not return it (a real cell cannot
        # replay the ball), so faults lower the hit and return rates instead of leaving the sample.
        return {"valid": throw.valid, "hit": hit & ~fault, "returned": (sparse_eval >= 2.0),
                "fault": fault, "start_xy_m": throw.pos_m[:2], "in_land_xy_m": in_xy,
                "return_xy_m": ret_xy, "sparse_reward": sparse_eval}

    def run(theta, obs_norm, keys):
        return jax.vmap(one, in_axes=(None, None, 0))(theta, obs_norm, keys)

    return jax.jit(run)


def play_rallies(run_turns, theta, obs_norm, key, *, n_rallies: int, miss_prob: float,
                 max_robot_turns: int, batch: int) -> Rallies:
    """Play turns in batches of `batch` until `n_rallies` rallies are complete."""
    import jax

    parts, u_parts = [], []
    rng_key = key
    max_batches = 1 + (n_rallies * max_robot_turns) // batch + 8
    for _ in range(max_batches):
        rng_key, k_turns, k_human = jax.random.split(rng_key, 3)
        res = jax.device_get(run_turns(theta, obs_norm, jax.random.split(k_turns, batch)))
        parts.append(Outcomes(**{k: np.asarray(v) for k, v in res.items()}))
        u_parts.append(np.asarray(jax.random.uniform(k_human, (batch,))))
        outcomes = Outcomes.concat(parts)
        if outcomes.valid.sum() == 0 and len(parts) >= 2:
            raise InputError("no valid throw in two batches: the player's distribution cannot be sampled "
                             "by this ball model", field="player")
        rallies = assemble_rallies(outcomes, np.concatenate(u_parts), n_rallies, miss_prob, max_robot_turns)
        if rallies is not None:
            return rallies
    raise RuntimeError("rallies did not complete within the batch budget")  # unreachable by construction


def rally_report(rallies: Rallies, player: str, table8_ref: Mapping | None = None) -> dict:
    """Table 8 statistics, who ended the rallies, C.1 rates and the heatmaps of one evaluation."""
    stats = table8_stats(rallies.length)
    ended = {k: int(np.sum(rallies.ended_by == k)) for k in ("robot", "human", "cap")}
    t = rallies.turns
    report = {"player": player, "rallies": int(len(rallies.length)), "table8": stats, "ended_by": ended,
              "robot_turns": int(len(t)), "hit_rate": float(t.hit.mean()), "return_rate": float(t.returned.mean()),
              "fault_rate": float(t.fault.mean()), "mean_sparse_reward": float(t.sparse_reward.mean()),
              "lengths": rallies.length.tolist()}
    if table8_ref is not None:
        report["normalized_vs_table8"] = {
            "reference": dict(table8_ref),
            "mean": float(normalized(rallies.length, table8_ref["mean"], table8_ref["std"]).mean())}
    return report


# ------------------------------------------------------------------ checkpoints x players
@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """`ttjax eval` settings (seed 000 H: 50 rallies per evaluation)."""

    rallies: int = 50
    max_robot_turns: int = 100
    batch: int = 256
    seed: int = 0
    human_miss_probability: float | None = None   # None: by the player's skill (opponents.yaml)


def load_run(run_dir):
    """(rally trainer config, flat theta, obs_norm, policy) of a `ttjax train` rally run folder."""
    from jax.flatten_util import ravel_pytree

    from ttjax import config as cfgmod
    from ttjax import policies
    from ttjax.trainers import rally

    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise InputError("not a rally run folder (no config.json)", file=str(run_dir))
    params, cfg_dict, norm = rally.load_policy(run_dir)
    cfg = cfgmod.from_dict(rally.RallyConfig, cfg_dict, file=str(run_dir / "config.json"))
    theta, _ = ravel_pytree(params)
    return cfg, theta, norm, cfg_dict


_RUNNERS: dict = {}   # holds the env too, so its id is not reused while cached


def evaluate_policy(cfg, theta, obs_norm, player: str, ecfg: EvalConfig, env=None) -> tuple[dict, Rallies]:
    """Rallies of one policy (rally trainer config `cfg`) against `player`'s throw distribution."""
    import jax

    from ttjax import policies
    from ttjax.trainers import rally

    if env is None:
        # The opponent is this evaluation's player, whatever the run trained against.
        cfg = dataclasses.replace(cfg, player=player, env={**dict(cfg.env), "ball_distribution": player})
        env = rally.make_env(cfg, player)
    es_cfg = cfg.learner.resolved()
    # One compiled runner per (env, policy, horizon): repeated evaluations reuse it.
    cache_key = (id(env), cfg.policy, es_cfg.horizon, es_cfg.obs_norm, cfg.fault_metric, cfg.sparse_metric)
    if cache_key not in _RUNNERS:
        pol = policies.make(cfg.policy, tuple(env.observation_size), int(env.action_size))
        flat = policies.flat(pol, jax.random.PRNGKey(0))
        _RUNNERS[cache_key] = (env, make_turn_runner(env, flat, es_cfg.horizon, rally.action_scale(env),
                                                     cfg.policy.obs_clip, es_cfg.obs_norm, cfg.fault_metric,
                                                     cfg.sparse_metric))
    runner = _RUNNERS[cache_key][1]
    rallies = play_rallies(runner, theta, obs_norm, jax.random.PRNGKey(ecfg.seed), n_rallies=ecfg.rallies,
                           miss_prob=miss_probability(player, ecfg.human_miss_probability),
                           max_robot_turns=ecfg.max_robot_turns, batch=ecfg.batch)
    ref = opponents()["table8"].get(player.split("_")[0])
    return rally_report(rallies, player, ref), rallies


def cross_evaluate(models: Mapping[str, tuple], players: Sequence[str], ecfg: EvalConfig, out_dir=None,
                   env_of=None) -> dict:
    """Every model (name -> (cfg, theta, obs_norm)) against every player; App. J normalization.
    `env_of(player)`: the env to play in (e.g. a robot cell, ttjax.cell), default each run's own sim.

    Per player, mu and sigma are taken over all rallies that player played here (App. J
    "Evaluations"); `normalized_mean` of a cell is the mean normalized rally length.
    """
    cells = {}
    for mname, (cfg, theta, norm) in models.items():
        for player in players:
            report, rallies = evaluate_policy(cfg, theta, norm, player, ecfg,
                                              env=env_of(player) if env_of is not None else None)
            if out_dir is not None:
                heatmap_figure(heatmaps(rallies.turns), Path(out_dir) / f"heatmaps_{mname}_{player}.png",
                               f"{mname} vs {player}: robot return rate (Figures 16/17)")
                report["heatmaps_png"] = f"heatmaps_{mname}_{player}.png"
            report["heatmaps"] = {k: {"share_pct": v["share_pct"].round(2).tolist(),
                                      "return_rate": np.round(v["return_rate"], 3).tolist(), "n": v["n"]}
                                  for k, v in heatmaps(rallies.turns).items()}
            cells[(mname, player)] = report
    for player in players:
        all_len = np.concatenate([np.asarray(cells[(m, player)]["lengths"]) for m in models])
        mu, sd = float(all_len.mean()), float(all_len.std())
        for m in models:
            c = cells[(m, player)]
            c["normalized"] = {"mu": mu, "sigma": sd,
                               "mean": float(normalized(c["lengths"], mu, sd).mean())}
    return {"players": list(players), "models": list(models),
            "cells": [{"model": m, **cells[(m, p)]} for m in models for p in players]}


def markdown(result: dict) -> str:
    lines = ["| model | player | rallies | min | 25th | mean (std) | 75th | max | normalized mean | "
             "ended by robot / human / cap | hit rate | return rate |", "|---|" * 12]
    lines[1] = "|" + "---|" * 12
    for c in result["cells"]:
        s = c["table8"]
        e = c["ended_by"]
        lines.append(f"| {c['model']} | {c['player']} | {c['rallies']} | {s['min']:.0f} | {s['p25']:.1f} | "
                     f"{s['mean']:.1f} ({s['std']:.1f}) | {s['p75']:.1f} | {s['max']:.0f} | "
                     f"{c['normalized']['mean']:+.2f} | {e['robot']} / {e['human']} / {e['cap']} | "
                     f"{c['hit_rate']:.2f} | {c['return_rate']:.2f} |")
    return "\n".join(lines) + "\n"
