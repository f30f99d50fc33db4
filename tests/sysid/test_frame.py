"""`--frame auto` (ttjax.sysid.frame.to_world): data in another lab's frame are brought to the
world frame from the bounces (height, direction of play) and, where the data show them, the net
hits (the net's place along the table, which ball flight over an open table cannot show)."""

import numpy as np
import pytest

from ttjax import ball
from ttjax import constants as C
from ttjax.sysid import frame, segment, synth

YAW_DEG, OFFSET_M = 37.0, np.array([0.3, -0.2, 0.76])


@pytest.fixture(scope="module")
def world():
    """40 throws (seed 9): two of them hit the net (the ball crosses it below its top)."""
    model, params = ball.isr_model()
    rig = synth.Rig(duration_s=0.8, noise_m=0.0015)
    return synth.record(model.replace(integrator="rk4", dt_s=0.002), params, synth.throws(40, 9), rig, 9)


def _lab(traj):
    yaw = np.deg2rad(YAW_DEG)
    rot = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    return traj.transformed(rot, OFFSET_M)


def _along_table_error(moved, world):
    d = (moved.pos_m - world.pos_m)[world.valid]
    return float(np.median(d[:, 1])), float(np.median(d[:, 2]))


def test_net_hits_place_the_net(world):
    lab = _lab(world)
    moved, _, info = frame.to_world(lab, segment.segment(lab))
    assert info["net_from_hits"]
    assert abs(info["yaw_deg"] + YAW_DEG) < 1.5 and abs(info["table_height_in_data_m"] - OFFSET_M[2]) < 0.005
    dy, dz = _along_table_error(moved, world)
    assert abs(dy) < 0.03 and abs(dz) < 0.005, (dy, dz)


def test_without_net_hits_the_bounces_place_the_table(world):
    """The same throws without the two that hit the net: nothing shows the net, so the median
    bounce goes to the middle of the robot half, as before net hits were read."""
    seg = segment.segment(world)
    first = seg.impact_t_s[:, 0]
    net_hit = np.isfinite(first) & ~seg.impact_is_table[:, 0]
    net_hit |= np.array([np.any((np.abs(world.pos_m[i, world.valid[i], 1]) < 0.05)
                                & (world.pos_m[i, world.valid[i], 2] < C.NET_HEIGHT_M)) for i in range(40)])
    assert 2 <= net_hit.sum() <= 8          # the two hits, and throws near the net with a false detection there
    lab = _lab(world.subset(np.flatnonzero(~net_hit)))
    moved, mseg, info = frame.to_world(lab, segment.segment(lab))
    assert "net_from_hits" not in info
    hits = segment.table_impact_positions(mseg)
    assert abs(np.median(hits[:, 1]) + C.TABLE_HALF_LENGTH_M / 2) < 0.01


def test_serves_are_placed_with_every_bounce_on_the_table_and_the_net_clear():
    """Serves bounce on both halves: the median bounce lies near the net, and putting it in the
    middle of the robot half (the placement for throws toward the robot) put the serves' second
    bounces 0.5 m past the table's end and the net across their first. The placement moves them
    to where every bounce is on the table and no flight passes under the net's top."""
    model, params = ball.isr_model()
    rig = synth.Rig(duration_s=0.8, noise_m=0.0015)
    world = synth.record(model.replace(integrator="rk4", dt_s=0.002), params, synth.serves(40, 3), rig, 3)
    lab = _lab(world)
    moved, mseg, info = frame.to_world(lab, segment.segment(lab))
    assert "net_from_hits" not in info and abs(info["moved_along_table_m"]) > 0.5
    hits = segment.table_impact_positions(mseg)
    hits = hits[np.abs(hits[:, 2] - C.BALL_RADIUS_M) < 0.05]
    assert len(hits) >= 70 and np.all(np.abs(hits[:, 1]) <= C.TABLE_HALF_LENGTH_M)
    ok = mseg.inlier & moved.valid
    at_net = ok & (np.abs(moved.pos_m[..., 1]) < C.BALL_RADIUS_M) & (np.abs(moved.pos_m[..., 0]) < C.NET_HALF_SPAN_M)
    assert at_net.sum() > 20 and np.all(moved.pos_m[..., 2][at_net] > C.NET_HEIGHT_M + C.BALL_RADIUS_M)
    dy, dz = _along_table_error(moved, world)
    assert abs(dy) < 0.25 and abs(dz) < 0.005, (dy, dz)


def _both_ways(world):
    """The world throws with every other one turned half a turn about z (flying toward +y from the robot end)."""
    half = np.diag([-1.0, -1.0, 1.0])
    pos = world.pos_m.copy()
    pos[1::2] = pos[1::2] @ half.T
    return world.__class__(world.source, world.traj_id, world.t_s, pos, world.valid, world.line, world.t0_s)


def test_flights_both_ways_agree_on_the_axis_of_play(world):
    """Half the throws fly each way (play): the median travel points nowhere in particular (the frame was 142 deg
    off on the synthetic play set), the principal axis of the flights' velocities is the table's long axis."""
    both = _both_ways(world)
    lab = _lab(both)
    moved, mseg, info = frame.to_world(lab, segment.segment(lab))
    assert not info["flights_one_way"]
    yaw_err = (info["yaw_deg"] + YAW_DEG + 90.0) % 180.0 - 90.0         # an axis: either way along it
    assert abs(yaw_err) < 1.5, info
    hits = segment.table_impact_positions(mseg)
    hits = hits[np.abs(hits[:, 2] - C.BALL_RADIUS_M) < 0.05]
    assert len(hits) >= 35 and np.all(np.abs(hits[:, 1]) <= C.TABLE_HALF_LENGTH_M)
    assert np.all(np.abs(hits[:, 0]) <= C.TABLE_HALF_WIDTH_M)
    assert (hits[:, 1] > 0).sum() >= 15 and (hits[:, 1] < 0).sum() >= 15    # both halves


def test_gravity_gives_z_in_a_tilted_frame(world):
    """A lab frame turned 60 deg about x (a camera's frame): gravity, read off the flights with their drag
    projected out, is put back along -z (within 3 deg), and the table found from the bounces as before."""
    th = np.deg2rad(60.0)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(th), -np.sin(th)], [0.0, np.sin(th), np.cos(th)]])
    lab = _lab(world).transformed(tilt, np.zeros(3))
    moved, mseg, info = frame.to_world(lab, segment.segment(lab))
    full = np.asarray(info["rotation"]) @ tilt
    assert np.degrees(np.arccos(np.clip(full[2, 2], -1, 1))) < 3.0, full
    hits = segment.table_impact_positions(mseg)
    assert abs(np.median(hits[:, 2]) - C.BALL_RADIUS_M) < 0.01


def test_without_a_bounce_in_view_the_table_goes_under_the_flights(world):
    """Only the flights before the bounce are seen: --frame auto no longer refuses, it puts the table under
    them (the lowest detection 0.1 m above the net's top), so the model's ball meets no surface."""
    seg = segment.segment(world)
    t_b = seg.first_table_impact_t_s()
    early = world.valid & (world.t_s < t_b[:, None] - 0.02)
    cut = world.__class__(world.source, world.traj_id, world.t_s, world.pos_m, early, world.line, world.t0_s)
    lab = _lab(cut)
    moved, mseg, info = frame.to_world(lab, segment.segment(lab))
    assert info["no_bounce_in_view"] and len(segment.table_impact_positions(mseg)) < 3
    z = moved.pos_m[..., 2][mseg.inlier & moved.valid]
    assert abs(z.min() - (C.NET_HEIGHT_M + C.BALL_RADIUS_M + frame.NO_BOUNCE_CLEARANCE_M)) < 1e-6
    yaw_err = (info["yaw_deg"] + YAW_DEG + 180.0) % 360.0 - 180.0
    assert abs(yaw_err) < 2.0, info
