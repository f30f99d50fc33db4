"""The loop on trajectories made by ttjax.ball with an effect the starting model lacks: it must
find an effect that explains it and reach the noise floor; with nothing missing, add nothing."""

import json

import numpy as np
import pytest

from ttjax import ball
from ttjax.cli import main
from ttjax.sysid import loop, segment, synth

N_TRAJ = 12
CONFIG = loop.LoopConfig(folds=3, search_trajectories=N_TRAJ, screen_keep=2, max_rounds=2)


def _data(kind: str, seed: int):
    model, params = ball.isr_model()
    model = model.replace(integrator="rk4", dt_s=0.002)
    spin = 0.0
    rig = synth.Rig()
    if kind == "wind":
        params = params.replace(wind_mps=np.asarray([0.6, 0.0, 0.0], np.float32))
    elif kind == "spin":
        _, gao = ball.gao_model()
        model = model.replace(flight_terms=model.flight_terms + ("magnus",))
        params = params.replace(magnus_km=gao.magnus_km)
        spin = 150.0
    elif kind == "restitution":
        params = params.replace(table_restitution=np.float32(0.95))
    elif kind == "table_height":
        rig = synth.Rig(sensor_height_m=0.03)
    traj = synth.record(model, params, synth.throws(N_TRAJ, seed, spin), rig, seed)
    return traj


def _run(kind, seed):
    traj = _data(kind, seed)
    seg = segment.segment(traj)
    problem = loop.prepare(traj, seg, CONFIG)
    return problem, loop.search(problem, CONFIG, log=lambda m: None)


@pytest.fixture(scope="module")
def results():
    return {}


@pytest.mark.parametrize("kind, expected", [
    ("wind", {"wind"}),
    ("spin", {"magnus_spin"}),
    ("table_height", {"table_height"}),
    ("restitution", {"table_restitution"}),
])
def test_finds_the_hidden_effect(kind, expected):
    problem, res = _run(kind, seed=hash(kind) % 1000)
    accepted = set(res["final"].effects)
    floor = problem.seg.noise_floor_m
    assert accepted & expected, (kind, accepted, [(s["effect"], s["holdout_rmse_m"]) for s in res["steps"]])
    assert res["final"].holdout_rmse <= 1.2 * floor, (res["final"].holdout_rmse, floor)
    assert res["baseline"].holdout_rmse > 1.5 * floor


def test_control_adds_nothing():
    problem, res = _run("control", seed=7)
    assert res["final"].effects == ()
    assert res["final"].holdout_rmse <= 1.2 * problem.seg.noise_floor_m
