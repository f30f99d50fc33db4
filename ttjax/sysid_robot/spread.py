"""Does the command-to-motion delay differ from episode to episode? Each episode's own delay (the fitted
surrogate with only the delay moved, on a fine grid), its estimation noise from the two halves of
every episode, and the spread between episodes beyond that noise (an F test).

Spread^2 = var_e(d_e) - var_noise, var_noise = var_e(d_e,first half - d_e,second half) / 4 (each half
has half the data: twice the variance of the whole, and the difference of two such, four times).
The spread is kept where F = var_e(d_e) / var_noise exceeds its 1 - SPREAD_ALPHA quantile (and the
spread is over a tenth of a tick): it is a
distribution the env draws from, not a prediction a held-out episode could test.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from ttjax.sysid_robot import fit as F
from ttjax.sysid_robot import model as M

OFFSETS_S = np.arange(-0.015, 0.015 + 1e-9, 0.0001)
SPREAD_ALPHA = 0.01
MIN_SPREAD_TICKS = 0.1  # a spread under this fraction of a tick changes nothing the env could draw
INFORMATIVE = 100.0     # an episode informs a delay where its error varies by this x the test's floor per tick


def _argmin_refined(sse: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Per column, the parabola-refined minimiser over grid of sse (G, ...)."""
    i = np.clip(np.argmin(sse, axis=0), 1, len(grid) - 2)
    take = lambda k: np.take_along_axis(sse, k[None], axis=0)[0]  # noqa: E731
    a, b, c = take(i - 1), take(i), take(i + 1)
    den = a - 2 * b + c
    shift = np.where(den > 0, 0.5 * (a - c) / np.where(den > 0, den, 1), 0.0)
    return grid[i] + np.clip(shift, -1, 1) * (grid[1] - grid[0])


def episode_delays(theta: np.ndarray, second: np.ndarray, ctx) -> dict:
    """Per-episode delays (E, 8) s, by halves (2, E, 8), and the spread test per joint."""
    w = ctx.windows
    thetas = np.repeat(theta[None], len(OFFSETS_S), 0)
    delay = np.clip(theta[None, :, M.DELAY] + OFFSETS_S[:, None], ctx.lo[:, M.DELAY], ctx.hi[:, M.DELAY])
    thetas[:, :, M.DELAY] = delay
    sse = F.grid_sse(thetas, second, w, ctx.limits)                                     # (G, N, 8)
    grid = OFFSETS_S

    def by(mask):
        out = np.zeros((len(OFFSETS_S), w.n_episodes, theta.shape[0]))
        np.add.at(out, (slice(None), w.episode[mask]), sse[:, mask])
        return out

    whole = by(np.ones(len(w.episode), bool))
    parts = [by(w.half == h) for h in (0, 1)]
    # An episode informs a joint's delay where moving the delay changes its error (a joint that did not
    # move in that episode, or half, has a flat curve and an arbitrary minimiser).
    ticks = np.bincount(w.episode, minlength=w.n_episodes)[:, None] * w.length
    informs = lambda sse: (sse.max(0) - sse.min(0)) > INFORMATIVE * ctx.eps[None] * np.maximum(ticks, 1)  # noqa: E731
    has = informs(whole)
    both = has & informs(parts[0]) & informs(parts[1])
    d_e = theta[:, M.DELAY] + _argmin_refined(whole, grid)
    halves = np.stack([theta[:, M.DELAY] + _argmin_refined(p, grid) for p in parts])
    n_j = theta.shape[0]
    var_e, var_noise = np.zeros(n_j), np.full(n_j, np.inf)
    n_e, n_h = has.sum(0), both.sum(0)
    for j in range(n_j):
        if n_e[j] > 1:
            var_e[j] = d_e[has[:, j], j].var(ddof=1)
        if n_h[j] > 1:
            var_noise[j] = (halves[0, :, j] - halves[1, :, j])[both[:, j]].var(ddof=1) / 4
    ratio = var_e / np.maximum(var_noise, 1e-30)
    p = stats.f.sf(ratio, np.maximum(n_e - 1, 1), np.maximum(n_h - 1, 1))
    spread = np.sqrt(np.maximum(var_e - var_noise, 0.0))
    keep = (p < SPREAD_ALPHA) & (spread > MIN_SPREAD_TICKS * w.dt_s) & (n_e > 2) & (n_h > 2)
    return {"per_episode_s": d_e, "halves_s": halves, "var_between_s2": var_e, "var_noise_s2": var_noise,
            "f_ratio": ratio, "p_value": p, "spread_s": np.where(keep, spread, 0.0), "kept": keep,
            "episodes": n_e, "informative": has}
