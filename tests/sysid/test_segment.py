"""Segmentation on ttjax.ball trajectories with known noise and false detections, and on the
recorded sets: noise floor, outliers and the bounce are recovered from the data alone."""

import dataclasses

import numpy as np
import pytest

from ttjax import ball
from ttjax.sysid import io, segment, synth


@pytest.fixture(scope="module")
def simulated():
    model, params = ball.isr_model()
    rig = synth.Rig(noise_m=0.002, outlier_fraction=0.03, missing_fraction=0.1)
    state0 = synth.throws(24, seed=3)
    return synth.record(model.replace(integrator="rk4", dt_s=0.002), params, state0, rig, seed=3), rig


def test_noise_floor_outliers_and_bounce_recovered(simulated):
    traj, rig = simulated
    seg = segment.segment(traj)
    # Per-axis sigma within 15 % of the simulated detector noise, from the data alone.
    assert np.allclose(seg.noise_sigma_m, rig.noise_m, rtol=0.15), seg.noise_sigma_m
    assert np.isclose(seg.noise_floor_m, rig.noise_m * np.sqrt(3), rtol=0.15)
    # One table bounce per throw, with the ball centre one radius above the table.
    assert (seg.impact_is_table.sum(1) == 1).mean() >= 0.9
    z = seg.impact_pos_m[seg.impact_is_table][:, 2]
    assert abs(np.median(z) - params_radius()) < 0.005
    # Injected false detections are 15 cm off: nearly all found, few good points lost.
    assert seg.outliers_rejected >= 0.8 * 0.03 * traj.n_points
    assert seg.outliers_rejected <= 0.03 * traj.n_points * 1.5


def test_bounces_found_in_noisy_data():
    """6 mm of detector noise at 125 Hz: the two sides' velocities over 6-sample windows disagree
    by ~1.7 m/s everywhere, and 6x that hid every bounce (2 of 40 found); the windows grow until
    the threshold is below a slow bounce's jump, and the bounces are found on the table plane."""
    model, params = ball.isr_model()
    rig = synth.Rig(duration_s=0.8, noise_m=0.006)
    traj = synth.record(model.replace(integrator="rk4", dt_s=0.002), params, synth.throws(40, 7), rig, 7)
    seg = segment.segment(traj)
    table = seg.impact_is_table & np.isfinite(seg.impact_t_s)
    assert table.any(1).mean() >= 0.9
    z = seg.impact_pos_m[table][:, 2]
    assert abs(np.median(z) - params_radius()) < 0.01
    assert np.isclose(seg.noise_floor_m, rig.noise_m * np.sqrt(3), rtol=0.15)


def test_bounces_found_at_a_low_frame_rate():
    """30 Hz: six samples a side span 0.2 s and reach across a net hit before the bounce or the
    recording's end after it, and the threshold (5.1 m/s) hid half the bounces (21 of 40 found);
    shorter side windows are tried next, and the bounces are found on the table plane."""
    model, params = ball.isr_model()
    rig = synth.Rig(rate_hz=30, duration_s=0.8, noise_m=0.002, substeps=16)
    traj = synth.record(model.replace(integrator="rk4", dt_s=0.002), params, synth.throws(40, 7), rig, 7)
    seg = segment.segment(traj)
    table = seg.impact_is_table & np.isfinite(seg.impact_t_s)
    assert table.any(1).sum() >= 30
    assert abs(np.median(seg.impact_pos_m[table][:, 2]) - params_radius()) < 0.005


def test_dense_false_detections_leave_the_real_flight():
    """10 % of frames false, 15 % missing: several false detections often share a window, which
    then condemns the real points beside them; rejecting only the worst of a neighbourhood per
    pass keeps them (all at once, one throw lost its first 28 real points and its bounce, and the
    set fitted at 13.5 mm against a 2.6 mm floor)."""
    model, params = ball.isr_model()
    rig = synth.Rig(duration_s=0.8, noise_m=0.0015, outlier_fraction=0.10, missing_fraction=0.15)
    traj, false = synth.record(model.replace(integrator="rk4", dt_s=0.002), params, synth.throws(40, 7), rig, 7,
                               truth=True)
    seg = segment.segment(traj)
    real = traj.valid & ~false
    # False detections that land within a few noise sigmas of the flight are harmless; the rest go.
    clear = false & (np.abs(traj.pos_m - _true_positions(traj, false)).max(-1) > 0.02)
    assert (clear & seg.inlier).sum() <= 0.02 * clear.sum()
    assert (real & ~seg.inlier).sum() <= 0.01 * real.sum()
    assert (seg.impact_is_table & np.isfinite(seg.impact_t_s)).any(1).mean() >= 0.9


def test_a_ball_still_in_the_hand_is_not_fitted_as_a_flight():
    """Recordings that start while the thrower still holds the ball (0.3 s, moving slowly): the
    throw is an impact no surface of the model makes, and the held part before it, which no
    ballistic state can fly, is dropped (kept, it took the fit of a set to 6.6x its floor)."""
    model, params = ball.isr_model()
    rig = synth.Rig(duration_s=0.6, noise_m=0.0015)
    thrown = synth.record(model.replace(integrator="rk4", dt_s=0.002), params, synth.throws(12, 5), rig, 5)
    rng = np.random.default_rng(0)
    th = np.arange(38) / rig.rate_hz
    ts, ps, lines = [], [], []
    for i in range(thrown.n_trajectories):
        v = thrown.valid[i]
        p0 = thrown.pos_m[i, 0]
        hand = p0 + np.stack([0.02 * np.sin(3 * th), 0.05 * (th - th[-1]), 0.03 * np.sin(5 * th)], 1)
        ts.append(np.concatenate([th, th[-1] + 1 / rig.rate_hz + thrown.t_s[i][v]]))
        ps.append(np.concatenate([hand + rng.normal(0, rig.noise_m, hand.shape), thrown.pos_m[i][v]]))
        lines.append(np.arange(len(ts[-1])) + 2)
    traj = io.Trajectories.pack("held", thrown.traj_id, ts, ps, lines, np.zeros(thrown.n_trajectories))
    cut, _, info = segment.split_at_unmodelled(traj, segment.segment(traj))
    assert info["pieces_not_in_free_flight"] == thrown.n_trajectories
    assert info["points_not_in_free_flight"] >= 0.9 * 38 * thrown.n_trajectories
    assert cut.n_trajectories == thrown.n_trajectories
    assert np.all(cut.valid.sum(1) >= thrown.valid.sum(1) - 3)    # each throw kept, whole
    # The thrown flights themselves are never judged held (rig_a's throws neither: their fast,
    # lifted flights fall at 2-3 m/s^2).
    assert segment.split_at_unmodelled(thrown, segment.segment(thrown))[2]["pieces_not_in_free_flight"] == 0


def _true_positions(traj, false):
    """Each point's flight position, interpolated from the real detections of its trajectory."""
    out = np.zeros_like(traj.pos_m)
    for i in range(traj.n_trajectories):
        ok = traj.valid[i] & ~false[i]
        for a in range(3):
            out[i, :, a] = np.interp(traj.t_s[i], traj.t_s[i][ok], traj.pos_m[i][ok, a])
    return out


def test_false_detections_clustered_at_a_bounce_leave_the_real_points_and_the_bounce():
    """Three false detections within 10 frames before a bounce (a reflection on the table, say):
    each point is judged by windows of its neighbouring inliers, so the real points between the
    false ones stay in and the bounce is found. (With windows of neighbouring samples, the code
    before session 13, these 12 throws lost 44 real points and 11 of the 12 bounces.)"""
    model, params = ball.isr_model()
    rig = synth.Rig(noise_m=0.0015, outlier_fraction=0.0, missing_fraction=0.0)
    traj = synth.record(model.replace(integrator="rk4", dt_s=0.002), params, synth.throws(12, seed=3), rig, seed=3)
    clean = segment.segment(traj)
    assert np.isfinite(clean.impact_t_s[:, 0]).all()
    k = np.searchsorted(traj.t_s[0], clean.impact_t_s[:, 0])          # first frame after each bounce
    pos = traj.pos_m.copy()
    rng = np.random.default_rng(0)
    false = np.stack([k - 10, k - 7, k - 2], axis=1)
    for i in range(traj.n_trajectories):
        pos[i, false[i]] += rng.normal(0.0, 0.15, (3, 3))
    seg = segment.segment(dataclasses.replace(traj, pos_m=pos))
    flagged = ~seg.inlier & traj.valid
    is_false = np.zeros_like(flagged)
    np.put_along_axis(is_false, false, True, axis=1)
    assert flagged[is_false].all()                          # every false detection found
    assert (flagged & ~is_false).sum() <= 2                 # and (nearly) no real point lost
    assert np.allclose(seg.impact_t_s[:, 0], clean.impact_t_s[:, 0], atol=0.005)


def params_radius():
    return float(ball.isr_model()[1].radius_m)


def test_recorded_sets_segment(shared_data):
    rig_a = io.load_csv(shared_data / "rig_a.csv")
    seg = segment.segment(rig_a)
    assert rig_a.n_trajectories == 300
    assert 0.001 < seg.noise_floor_m < 0.01
    assert (seg.impact_is_table.sum(1) >= 1).mean() > 0.95
    assert seg.outliers_rejected > 0


@pytest.mark.parametrize("friction", [1.0, 0.1])
def test_bounce_reads_the_spin(friction):
    """The spin before a Coulomb bounce from the bounce's tangential velocity change: exact up to
    the noise when the bounce ends rolling (high friction); for a sliding bounce (low friction)
    the rolling reading is off and a larger slip in the same direction comes closer."""
    from ttjax.ball.params import shell_inertia_factor

    _, gao = ball.gao_model()
    model, params = ball.isr_model()
    model = model.replace(integrator="rk4", dt_s=0.002, table_impact="coulomb",
                          flight_terms=model.flight_terms + ("magnus",))
    params = params.replace(table_friction=np.float32(friction), magnus_km=gao.magnus_km)
    state0 = synth.throws(16, seed=5, spin_radps=100.0)
    traj = synth.record(model, params, state0, synth.Rig(noise_m=0.001), seed=5)
    seg = segment.segment(traj)
    est = segment.bounce_spin(traj, seg, float(params.radius_m), shell_inertia_factor(), (1.0, 2.0, 4.0))
    true = np.asarray(state0.spin)
    ok = np.all(np.isfinite(est[:, 0]), axis=-1)
    assert ok.sum() >= 12
    # Table-parallel components only: the spin about the normal leaves no mark on the bounce.
    err = np.linalg.norm(est[ok][:, :, :2] - true[ok][:, None, :2], axis=-1)      # (n, scales) rad/s
    size = np.linalg.norm(true[ok][:, :2], axis=-1)
    if friction >= 1.0:
        assert np.all(err[:, 0] <= 5.0 + 0.15 * size), (err[:, 0], size)
    else:
        best = err.min(1)
        assert np.median(best) < 0.6 * np.median(size), (best, size)
        assert np.median(err[:, 0]) > np.median(best)


def test_fits_resolve_two_contacts_per_step_only_where_the_data_show_net_hits():
    from ttjax.sysid import loop

    model, params = ball.isr_model()
    model = model.replace(integrator="rk4", dt_s=0.002)
    rig = synth.Rig(duration_s=0.8, noise_m=0.0015)
    # Throws from 0.3-0.5 m up bounce on the robot half: none meets the net; the same throws started
    # 0.2 m lower: 10 of 12 meet it.
    clear = synth.throws(12, 3)
    low = clear.replace(pos=clear.pos.at[:, 2].add(-0.2))
    picks = {}
    for name, state0 in (("clear", clear), ("low", low)):
        traj = synth.record(model, params, state0, rig, 3)
        seg = segment.segment(traj)
        picks[name] = (int(segment.at_net(seg).any(1).sum()), loop.contacts_per_step(seg, loop.LoopConfig()))
    assert picks["clear"] == (0, 1), picks
    assert picks["low"][0] >= 6 and picks["low"][1] == 2, picks
    assert loop.contacts_per_step(seg, loop.LoopConfig(fit_contacts_per_step=1)) == 1


def _touched_throws(after_bounce_s: float, duration_s: float, seed: int):
    """Throws with a soft racket touch (2.5 m/s, sideways and backward) `after_bounce_s` after the bounce
    in every other one (those with 0.12 s of flight after it): the trajectories, their segmentation,
    which are touched, and when."""
    model, params = ball.isr_model()
    rig = synth.Rig(duration_s=duration_s, noise_m=0.002, outlier_fraction=0.02)
    traj = synth.record(model.replace(integrator="rk4", dt_s=0.002), params, synth.throws(24, seed), rig, seed)
    bounce = segment.segment(traj).first_table_impact_t_s()
    t_touch = bounce + after_bounce_s
    touched = (np.arange(traj.n_trajectories) % 2 == 0) & np.isfinite(bounce) & (t_touch + 0.12 < traj.t_s.max(1))
    after = touched[:, None] & (traj.t_s > t_touch[:, None]) & traj.valid
    dv = np.array([1.5, 2.0, 0.0])
    traj = dataclasses.replace(traj, pos_m=traj.pos_m + np.where(after[..., None], (traj.t_s - t_touch[:, None])[..., None] * dv, 0.0))
    return traj, segment.segment(traj), touched, t_touch


def test_a_soft_racket_touch_under_the_sets_threshold_is_cut():
    """A racket touching the ball softly (a 2.5 m/s velocity change in the air, well away from the table)
    sits under the jump threshold that 2 mm of noise at 125 Hz sets for the whole set; each trajectory's
    own threshold finds it, and the flight is cut there. Untouched throws are not cut."""
    traj, seg, touched, t_touch = _touched_throws(0.14, 0.9, 5)   # 1.2 side windows after the bounce: the ball ~20 cm up
    with np.errstate(invalid="ignore"):     # the set's threshold misses the touches
        assert not (np.abs(seg.impact_t_s - t_touch[:, None]) < 0.02)[touched].any()
    weak, weak_t = segment.weak_unmodelled_impacts(traj, seg)
    found = np.array([bool(np.any(np.abs(weak_t[i][weak[i]] - t_touch[i]) < 0.02)) for i in range(len(weak))])
    assert touched.sum() >= 8
    assert found[touched].mean() >= 0.8, (found[touched], t_touch[touched])
    assert not weak[~touched].any()
    pieces, _, info = segment.split_at_unmodelled(traj, seg)
    assert info["weak_unmodelled_impacts"] == int(weak.sum())
    assert pieces.n_trajectories == traj.n_trajectories + int(weak.sum())


@pytest.mark.parametrize("after_bounce_s, duration_s", [(0.10, 0.9), (0.19, 0.75)])
def test_a_soft_racket_touch_soon_after_the_bounce_is_cut(after_bounce_s, duration_s):
    """The weak-hit search fits each side inside its own flight. 0.10 s after the bounce (1.04 side windows:
    the cell's throws 86 and 263) the search used to ignore every point, because fits reaching across the
    bounce showed its kink there; in short recordings (0.75 s, a touch 0.19 s after the bounce: throw 276)
    those tails raised the trajectory's median jump, its threshold, over the touch (0 of 12 found either
    way). Each touch is found within 1.5 samples of its time, and no untouched throw is cut (their net hits
    a few samples before the bounce, merged with it, leave a side lobe in the free flight before them,
    whose window does not fit one parabola)."""
    traj, seg, touched, t_touch = _touched_throws(after_bounce_s, duration_s, 5)
    with np.errstate(invalid="ignore"):     # the set's threshold misses the touches
        assert not (np.abs(seg.impact_t_s - t_touch[:, None]) < 0.02)[touched].any()
    weak, weak_t = segment.weak_unmodelled_impacts(traj, seg)
    found = np.array([bool(np.any(np.abs(weak_t[i][weak[i]] - t_touch[i]) < 0.012)) for i in range(len(weak))])
    assert touched.sum() >= 10
    assert found[touched].mean() >= 0.9, (found[touched], t_touch[touched])
    assert weak[touched].sum() == found[touched].sum()      # nothing else cut in the touched throws
    assert not weak[~touched].any()


def test_a_trajectory_keeps_every_impact_and_a_toss_is_recognised():
    """A ball bouncing along the table for 2.5 s has 7 or more bounces, all kept (until 2026-12-25 the first
    four were, and everything after them was one segment); a slow rising flight (a serve's toss) is a toss,
    a throw toward the robot is not (segment.tosses)."""
    import jax.numpy as jnp

    model, params = ball.isr_model()
    model = model.replace(integrator="rk4", dt_s=0.002)
    # one bouncing along the table, a toss behind its end, a throw toward the robot: one compiled recording
    state = ball.BallState(pos=jnp.asarray([[0.0, -1.0, 0.4], [0.2, 1.6, 0.2], [0.0, 1.2, 0.4]], jnp.float32),
                           vel=jnp.asarray([[0.05, 0.4, 0.0], [0.1, -0.1, 2.5], [0.3, -4.5, 0.8]], jnp.float32),
                           spin=jnp.zeros((3, 3), jnp.float32))
    rec = synth.record(model, params, state, synth.Rig(duration_s=2.5, noise_m=0.001, outlier_fraction=0.0), 1)
    bouncing = rec.subset(np.array([0]))
    seg = segment.segment(bouncing)
    table = seg.impact_is_table & segment.modelled_impacts(seg)
    assert table.sum() >= 7 and seg.impact_t_s.shape[1] >= 7, np.round(seg.impact_t_s, 3)
    assert segment.split_at_unmodelled(bouncing, seg)[2]["impacts"]["table_bounces"] == table.sum()
    flights = rec.subset(np.array([1, 2]))
    early = flights.valid & (flights.t_s < 0.45)            # the toss until the serve's hit, the throw to its bounce
    flights = dataclasses.replace(flights, valid=early)
    assert segment.tosses(flights, segment.segment(flights)).tolist() == [True, False]
