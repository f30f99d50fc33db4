"""`ttjax isr2` against the robot cell (issue 35): CellReality's recording rollout (the ES returns of
its plain rollout, the recorders' arrays out of the same scan, the files the fits read), and
experiments/isr2_cell_cpu.yaml through one iteration with both fits, ending in `ttjax eval --cell`.

Long tier (TTJAX_SLOW_TESTS=1): the MJX robot, the launch solve and both fits compile on the CPU.
The configs load in the default tier.
"""

import json
import os
from pathlib import Path

import jax
import numpy as np
import pytest

from ttjax import config, isr2
from ttjax.errors import InputError

REPO = Path(__file__).resolve().parents[2]
CPU_CONFIG = REPO / "experiments" / "isr2_cell_cpu.yaml"
slow = pytest.mark.skipif(not os.environ.get("TTJAX_SLOW_TESTS"), reason="long tier (TTJAX_SLOW_TESTS=1)")


def test_configs_load_and_a_bad_identification_option_is_refused(tmp_path):
    from ttjax.trainers import rally

    gpu = config.load(isr2.ISR2Config, REPO / "experiments" / "isr2_cell.yaml")
    assert gpu.identification.enabled and gpu.identification.max_throws == 300
    assert gpu.budgets.finetune_updates == (60, 70, 70) and gpu.budgets.sim_updates_adapt == 5000
    assert gpu.init_from == "experiments/results/h200_bgs_warm_24700" and gpu.evaluation.rallies == 200
    assert set(gpu.baselines) == {"isr2", "s2r", "s2r_ft", "s2r_oracle"}
    assert config.load(isr2.ISR2Config, CPU_CONFIG).identification.enabled
    scratch = config.load(rally.RallyConfig, REPO / "experiments" / "isr2_cell_scratch.yaml")
    assert scratch.updates == 30000 and scratch.eval_every == 1000 and not scratch.init_from
    bad = tmp_path / "bad.yaml"
    bad.write_text("identification: {enabled: true, sysid: {fold: 3}}\n")
    with pytest.raises(InputError, match="fold"):
        config.load(isr2.ISR2Config, bad)


@slow
def test_cell_reality_records_the_episodes_it_scores(tmp_path):
    from ttjax import policies
    from ttjax.cell.reality import CellReality
    from ttjax.robot.joint_log import read_joint_log
    from ttjax.sysid.io import load_csv

    cfg = config.load(isr2.ISR2Config, CPU_CONFIG)
    reality = isr2.make_reality(cfg)
    assert isinstance(reality, CellReality) and reality.name == "cell"
    rcfg, env, _, _ = reality._group(0)
    pol = policies.make(rcfg.policy, tuple(env.observation_size), int(env.action_size))
    flat = policies.flat(pol, jax.random.PRNGKey(0))
    thetas = flat.theta0[None] + 0.02 * jax.random.normal(jax.random.PRNGKey(1), (2, flat.dim))
    norm = policies.ObsNorm.create(env.observation_size[-1])
    plain = reality.episodes(thetas, norm, 2, 0, seed=3)
    rec = reality.episodes(thetas, norm, 2, 0, seed=3, record=3)
    assert plain.recordings is None
    np.testing.assert_allclose(rec.reward, plain.reward, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(rec.faulted, plain.faulted)
    np.testing.assert_allclose(rec.sparse, plain.sparse, atol=1e-6)
    r = rec.recordings
    steps = rcfg.learner.resolved().horizon * env.n_substeps
    assert r.ball_pos.shape == (3, steps, 3) and r.q.shape == (3, steps, 8) and r.alive.shape == (3, steps)
    assert r.alive[:, 0].all() and np.all(np.diff(r.alive.astype(int), axis=1) <= 0)   # alive, then done
    info = reality.write_recordings([r], tmp_path, seed=0, first_id=100)
    assert info["episodes"] == 3
    traj = load_csv(info["ball_csv"])
    assert traj.n_trajectories == info["ball_trajectories"] >= 1
    log = read_joint_log(info["joints_csv"])
    assert log.n_episodes == 3 and log.episode[0] == "100"


@slow
def test_cpu_config_one_iteration_with_both_fits_then_eval_cell(tmp_path):
    from ttjax.cli import main as cli_main

    cfg = config.load(isr2.ISR2Config, CPU_CONFIG)
    out = tmp_path / "run"
    res = isr2.run(cfg, out, log=lambda m: None)
    it = res["iterations"][0]
    assert it["recordings"]["episodes"] == cfg.identification.max_throws
    ident = it["identification"]
    assert "skipped" not in ident, ident
    for key in ("before", "after"):
        assert ident["sysid"][key]["holdout_mm"] > 0 and ident["sysid"][key]["forecast_mm"] > 0
    assert set(ident["robot"]["after_q_rmse"]) == set(ident["robot"]["before_q_rmse"])
    assert Path(ident["ball_model"]).is_file() and Path(ident["servo_model"]).is_file()
    # The robot's identification run in the cell joined the fit, and servo_model.json is the coupled model,
    # which the next sim round steps.
    assert ident["identification_runs"] == [str(out / "iter1" / "finetune" / "excitation" / "joints.csv")]
    assert json.loads(Path(ident["servo_model"]).read_text())["format"].endswith("/2")
    assert ident["robot"]["loaded_model"]["format"] == 2
    assert it["env_next"] == {"ball_model": ident["ball_model"], "servo_model": ident["servo_model"]}
    for k in ("hit_ci95", "return_ci95", "turns"):
        assert k in it["eval_finetuned"]
    comp = res["comparison"]
    assert set(comp["reports"]) == {"isr2_id", "s2r"} and set(comp["paired"]) == {"isr2_id - s2r"}
    assert (out / "isr2.png").stat().st_size > 1000 and "Identification after" in (out / "isr2.md").read_text()
    saved = json.loads((out / "isr2.json").read_text())
    assert saved["iterations"][0]["identification"]["sysid"] == ident["sysid"]
    # The fine-tuned policy in the cell, as the CLI scores it.
    assert cli_main(["eval", str(out / "iter1" / "finetune"), "--cell", str(REPO / "experiments/cells/cpu_tiny.yaml"),
                     "--player", "player3_M1", "--rallies", "3", "--max-robot-turns", "3", "--batch", "8",
                     "--out", str(tmp_path / "eval")]) == 0
    assert (tmp_path / "eval" / "eval.json").is_file()
