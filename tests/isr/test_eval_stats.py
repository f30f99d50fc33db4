"""Rally assembly and Table 8 / Figure 16-17 statistics on hand-made outcomes (no env)."""

import numpy as np
import pytest

from ttjax import eval as ev


def _outcomes(returned, hit=None, valid=None):
    n = len(returned)
    returned = np.asarray(returned, bool)
    hit = returned.copy() if hit is None else np.asarray(hit, bool)
    rng = np.random.default_rng(0)
    return ev.Outcomes(valid=np.ones(n, bool) if valid is None else np.asarray(valid, bool), hit=hit,
                       returned=returned, fault=np.zeros(n, bool),
                       start_xy_m=np.column_stack([rng.uniform(-0.7, 0.7, n), rng.uniform(0.1, 1.3, n)]),
                       in_land_xy_m=np.column_stack([rng.uniform(-0.7, 0.7, n), rng.uniform(-1.3, -0.1, n)]),
                       return_xy_m=np.where(hit[:, None], np.column_stack([rng.uniform(-0.7, 0.7, n),
                                                                           rng.uniform(0.1, 1.3, n)]), np.nan),
                       sparse_reward=hit + returned.astype(float))


def test_rally_lengths_count_both_players_touches():
    #            rally 1: R ok, R ok, miss | rally 2: hit not landed | rally 3: ok, human misses
    returned = [1, 1, 0, 0, 1, 1]
    hit = [1, 1, 0, 1, 1, 1]
    valid = [1, 1, 1, 1, 0, 1]   # turn 4 is filtered (Table 7)
    u = np.array([0.9, 0.9, 0.9, 0.9, 0.9, 0.01])
    r = ev.assemble_rallies(_outcomes(returned, hit, valid), u, 3, miss_prob=0.05, max_robot_turns=50)
    assert r.length.tolist() == [5, 2, 2]
    assert r.ended_by.tolist() == ["robot", "robot", "human"]
    assert ev.assemble_rallies(_outcomes(returned, hit, valid), u, 4, 0.05, 50) is None  # ran out


def test_cap_and_geometric_mean():
    n = 20000
    rng = np.random.default_rng(1)
    p_ret = 0.8
    out = _outcomes(rng.random(n) < p_ret)
    u = rng.random(n)
    r = ev.assemble_rallies(out, u, 2000, miss_prob=0.0, max_robot_turns=10_000)
    # Robot turns per rally are geometric: mean 1 / (1 - p); length = 2k - 1 + hit_last.
    k_mean = np.bincount(r.rally_of_turn).mean()
    assert k_mean == pytest.approx(1 / (1 - p_ret), rel=0.08)
    capped = ev.assemble_rallies(_outcomes(np.ones(50, bool)), np.ones(50), 2, 0.0, max_robot_turns=5)
    assert capped.ended_by.tolist() == ["cap", "cap"] and capped.length.tolist() == [11, 11]
    s = ev.table8_stats(r.length)
    assert s["min"] <= s["p25"] <= s["mean"] <= s["max"] and s["n"] == 2000
    z = ev.normalized(r.length, s["mean"], s["std"])
    assert abs(z.mean()) < 1e-9 and z.std() == pytest.approx(1.0)


def test_heatmaps_shares_and_rates(tmp_path):
    rng = np.random.default_rng(2)
    out = _outcomes(rng.random(900) < 0.5)
    maps = ev.heatmaps(out)
    for name in ("fig16", "fig17"):
        m = maps[name]
        assert m["share_pct"].sum() == pytest.approx(100.0)
        rate = m["return_rate"][np.isfinite(m["return_rate"])]
        assert rate.min() >= 0 and rate.max() <= 1
    assert maps["fig16"]["n"] == 900
    assert np.nanmean(maps["fig16"]["return_rate"]) == pytest.approx(0.5, abs=0.1)
    p = ev.heatmap_figure(maps, tmp_path / "h.png", "test")
    assert p.stat().st_size > 10_000


def test_wilson_interval_known_values():
    """Wilson score intervals (95 %) of 0/10, 5/10 and 786/1024, as tabulated."""
    assert ev.wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert ev.wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = ev.wilson_interval(786, 1024)
    assert lo < 786 / 1024 < hi and hi - lo == pytest.approx(0.0515, abs=2e-3)
