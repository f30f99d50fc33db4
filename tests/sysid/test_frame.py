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
