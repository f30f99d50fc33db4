"""The loop on trajectories made by ttjax.ball with an effect the starting model lacks: it must
find an effect that explains it and reach the noise floor; with nothing missing, add nothing."""

import dataclasses
import json
import os

import numpy as np
import pytest

from ttjax import ball
from ttjax.cli import main
from ttjax.sysid import effects as E, loop, segment, synth

# Long tier (`make test-all`): cases that repeat a capability the default tier covers with
# another input, kept out of `make test` so it stays within its time budget on 2 cores.
SLOW = pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")

N_TRAJ = 12
# Data seeds per case. spin_drag: with seed 1 one simulated throw fits at 479 mm even with the
# true parameters (a start the fitter cannot recover), so the case uses a seed whose throws all fit.
# friction: seeds 6 and 9 have a net-cord throw (the ball grazes the net top) that the fit's 16 ms
# steps pass over while the 2 ms simulator hits the net (942 mm at the true state); seed 12's throws
# all fit at the true state (one has no clean bounce reading and starts from zero spin).
SEEDS = {"wind": 1, "spin": 2, "table_height": 3, "restitution": 4, "spin_drag": 16, "restitution_speed": 5,
         "friction": 12, "grip": 8, "normal_offset": 8, "table_tilt": 21, "sensor_scale": 21, "clock_rate": 21,
         "sensor_strain": 21, "wind_field": 1, "bounce_scatter": 6, "bounce_spin_scatter": 2, "bounce_both": 2,
         "drag_scatter": 3}
CONFIG = loop.LoopConfig(folds=3, search_trajectories=N_TRAJ, screen_keep=2, max_rounds=2)


def _hidden_tilts(seed: int, n: int) -> np.ndarray:
    """The bounce_scatter case's per-throw tilts of the table's contact normal (rad, about x and y)."""
    return np.random.default_rng(seed + 100).normal(0.0, 0.015, (n, 2))


def _hidden_spin_kicks(seed: int, n: int) -> np.ndarray:
    """The bounce_spin_scatter case's per-throw spin changes at the table bounce (rad/s, world frame)."""
    return np.random.default_rng(seed + 200).normal(0.0, 30.0, (n, 3))


def _hidden_drag_offsets(seed: int, n: int) -> np.ndarray:
    """The drag_scatter case's per-throw drag beyond the law (1/m, added to Kd 0.141)."""
    return np.random.default_rng(seed + 300).normal(0.0, 0.012, n)


def _data(kind: str, seed: int, rig=None, n=N_TRAJ, wind_mps=0.6):
    model, params = ball.isr_model()
    model = model.replace(integrator="rk4", dt_s=0.002)
    spin = 0.0
    rig = rig or synth.Rig()
    if kind == "wind":
        params = params.replace(wind_mps=np.asarray([wind_mps, 0.0, 0.0], np.float32))
    elif kind in ("spin", "spin_drag", "bounce_spin_scatter", "bounce_both"):
        _, gao = ball.gao_model()
        model = model.replace(flight_terms=model.flight_terms + ("magnus",))
        params = params.replace(magnus_km=gao.magnus_km)
        spin = 150.0
        if kind == "spin_drag":
            # Drag rising with the spin ratio S = r |w| / |v| (K_S = 0.12 / m), the base Kd lowered
            # so that the drag at the throws' mean S (~0.45) is the starting model's: only the
            # spread of the drag over throws spinning differently is left to find.
            k_s = 0.12
            model = model.replace(flight_terms=model.flight_terms + ("spin_drag",))
            params = params.replace(drag_kd_per_m=params.drag_kd_per_m - np.float32(k_s * 0.45),
                                    extra={**params.extra, "drag_spin_kd_per_m": np.float32(k_s)})
    elif kind == "restitution":
        params = params.replace(table_restitution=np.float32(0.95))
    elif kind == "restitution_speed":
        # Harder bounces lose more: e = 0.876 - 0.08 s/m (v_n - 3 m/s), the starting model's e at
        # 3 m/s, so only the spread over the throws' approach speeds (2.6-3.4 m/s) is left to find.
        params = params.replace(extra={**params.extra, ball.TABLE_RESTITUTION_SLOPE: np.float32(0.08)})
    elif kind == "friction":
        # Coulomb table friction with per-throw top- and backspin, 1 s flights (a second bounce
        # near the table's end): zero-spin starts stop in other basins unless each throw's spin
        # is read off its first bounce (loop._spin_multistart).
        _, gao = ball.gao_model()
        model = model.replace(flight_terms=model.flight_terms + ("magnus",), table_impact="coulomb")
        params = params.replace(magnus_km=gao.magnus_km, table_friction=np.float32(0.25))
        spin = 100.0
        rig = synth.Rig(duration_s=1.0)
    elif kind == "grip":
        # A gripping table (tangential restitution 0.3, ball.TABLE_GRIP) under friction that
        # brings every bounce of these spinless throws to rolling: each leaves 30 % past it,
        # slower along the table and spinning faster than Coulomb's rolling cap allows, whatever
        # the friction; the spin the bounce gives lifts the ball after it (Magnus, as in the fit).
        _, gao = ball.gao_model()
        model = model.replace(flight_terms=model.flight_terms + ("magnus",), table_impact="coulomb")
        params = params.replace(magnus_km=gao.magnus_km, table_friction=np.float32(1.0),
                                extra={**params.extra, ball.TABLE_GRIP: np.float32(0.3)})
    elif kind == "normal_offset":
        # The table's normal force 3 mm ahead of the ball's centre (ball.TABLE_NORMAL_OFFSET) under
        # friction 0.25, which these spinless throws' bounces do not bring to rolling: friction alone
        # fixes the spin a sliding bounce gives by the speed it takes, the offset's torque takes spin
        # away at the same loss of speed (lift after the bounce, Magnus as in the fit).
        _, gao = ball.gao_model()
        model = model.replace(flight_terms=model.flight_terms + ("magnus",), table_impact="coulomb")
        params = params.replace(magnus_km=gao.magnus_km, table_friction=np.float32(0.25),
                                extra={**params.extra, ball.TABLE_NORMAL_OFFSET: np.float32(0.003)})
    elif kind == "offset_composite":
        # The normal offset (2 mm) under friction 0.3, +-120 rad/s spins and a 0.4 m/s wind along
        # the table, 0.8 s flights: once the spins and the wind have bent to a rigid contact, the
        # offset's neutral 0 is a local minimum (from it the fit stayed at 0.17 mm); only its probe
        # start (effects.Slot.probe, loop._refit_from_probes) reaches the true basin.
        _, gao = ball.gao_model()
        model = model.replace(flight_terms=model.flight_terms + ("magnus",), table_impact="coulomb")
        params = params.replace(magnus_km=gao.magnus_km, table_friction=np.float32(0.3),
                                wind_mps=np.asarray([0.0, 0.4, 0.0], np.float32),
                                extra={**params.extra, ball.TABLE_NORMAL_OFFSET: np.float32(0.002)})
        spin = 120.0
        rig = synth.Rig(duration_s=0.8, noise_m=0.0015)
    elif kind == "wind_field":
        # Air moving unevenly: a cross wind that falls off along the table, w_x = 1.0 m/s + 0.6 1/s
        # * y (1.7 m/s where the throws start, 1.0 m/s at the net, 0.7 m/s where they bounce): a
        # uniform wind (round 1) is most of it, not all.
        params = params.replace(wind_mps=np.asarray([1.0, 0.0, 0.0], np.float32), extra={
            **params.extra, ball.WIND_GRADIENT: np.asarray([0.0, 0.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], np.float32)})
    elif kind == "table_height":
        rig = synth.Rig(sensor_height_m=0.03)
    elif kind == "combo":
        # One effect of each kind at once: a wind, a livelier table, a table plane 2 cm off.
        params = params.replace(wind_mps=np.asarray([0.4, 0.0, 0.0], np.float32), table_restitution=np.float32(0.94))
        rig = synth.Rig(duration_s=0.8, noise_m=0.0015, sensor_height_m=0.02)
    tilt, bounce = None, None
    if kind in ("bounce_spin_scatter", "bounce_both"):
        # Spinning throws whose bounces add their own spin (30 rad/s per axis): the lift after each
        # bounce scatters from throw to throw; 1 mm noise. "bounce_both": their normals tilt too.
        bounce = {ball.TABLE_SPIN_KICK: _hidden_spin_kicks(seed, n)}
        rig = synth.Rig(noise_m=0.001)
        if kind == "bounce_both":
            # (0.9 s flights: over the 0.64 s rig's short flight after the bounce the tilts alone
            # fit both to 1.2x the floor)
            bounce[ball.TABLE_NORMAL_TILT] = _hidden_tilts(seed, n)
            rig = synth.Rig(noise_m=0.001, duration_s=0.9)
    if kind == "drag_scatter":
        # Flights whose drag does not repeat (balls that differ): each throw's Kd is the law's 0.141 plus
        # its own offset (sd 0.012 1/m, 8.5 %); 1 mm noise.
        bounce = {ball.DRAG_KD_OFFSET: _hidden_drag_offsets(seed, n)}
        rig = synth.Rig(noise_m=0.001)
    if kind == "bounce_scatter":
        # Bounces that do not repeat: each throw's table bounce turns about its own tilt of the
        # contact normal (15 mrad per axis, as the MPI launcher's bounces scatter), a zero-mean
        # scatter that no shared law carries; 1 mm noise, so the 0.64 s flights show it.
        tilt = _hidden_tilts(seed, n)
        rig = synth.Rig(noise_m=0.001)
    traj = synth.record(model, params, synth.throws(n, seed, spin), rig, seed, normal_tilt_rad=tilt, bounce=bounce)
    # Sensing errors of the data's frame and clock (the other sensing candidates): a frame tilted
    # 0.03 rad about x, lengths read 6 % long, timestamps running 4 % fast.
    if kind == "table_tilt":
        c, s = np.cos(0.03), np.sin(0.03)
        traj = traj.transformed(np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]), np.zeros(3))
    elif kind == "sensor_scale":
        traj = traj.transformed(1.06 * np.eye(3), np.zeros(3))
    elif kind == "sensor_strain":
        # a stereo calibration's axes sheared: z read as z + 0.02 y, half a strain, half a tilt
        traj = traj.transformed(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.02, 1.0]]), np.zeros(3))
    elif kind == "clock_rate":
        traj = dataclasses.replace(traj, t_s=traj.t_s / 1.04)     # true time = t (1 + 0.04)
    return traj


def _run(kind, seed, rig=None):
    traj = _data(kind, seed, rig)
    seg = segment.segment(traj)
    traj, seg, cuts = segment.split_at_unmodelled(traj, seg)      # as `ttjax sysid` does
    problem = loop.prepare(traj, seg, CONFIG)
    return problem, loop.search(problem, CONFIG, log=lambda m: None), cuts


@pytest.fixture(scope="module")
def results():
    return {}


# Default tier: one effect of flight (wind) and of contact (restitution);
# the long tier adds per-throw latents (spin, spin_drag, friction with spin), restitution_speed and
# the table's grip and its normal force's offset (each found after friction, which it needs: two
# rounds), the sensing errors (the table plane's height, a tilted frame, a length scale, skewed axes, a
# clock rate) and the scatters of last resort.
@pytest.mark.parametrize("kind, expected", [
    ("wind", {"wind"}),
    pytest.param("wind_field", {"wind_field"}, marks=SLOW),
    pytest.param("spin", {"magnus_spin"}, marks=SLOW),
    # (long tier since session 25: the clean-clone suite took 656 s, with the cold compile of this case 82 s;
    # the default tier keeps a flight and a contact effect, the frame's tests keep the table plane's height)
    pytest.param("table_height", {"table_height"}, marks=SLOW),
    ("restitution", {"table_restitution"}),
    # A scatter of each bounce (per-throw normal tilts): nothing deterministic explains it, so the
    # explanation of last resort, screened once the laws have nothing left, is found.
    # (long tier since session 24: with three values a throw it took the clean-clone suite past 600 s)
    pytest.param("bounce_scatter", {"bounce_scatter"}, marks=SLOW),
    # The same for the spin a bounce leaves with (per-throw spin changes, on spinning throws): found
    # after the throws' own spins.
    pytest.param("bounce_spin_scatter", {"bounce_spin_scatter"}, marks=SLOW),
    # Both at once: one explanation of last resort, the laws screened again, then the other.
    pytest.param("bounce_both", {"bounce_scatter", "bounce_spin_scatter"}, marks=SLOW),
    # A flight's own drag (per-throw drag offsets): the same, of flight.
    pytest.param("drag_scatter", {"drag_scatter"}, marks=SLOW),
    pytest.param("spin_drag", {"spin_drag"}, marks=SLOW),
    pytest.param("restitution_speed", {"restitution_speed"}, marks=SLOW),
    pytest.param("friction", {"table_friction"}, marks=SLOW),
    pytest.param("grip", {"table_grip"}, marks=SLOW),
    pytest.param("normal_offset", {"table_normal_offset"}, marks=SLOW),
    pytest.param("table_tilt", {"table_tilt"}, marks=SLOW),
    pytest.param("sensor_scale", {"sensor_scale"}, marks=SLOW),
    # Skewed axes (z read as z + 0.02 y): without sensor_strain a tilt and a wind fitted them at
    # 1.18x the floor, flagged unexplained (experiments/sysid/diag/NOTES.md).
    pytest.param("sensor_strain", {"sensor_strain"}, marks=SLOW),
    # Timestamps running fast scale every velocity by (1 + c) and every acceleration by (1 + c)^2:
    # quadratic drag (Kd in 1/m), Magnus with its free spin and the bounce look the same, gravity
    # looks (1 + c)^2 stronger, so a free gravity is an equal explanation of a clock rate.
    pytest.param("clock_rate", {"clock_rate", "gravity"}, marks=SLOW),
])
def test_finds_the_hidden_effect(kind, expected):
    problem, res, _ = _run(kind, seed=SEEDS[kind])
    accepted = set(res["final"].effects)
    floor = problem.seg.noise_floor_m
    assert accepted & expected, (kind, accepted, [(s["effect"], s["holdout_rmse_m"]) for s in res["steps"]])
    assert res["final"].holdout_rmse <= 1.2 * floor, (res["final"].holdout_rmse, floor)
    assert res["baseline"].holdout_rmse > 1.5 * floor
    if kind == "bounce_scatter":
        # the spread read back (the hidden tilts' RMS per axis, 12.7 and 9.35 mrad of a 15 mrad draw)
        # goes into the ball model for the envs
        final = res["final"]
        spread = E.normal_scatter(final.local, final.local_sd)
        np.testing.assert_allclose(spread, np.sqrt(np.mean(_hidden_tilts(SEEDS[kind], N_TRAJ) ** 2, 0)), rtol=0.1)
        params = E.final_ball_params(problem.base_params, problem.fixed, final.shared, final.effects, final.local,
                                     final.local_sd)
        np.testing.assert_allclose(params.extra[ball.TABLE_NORMAL_SCATTER], spread, rtol=1e-5)
    if kind == "bounce_both":
        assert expected <= accepted, accepted
    if kind == "drag_scatter":
        # the spread read back about the law (about the throws' mean where a free Kd took that)
        final = res["final"]
        hidden = _hidden_drag_offsets(SEEDS[kind], N_TRAJ)
        if "drag_coefficient" in accepted:
            hidden = hidden - hidden.mean()
        spread = E.scatter(final.local, final.local_sd, ball.DRAG_KD_OFFSET)
        np.testing.assert_allclose(spread, np.sqrt(np.mean(hidden ** 2)), rtol=0.2)
        params = E.final_ball_params(problem.base_params, problem.fixed, final.shared, final.effects, final.local,
                                     final.local_sd)
        assert float(params.extra[ball.DRAG_KD_SCATTER]) == pytest.approx(float(spread[0]), rel=1e-5)
    if kind == "bounce_spin_scatter":
        final = res["final"]
        spread = E.scatter(final.local, final.local_sd, ball.TABLE_SPIN_KICK)
        hidden = np.sqrt(np.mean(_hidden_spin_kicks(SEEDS[kind], N_TRAJ) ** 2, 0))
        # the components across the flight and about the normal show in the lift after the bounce;
        # the one along the flight (y) gives none
        np.testing.assert_allclose(spread[[0, 2]], hidden[[0, 2]], rtol=0.2)
        params = E.final_ball_params(problem.base_params, problem.fixed, final.shared, final.effects, final.local,
                                     final.local_sd)
        np.testing.assert_allclose(params.extra[ball.TABLE_SPIN_SCATTER], spread, rtol=1e-5)


@SLOW
def test_a_candidate_near_significance_on_the_subset_is_confirmed_on_all():
    """LoopConfig.confirm_z: a candidate that the search subset finds only nearly significant is
    tested again on every trajectory by the same rule, and accepted there. A 0.3 m/s wind on 24
    throws, a 6-throw subset, and a bar raised for the test (z 21: the subset scores the wind's
    held-out error z ~11 and its forecast z ~20, which since the rule also passes on the forecast
    alone (9a68496) a bar of 16 let through on the subset; all 24 throws: held-out z ~21, forecast
    z ~34). Magnus with a free spin explains the subset about as well (z ~11, a gain within the
    equal margin) and passes on all too: the re-test takes the simpler, shared explanation."""
    traj = _data("wind", 1, n=24, wind_mps=0.3)
    seg = segment.segment(traj)
    traj, seg, _ = segment.split_at_unmodelled(traj, seg)
    cfg = dataclasses.replace(CONFIG, search_trajectories=6, significance_z=21.0, confirm_z=8.0, seed=2)
    problem = loop.prepare(traj, seg, cfg)
    res = loop.search(problem, cfg, log=lambda m: None)
    wind = [s for s in res["steps"] if s["effect"] == "wind" and "paired_z" in s]
    assert wind and wind[0]["accepted"] and not wind[0]["significant"]      # not on the subset alone
    assert max(wind[0]["paired_z"], wind[0]["forecast_paired_z"]) < cfg.significance_z
    confirmed = wind[0]["on_all_trajectories"]
    assert confirmed["significant"] and confirmed["n_trajectories"] == 24
    assert max(confirmed["paired_z"], confirmed["forecast_paired_z"]) > cfg.significance_z
    assert res["final"].effects == ("wind",)
    assert res["final"].holdout_rmse <= 1.2 * problem.seg.noise_floor_m


@SLOW
def test_a_wind_at_a_low_frame_rate_is_found_not_a_free_spin():
    """30 Hz (about 20 frames a throw): from the baseline optimum, whose initial states have bent
    to absorb the wind, the wind's screen fit took no step (7.1 mm, the baseline's) while a free spin
    per throw fitted to the floor, so the search named magnus_spin (forecast 8.7 mm against the
    wind's 4.4 through the CLI). A stalled candidate is screened again from the early-flight states
    (loop._stalled, loop._refit_from_early_states), and the kept ones start their selection fits
    from the better of the two."""
    rig = synth.Rig(rate_hz=30, duration_s=0.8, noise_m=0.002, substeps=16)
    traj = _data("wind", 7, rig=rig, n=40, wind_mps=0.5)
    seg = segment.segment(traj)
    traj, seg, _ = segment.split_at_unmodelled(traj, seg)
    cfg = loop.LoopConfig(max_rounds=2)       # the CLI's search: 32 of the 40 throws, 4 folds
    problem = loop.prepare(traj, seg, cfg)
    res = loop.search(problem, cfg, log=lambda m: None)
    assert res["final"].effects == ("wind",), [(s["effect"], s.get("holdout_rmse_m")) for s in res["steps"]]
    assert res["final"].holdout_rmse <= 1.2 * problem.seg.noise_floor_m


@SLOW
def test_a_contact_law_whose_neutral_value_is_a_local_minimum_is_found_from_its_probe_start():
    """Four effects at once (friction, free spins, a wind, the normal offset), 40 throws, the CLI's
    search (6 rounds, 32 searched, 4 folds, its automatic 8 ms step). Before the probe start the
    offset was screened every round after friction without lowering the in-sample error, and the
    loop ended at 1.80x the floor with restitution_speed in its place. With it (session 18): round 5
    takes the offset (screen 4.9 -> 3.5 mm), D 2.003 mm, wind 0.402 m/s, friction 0.2997, held-out
    0.97x the floor, 208 s through the CLI on 2 cores (650 s in this test, one XLA device)."""
    traj = _data("offset_composite", 11, n=40)
    seg = segment.segment(traj)
    traj, seg, _ = segment.split_at_unmodelled(traj, seg)
    cfg = loop.LoopConfig(fit_dt_s=loop.auto_fit_step(traj))
    problem = loop.prepare(traj, seg, cfg)
    res = loop.search(problem, cfg, log=lambda m: None)
    final = res["final"]
    assert {"table_friction", "magnus_spin", "wind", "table_normal_offset"} <= set(final.effects), final.effects
    offset = float(final.shared[loop.E.SHARED_INDEX[ball.TABLE_NORMAL_OFFSET]][0])
    assert abs(offset - 0.002) < 0.0003, offset
    assert final.holdout_rmse <= 1.2 * problem.seg.noise_floor_m


def test_an_effect_that_a_simpler_one_explains_as_well_is_replaced():
    """The backward check (loop._prune): restitution_speed fitted to throws off a table whose
    restitution does not depend on the speed (e 0.95) fits them no better than table_restitution,
    whose parameter it nests, so the check takes the simpler set; the effect that is needed stays."""
    traj = _data("restitution", SEEDS["restitution"])
    seg = segment.segment(traj)
    traj, seg, _ = segment.split_at_unmodelled(traj, seg)
    problem = loop.prepare(traj, seg, CONFIG)
    idx = np.arange(problem.traj.n_trajectories)
    over = loop.evaluate(problem, [("restitution_speed",)], idx, CONFIG)[0]
    steps = []
    pruned, deferred = loop._prune(problem, CONFIG, over, idx, 3, steps, log=lambda m: None)
    assert pruned.effects == ("table_restitution",) and deferred == []
    taken = [s for s in steps if s["removed"]]
    assert [s["check"] for s in taken] == ["table_restitution instead of restitution_speed"]
    assert any(s["check"] == "without table_restitution" and not s["removed"] for s in steps)
    assert pruned.holdout_rmse <= 1.2 * problem.seg.noise_floor_m
    # The same effect, had the search taken it on every trajectory's evidence (significant there, not on
    # the subset), is not the subset's to take out: it stays, and its check goes to all trajectories.
    confirmed = [{"effect": "restitution_speed", "accepted": True, "round": 2,
                  "on_all_trajectories": {"significant": True}}]
    kept, deferred = loop._prune(problem, CONFIG, over, idx, 3, confirmed, log=lambda m: None)
    assert kept.effects == ("restitution_speed",) and deferred == ["restitution_speed"]
    assert not any(s.get("removed") for s in confirmed)


def test_an_effect_that_all_trajectories_do_not_support_is_removed():
    """loop._recheck_on_all, the re-test of an effect the search subset accepted by a small margin:
    a wind fitted to throws that had none is held against the set without it on every trajectory
    and removed there, and the forward step that accepted it says so."""
    traj = _data("control", 7)
    seg = segment.segment(traj)
    traj, seg, _ = segment.split_at_unmodelled(traj, seg)
    problem = loop.prepare(traj, seg, CONFIG)
    windy = loop.evaluate(problem, [("wind",)], np.arange(problem.traj.n_trajectories), CONFIG)[0]
    steps = [{"effect": "wind", "accepted": True, "round": 1, "paired_z": 3.5}]
    current, on_all = loop._recheck_on_all(problem, CONFIG, windy, windy, ["wind"], 2, steps, log=lambda m: None)
    assert current.effects == () and on_all.effects == ()
    assert steps[0]["removed_in_round"] == 2
    assert steps[1]["check"] == f"without wind on all {problem.traj.n_trajectories}" and steps[1]["removed"]
    assert on_all.holdout_rmse <= 1.2 * problem.seg.noise_floor_m


@SLOW
def test_an_effect_taken_early_as_a_compensation_gives_way_to_the_simpler_one():
    """Three effects at once (wind, restitution 0.94, the table plane 2 cm high) on 40 throws: the
    first round takes restitution_speed (its slope stands in for what the wind and the height do to
    the bounces) and the later rounds find the height and the wind; the backward check then
    replaces restitution_speed by table_restitution (slope fitted ~0). In session 13's run: final
    held-out 2.61 mm against a floor of 2.65 mm."""
    traj = _data("combo", 5, n=40)
    seg = segment.segment(traj)
    traj, seg, _ = segment.split_at_unmodelled(traj, seg)
    cfg = loop.LoopConfig(max_rounds=4)        # the CLI's defaults otherwise
    problem = loop.prepare(traj, seg, cfg)
    res = loop.search(problem, cfg, log=lambda m: None)
    assert set(res["final"].effects) == {"wind", "table_restitution", "table_height"}, res["final"].effects
    gone = {s["effect"]: s for s in res["steps"] if s.get("removed_in_round")}
    assert "restitution_speed" in gone and gone["restitution_speed"]["round"] == 1, list(gone)
    # a sensor strain taken on the way as a stand-in (session 19) may go too; nothing gone comes back
    assert set(gone) <= {"restitution_speed", "sensor_strain"} and not set(gone) & set(res["final"].effects)
    assert res["final"].holdout_rmse <= 1.2 * problem.seg.noise_floor_m


def test_control_adds_nothing():
    problem, res, cuts = _run("control", seed=7)
    assert res["final"].effects == () and cuts["unmodelled_impacts"] == 0
    assert res["final"].holdout_rmse <= 1.2 * problem.seg.noise_floor_m


def test_impacts_the_model_cannot_make_are_cut_not_explained():
    """Nothing missing from the physics, but a board at the robot end that the throws hit (a
    paddle held in the way): the trajectories are cut at those impacts (the flight after one kept
    where it has 12 inliers), and the loop reaches the floor with nothing added."""
    rig = synth.Rig(paddle=synth.board())
    traj = _data("control", 7, rig)
    seg = segment.segment(traj)
    hit = np.isfinite(seg.impact_t_s) & ~segment.modelled_impacts(seg)
    assert hit.any(1).sum() >= N_TRAJ // 2          # the board is in the way of most throws
    problem, res, cuts = _run("control", 7, rig)
    assert cuts["unmodelled_impacts"] == hit.sum() and cuts["pieces"] > N_TRAJ
    assert any("/" in i for i in problem.traj.traj_id)
    assert not (np.isfinite(problem.seg.impact_t_s) & ~segment.modelled_impacts(problem.seg)).any()
    assert res["final"].effects == ()
    assert res["final"].holdout_rmse <= 1.2 * problem.seg.noise_floor_m


def test_cli_end_to_end_writes_report_and_loadable_model(tmp_path):
    """Control data through `ttjax sysid`: report.json has the issue's schema, the PNGs exist,
    and ball_model.json loads in ttjax.ball and `ttjax ball --model`. At the 16 ms fit step of this
    file's LoopConfig (the 12 throws' automatic step is 8 ms, test_auto_fit_step_... checks that
    choice): the fit's kernels are those the loop tests above compiled, not a second set."""
    traj = _data("control", seed=11)
    csv = tmp_path / "throws.csv"
    synth.write_csv(traj, csv)
    out = tmp_path / "fit"
    assert main(["sysid", str(csv), "--out", str(out), "--folds", "3", "--search-trajectories", str(N_TRAJ),
                 "--max-rounds", "1", "--fit-step-ms", "16"]) == 0
    rep = json.loads((out / "report.json").read_text())
    for key in ("n_trajectories", "n_points", "outliers_rejected", "noise_floor_m", "baseline", "steps",
                "final", "unexplained", "diagnosis"):
        assert key in rep
    for key in ("terms", "rmse_m", "holdout_rmse_m", "forecast_rmse_m"):
        assert key in rep["baseline"] and key in rep["final"]
    assert "params" in rep["final"] and rep["n_trajectories"] == N_TRAJ
    assert all(set(s) >= {"effect", "holdout_rmse_m", "forecast_rmse_m", "accepted"} for s in rep["steps"])
    assert rep["outliers_rejected"] > 0
    for png in rep["diagnosis"]["plots"]:
        assert (out / png).stat().st_size > 1000
    # fit.npz: the model's positions and the data per point, each trajectory's quantities
    fit = np.load(out / "fit.npz")
    inl = fit["inlier"]
    r = (fit["final_pred_m"] - fit["pos_m"])[inl]
    assert np.sqrt(np.mean(np.sum(r ** 2, -1))) == pytest.approx(rep["final"]["rmse_m"], rel=1e-3)
    assert fit["final_local"].shape == (rep["n_trajectories"], E.N_LOCAL) and len(fit["traj_id"]) == rep["n_trajectories"]
    # Flights above 3x the floor are flagged by id: exactly those of fit.npz's per-flight RMS.
    d2 = np.where(inl, np.sum((fit["final_pred_m"] - fit["pos_m"]) ** 2, -1), 0.0)
    per = np.sqrt(d2.sum(1) / np.maximum(inl.sum(1), 1))
    over = {str(i) for i, r_i, n in zip(fit["traj_id"], per, inl.sum(1)) if n and r_i > 3 * rep["noise_floor_m"]}
    assert {f["id"] for f in rep["diagnosis"]["flagged_flights"]} == over
    # No fitted quantity of the control ends on its bound (and the report says which would).
    assert rep["diagnosis"]["on_bounds"] == []
    model, params = ball.load_model(out / "ball_model.json")
    assert model.table_impact in ("restitution", "coulomb")
    assert main(["ball", "--model", str(out / "ball_model.json"), "--p0", "0", "1.2", "0.4", "--v0", "0", "-4.5", "1",
                 "--duration", "0.5", "--out", str(tmp_path / "traj.csv")]) == 0


def test_table_bounces_stay_modelled_under_a_frame_error():
    """The cut must not take a table bounce for an unmodelled impact when the data's table sits
    higher or tilted (a sensing effect the loop is still to find): bounces are judged against the
    plane of the data's own down-then-up impacts."""
    shifted = _data("control", 7, synth.Rig(sensor_height_m=0.08))
    tilt = 0.06
    rot = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(tilt), -np.sin(tilt)], [0.0, np.sin(tilt), np.cos(tilt)]])
    tilted = _data("control", 7).transformed(rot, np.zeros(3))
    for traj in (shifted, tilted):
        seg = segment.segment(traj)
        found = np.isfinite(seg.impact_t_s)
        assert found.sum() >= N_TRAJ and segment.modelled_impacts(seg)[found].all()


def test_auto_fit_step_is_fine_for_small_sets_and_coarse_at_the_speed_bar(shared_data):
    """`ttjax sysid --fit-step-ms auto`: 8 ms where trajectories x duration is at most 150 s (a
    12-throw simulated set), 16 ms for the 300 one-second throws of rig_a (the speed bar's size)."""
    from ttjax.sysid import io

    assert loop.auto_fit_step(_data("wind", SEEDS["wind"])) == loop.FIT_STEP_FINE_S == 0.008
    assert loop.auto_fit_step(io.load_csv(shared_data / "rig_a.csv")) == loop.FIT_STEP_COARSE_S == 0.016
