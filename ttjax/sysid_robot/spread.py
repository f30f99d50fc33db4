"""Does the command-to-motion delay differ from episode to episode? Each episode's own delay (the fitted
model with only the delay moved, on a fine grid), its estimation noise from the two halves of every episode,
the spread between episodes beyond that noise (an F test), and whether the held-out error earns it.

Spread^2 = var_e(d_e) - var_noise, var_noise = var_e(d_e,first half - d_e,second half) / 4 (each half
has half the data: twice the variance of the whole, and the difference of two such, four times).

Held out (the acceptance discipline of the terms, ttjax.sysid_robot.select.paired): each half of an episode
is predicted with the delay fitted on the episode's other half against with the pooled delay; the spread is
kept where that per-episode delay wins, paired over episodes, with z > SIGNIFICANCE_Z and a held-out RMSE cut
over MIN_RELATIVE_GAIN, the F test has p < SPREAD_ALPHA and the spread is over a tenth of a tick. A spread
the model's misfit makes (the apparent delay moving with each episode's excitation) must beat the pooled
delay on the other half by as much as a real one. It is a distribution the env draws from.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from ttjax.sysid_robot import fit as F
from ttjax.sysid_robot import model as M
from ttjax.sysid_robot import select as S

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
    """Per-episode delays (E, 8) s of the per-joint surrogate, by halves (2, E, 8), and the spread test per joint."""
    w = ctx.windows
    thetas = np.repeat(theta[None], len(OFFSETS_S), 0)
    delay = np.clip(theta[None, :, M.DELAY] + OFFSETS_S[:, None], ctx.lo[:, M.DELAY], ctx.hi[:, M.DELAY])
    thetas[:, :, M.DELAY] = delay
    sse = F.grid_sse(thetas, second, w, ctx.limits)                                     # (G, N, 8)
    return spread_test(sse, OFFSETS_S, theta[:, M.DELAY], w, ctx.eps)


def spread_test(sse: np.ndarray, grid: np.ndarray, delay_s: np.ndarray, w, eps: np.ndarray,
                mask: np.ndarray | None = None) -> dict:
    """The spread test from the objective SSE (G, N, 8) of every window at the delays delay_s (8,) + grid (G,) s,
    windows w (episode, half, length, dt_s), the test's per-tick floor eps (8,); mask (N, 8) bool: the windows that
    count for each joint (None: all)."""
    if mask is not None:
        sse = sse * mask[None]
    ticks_w = w.length * (np.ones((len(w.episode), sse.shape[2])) if mask is None else mask)

    def by(sel):
        out = np.zeros((len(grid), w.n_episodes, sse.shape[2]))
        np.add.at(out, (slice(None), w.episode[sel]), sse[:, sel])
        t = np.zeros((w.n_episodes, sse.shape[2]))
        np.add.at(t, w.episode[sel], ticks_w[sel])
        return out, t

    (whole, ticks), parts = by(np.ones(len(w.episode), bool)), [by(w.half == h) for h in (0, 1)]
    # An episode informs a joint's delay where moving the delay changes its error (a joint that did not
    # move in that episode, or half, has a flat curve and an arbitrary minimiser).
    informs = lambda c, t: (c.max(0) - c.min(0)) > INFORMATIVE * eps[None] * np.maximum(t, 1)  # noqa: E731
    has = informs(whole, ticks)
    both = has & informs(parts[0][0], ticks) & informs(parts[1][0], ticks)     # the whole episode's floor, as before
    d_e = delay_s + _argmin_refined(whole, grid)
    halves = np.stack([delay_s + _argmin_refined(c, grid) for c, _ in parts])
    n_j = sse.shape[2]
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
    z, gain = cross_half(parts, grid, halves - delay_s, both, eps)
    keep = ((p < SPREAD_ALPHA) & (spread > MIN_SPREAD_TICKS * w.dt_s) & (n_e > 2) & (n_h > 2)
            & (z > S.SIGNIFICANCE_Z) & (gain > S.MIN_RELATIVE_GAIN))
    return {"per_episode_s": d_e, "halves_s": halves, "var_between_s2": var_e, "var_noise_s2": var_noise,
            "f_ratio": ratio, "p_value": p, "heldout_z": z, "heldout_gain": gain, "spread_s": np.where(keep, spread, 0.0),
            "spread_unaccepted_s": spread, "kept": keep, "episodes": n_e, "informative": has}


def _at(curve: np.ndarray, grid: np.ndarray, x: np.ndarray) -> np.ndarray:
    """curve (G, E, 8) linearly interpolated at offsets x (E, 8)."""
    pos = np.clip((x - grid[0]) / (grid[1] - grid[0]), 0, len(grid) - 1 - 1e-9)
    i = np.floor(pos).astype(int)
    f = pos - i
    take = lambda k: np.take_along_axis(curve, k[None], axis=0)[0]  # noqa: E731
    return (1 - f) * take(i) + f * take(i + 1)


def cross_half(parts, grid: np.ndarray, half_offsets: np.ndarray, both: np.ndarray, eps: np.ndarray):
    """(z (8,), gain (8,)) of each episode's halves predicted with the delay fitted on its other half
    (half_offsets (2, E, 8) from the pooled delay) against with the pooled delay (offset 0), paired over the
    episodes where both halves inform the delay (select.paired: z of the mean log ratio, the RMSE cut)."""
    (c0, t0), (c1, t1) = parts
    zero = np.zeros_like(half_offsets[0])
    pooled = _at(c0, grid, zero) + _at(c1, grid, zero)
    own = _at(c0, grid, half_offsets[1]) + _at(c1, grid, half_offsets[0])
    ticks = (t0 + t1).max(axis=1)
    return S.paired(np.where(both, pooled, 0.0), np.where(both, own, 0.0), np.where(both.any(1), ticks, 0), eps)
