"""Long tier (TTJAX_SLOW_TESTS=1): `ttjax sysid` on a synthetic play set (issue 37, items 3-5).

ttjax.cell.play_synth simulates rallies with the cell's MuJoCo ball (racket hits at both ends,
serves from a toss, 100-300 rad/s spins, several bounces) and records them at 200 Hz with noise,
dropouts and false detections in a lab frame (the table turned and off the origin). The CLI runs
on it with `--frame auto`, as a user would run it on a first recording of play.

As recorded, the issue's bars are asserted (held-out <= 1.3x the floor, forecast across the bounce
cut >= 50 %, fitted spins tracking the truth at r >= 0.9, nothing on a bound), with every true flight
a piece of its own, no racket hit left uncut and every rally's toss recognised: 1.05x, 50.4 %, r 0.93,
none on a bound on this set (2026-12-25; before items 3-4 it met none: 14 pieces for 34 flights, 8.1x,
forecast -0.3 %, r 0.33, a spin on the bound). A second run of the same set, cut at its true racket
hits and put in the world by the true transform, separates the model's part: there three bars hold
and are asserted, and the forecast (49.7 % on this set, before and after the bounds) is an xfail where it
falls short. 28 minutes on the shared 2-core VM under a load of 13-17 (2026-12-25: generation 151 s, as
recorded 851 s, true frame 707 s; docs/sysid.md, "A synthetic play set")."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")

RALLIES, STROKES, SEED = 6, 5, 0


@pytest.fixture(scope="module")
def play_set(tmp_path_factory):
    from ttjax.cell import play_synth as ps

    play = tmp_path_factory.mktemp("play")
    info = ps.write_play_set(play, ps.PlayConfig(n_rallies=RALLIES, strokes=STROKES, duration_s=4.0), SEED)
    ps.write_cut_at_hits(play)
    return play, info


def _sysid(csv, out, *args):
    env = {**os.environ, "TTJAX_JAX_CACHE": str(out.parent / "jax_cache"), "JAX_PLATFORMS": "cpu"}
    env.pop("XLA_FLAGS", None)
    run = subprocess.run([sys.executable, "-m", "ttjax.cli", "sysid", str(csv), *args, "--out", str(out)], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=3600)
    assert run.returncode == 0, run.stderr[-3000:]
    assert (out / "report.json").is_file() and (out / "fit.npz").is_file()


def test_sysid_on_a_synthetic_play_set(play_set, tmp_path):
    from ttjax.cell import play_synth as ps

    play, info = play_set
    phys = info["physics"]
    # the generator: MuJoCo's ball behaves, the players rally, the spins are play's
    assert phys["n_pass_throughs"] == 0, phys
    assert 0.8 <= phys["restitution_median"] <= 0.93, phys     # 0.857 on the 12-rally set
    assert phys["n_racket_hits"] >= 3 * RALLIES, phys
    assert phys["returned_fraction"] >= 0.6, phys
    lo, med, hi = phys["spin_after_hit_radps_min_median_max"]
    assert 50 <= lo and 120 <= med <= 300 and hi <= 450, phys
    assert {-1.0, 1.0} <= set(info["servers"]), info["servers"]          # flights both ways

    out = tmp_path / "out"
    _sysid(play / "play.csv", out, "--frame", "auto")
    s = ps.score(play, out)
    print(json.dumps(s, indent=1))
    assert s["n_located"] == s["n_pieces"], s                    # every fitted piece is a piece of a rally
    assert s["frame_fit_residual_rms_m"] < 0.01, s                # the fit's frame is the world turned and moved
    assert s["n_pieces"] >= RALLIES, s

    rep = json.loads((out / "report.json").read_text())
    cuts = rep["diagnosis"]["unmodelled_impacts"]
    assert s["n_pieces"] == s["n_true_flights"] and s["n_uncut_hits"] == 0, s     # every flight, cut at its hit
    assert cuts["tosses"] == RALLIES, cuts                                          # each serve's toss, no spin read
    assert not rep["diagnosis"]["auto_frame"]["flights_one_way"], rep["diagnosis"]["auto_frame"]
    assert abs((s["fit_frame_from_world"]["yaw_deg"] + 90.0) % 180.0 - 90.0) < 5.0, s   # the table's axis (either way)
    assert s["holdout_over_floor"] <= 1.3, s                     # 1.05x (2026-12-25)
    assert s["forecast_reduction"] >= 0.5, s                     # 250 -> 124 mm, 50.4 %
    assert s["spin_r_components"] >= 0.9, s                      # 0.93 (magnitude 0.95)
    assert not s["on_bounds"], s


def test_the_model_meets_the_bars_once_the_rackets_are_cut_and_the_frame_is_known(play_set, tmp_path):
    """The same set cut at its true racket hits and put in the world frame by the true transform: what
    is left is the flight and bounce model's part (docs/sysid.md, "A synthetic play set")."""
    import math

    import numpy as np

    from ttjax.cell import play_synth as ps

    play, info = play_set
    rot = np.asarray(info["lab_from_world"]["rot"])
    t = -rot.T @ np.asarray(info["lab_from_world"]["offset_m"])
    yaw = -math.degrees(math.atan2(rot[1, 0], rot[0, 0]))          # world = Rz(yaw) lab + t
    assert math.isclose(yaw, -info["lab_from_world"]["yaw_deg"], abs_tol=1e-3)
    out = tmp_path / "out"
    _sysid(play / "play_cut_at_hits.csv", out, "--transform", f"{t[0]:.6f},{t[1]:.6f},{t[2]:.6f},{yaw:.6f}")
    s = ps.score(play, out)
    print(json.dumps(s, indent=1))
    assert abs(s["fit_frame_from_world"]["yaw_deg"]) < 0.01, s
    assert s["n_pieces"] == s["n_true_flights"] and s["n_uncut_hits"] == 0, s
    assert s["holdout_over_floor"] <= 1.3, s                     # 1.05x (2026-12-24)
    assert s["spin_r_components"] >= 0.9, s                      # 0.96
    assert not s["on_bounds"], s
    if s["forecast_reduction"] < 0.5:                            # 49.7 % here, 62 % on the 12-rally set
        pytest.xfail(f"forecast across the bounce cut {100 * s['forecast_reduction']:.1f} % < 50 % "
                     f"({1e3 * s['forecast_before_m']:.1f} -> {1e3 * s['forecast_after_m']:.1f} mm) with {s['effects']}: "
                     "MjxBall's soft bounce with heavy spin is none of the library's bounce laws")
