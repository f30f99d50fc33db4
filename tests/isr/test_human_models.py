"""Human behaviour models: throw recovery from trajectories, Table 1 estimates, player files."""

import numpy as np
import pytest

from ttjax import human_models as hm
from ttjax.errors import InputError

RADIUS = 0.02


def _flight(p0, v0, dt=0.008, kd=0.141, n=120):
    """Reference flight (gravity + quadratic drag, fine substeps) up to the first table contact."""
    p, v = np.array(p0, float), np.array(v0, float)
    pts, t = [], 0.0
    sub = 20
    for _ in range(n):
        pts.append((t, *p))
        for _ in range(sub):
            a = np.array([0, 0, -9.81]) - kd * np.linalg.norm(v) * v
            p = p + dt / sub * (v + dt / sub * a / 2)
            v = v + dt / sub * a
            if p[2] < RADIUS:
                land = p[:2].copy()
                v[2] = -0.9 * v[2]
                p[2] = 2 * RADIUS - p[2]
                pts_after = [(t + dt * (k + 1), *(p + v * dt * k)) for k in range(6)]
                return np.array(pts + pts_after), land
        t += dt
    raise AssertionError("no bounce")


def test_throw_recovered_from_noisy_trajectory_with_false_detections():
    rng = np.random.default_rng(0)
    errs_v, errs_l = [], []
    while len(errs_v) < 20:
        p0 = [rng.uniform(-0.5, 0.5), rng.uniform(0.8, 1.5), rng.uniform(0.2, 0.6)]
        v0 = [rng.uniform(-2, 2), -rng.uniform(3.5, 7.0), rng.uniform(-0.5, 2.5)]
        traj, land = _flight(p0, v0)
        if land[1] > -0.1:  # only throws that reach the robot half
            continue
        traj[:, 1:] += rng.normal(0, 0.002, traj[:, 1:].shape)
        # Two false detections, one of them the very first point.
        for i in (0, len(traj) // 3):
            traj[i, 1:] += rng.choice([-1, 1], 3) * 0.1
        got = hm.throw_from_trajectory(traj)
        assert got is not None
        _, v, l = got
        errs_v.append(np.abs(v - v0).max())
        errs_l.append(np.abs(l - land).max())
    assert np.max(errs_v) < 0.15, errs_v
    assert np.max(errs_l) < 0.02, errs_l


def test_rig_a_estimate_lands_on_robot_half(shared_data):
    throws = hm.throws_from_trajectories(shared_data / "rig_a.csv")
    assert len(throws) >= 280  # nearly every one of the 300 recorded throws has its bounce
    assert throws.lands_on_robot_half.all()
    est = hm.estimate(throws)
    assert est["y_land_max_m"] < 0 and est["y_start_min_m"] > 0
    assert 0 < est["min_y_velocity_mps"] < est["max_y_velocity_mps"] < 15
    # Every estimated throw lies inside its own full (min/max) box, and 98 % ranges hold most.
    assert hm.inside(throws, hm.estimate(throws, 1.0)).all()
    assert hm.inside(throws, est).mean() > 0.8


def test_merge_and_player_model_roundtrip(tmp_path, shared_data):
    throws = hm.throws_from_trajectories(shared_data / "rig_a.csv")
    d0 = throws.subset(np.arange(len(throws)) < 100)
    d1 = throws.subset(np.arange(len(throws)) >= 100)
    merged = hm.merge(d0, d1)
    assert len(merged) == len(throws) and set(merged.round_index) == {0, 1}
    # The union's full range contains each round's.
    m_all, m0 = hm.estimate(merged, 1.0), hm.estimate(d0, 1.0)
    assert m_all["max_y_velocity_mps"] >= m0["max_y_velocity_mps"]
    assert m_all["x_start_min_m"] <= m0["x_start_min_m"]
    path = hm.write_player_model(tmp_path / "p.yaml", "rig", [hm.estimate(d0), hm.estimate(d1)])
    back = hm.read_player_model(path)
    assert set(back) == {"rig_M0", "rig_M1"}
    assert back["rig_M1"]["max_y_velocity_mps"] == pytest.approx(hm.estimate(d1)["max_y_velocity_mps"], abs=1e-4)
    import yaml
    assert yaml.safe_load(path.read_text())["mixtures"] == {"rig_D1": ["rig_M0", "rig_M1"]}


def test_bad_inputs_are_one_line_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("traj_id,t,x,y,z\n0,0.0,0,1,0.3\n0,0.01,zero,1,0.3\n")
    with pytest.raises(InputError, match=r"bad.csv:3"):
        hm.read_trajectories(bad)
    states = tmp_path / "s.json"
    states.write_text('[{"pos_x": 0.1}]')
    with pytest.raises(InputError, match="pos_y"):
        hm.load_ball_states(states)
    with pytest.raises(InputError, match="coverage"):
        hm.estimate(hm.Throws(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 2)), np.zeros(3)), 0.0)


def test_player_model_loads_in_the_throw_sampler(tmp_path, shared_data):
    from ttjax import samplers

    throws = hm.throws_from_trajectories(shared_data / "rig_a.csv")
    est = hm.estimate(throws)
    path = hm.write_player_model(tmp_path / "p.yaml", "rig", [est, est])
    boxes = samplers.distribution_from_file(path)
    assert boxes.n_components == 2
    assert float(boxes.speed_y_hi_mps[1]) == pytest.approx(est["max_y_velocity_mps"], abs=1e-4)
    mix = samplers.distribution("rig_D1", path)
    assert mix.n_components == 2
