"""i-S2R end to end on the rally env (tiny budgets, chain kinematics): per-iteration files, the
baselines, then `ttjax eval` and `ttjax export` on the fine-tuned checkpoint it wrote."""

import json
import os

import numpy as np
import pytest
import yaml

from ttjax import config, isr2

TINY = {
    "player": "player3", "seed": 0,
    "env": {"episode_steps": 30, "throw_candidates": 4, "kinematics": "chain", "substeps": 1},
    "sim_learner": {"preset": "bgs_sim", "n_directions": 2, "n_repeats": 1, "horizon": 30},
    "real_learner": {"preset": "bgs_real", "n_directions": 2, "n_repeats": 1, "horizon": 30},
    "budgets": {"iterations": 1, "sim_updates_first": 1, "sim_updates_adapt": 1, "finetune_updates": [2],
                "seeds": 2, "select_episodes": 4},
    "evaluation": {"rallies": 3, "max_robot_turns": 3, "batch": 8},
    "baselines": ["s2r", "s2r_ft"],
    "min_throws": 2,
}


# About eight compilations of the rally env (sim round, reality episodes, throws, landings, rally
# runner): minutes on 2 shared CPU cores, so opt-in; `ttjax isr2` itself runs in CI-free time.
pytestmark = pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1",
                                reason="end-to-end i-S2R on the rally env; set TTJAX_SLOW_TESTS=1")


@pytest.fixture(scope="module")
def isr_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("isr2")
    path = out / "cfg.yaml"
    path.write_text(yaml.safe_dump(TINY))
    cfg = config.load(isr2.ISR2Config, path)
    return out, isr2.run(cfg, out / "run", log=lambda m: None)


def test_iteration_writes_player_model_checkpoint_and_evaluation(isr_run):
    out, res = isr_run
    it = out / "run" / "iter1"
    assert (it / "player_model.yaml").is_file() and (it / "iteration.json").is_file()
    assert (it / "sim" / "checkpoints").is_dir() and (it / "finetune" / "checkpoints").is_dir()
    entry = json.loads((it / "iteration.json").read_text())
    assert len(entry["selection_scores"]) == 2 and entry["selected_seed"] in entry["seeds"]
    for key in ("eval_sim", "eval_finetuned"):
        ev = entry[key]
        assert ev["rallies"] == 3 and ev["table8"]["min"] >= 1
        assert sum(ev["ended_by"].values()) == 3
    # The human model grew by the round seen on the reality (D_1 = D_0 + dD_1) when enough balls came.
    if entry["throws_seen"] >= TINY["min_throws"]:
        nxt = yaml.safe_load((it / "player_model_next.yaml").read_text())
        assert set(nxt["distributions"]) == {"player3_M0", "player3_M1"}
        assert nxt["mixtures"] == {"player3_D1": ["player3_M0", "player3_M1"]}
    assert set(res["baselines"]) == {"s2r", "s2r_ft"}
    assert "| S2R+FT |" in (out / "run" / "isr2.md").read_text()


def test_eval_and_export_read_the_finetuned_checkpoint(isr_run, tmp_path):
    from ttjax import eval as ev
    from ttjax import export

    out, _ = isr_run
    run_dir = out / "run" / "iter1" / "finetune"
    cfg, theta, norm, _ = ev.load_run(run_dir)
    report, rallies = ev.evaluate_policy(cfg, theta, norm, "player3_M0",
                                         ev.EvalConfig(rallies=3, max_robot_turns=3, batch=8))
    assert report["player"] == "player3_M0" and len(rallies.length) == 3
    manifest, jax_apply, mean, std = export._export_run(run_dir, tmp_path / "exp")
    obs = (np.random.default_rng(0).normal(size=(256, 8, 11)) * std + mean).astype(np.float32)
    agree = export.agreement(tmp_path / "exp", jax_apply, obs)
    assert agree["onnx_vs_jax"] < 1e-5 and agree["numpy_vs_jax"] < 1e-5
    assert manifest["observation"]["frames"] == 8 and len(manifest["observation"]["channels"]) == 11


def test_rerun_on_the_same_folder_resumes_finished_stages(isr_run):
    out, res = isr_run
    cfg = config.load(isr2.ISR2Config, out / "cfg.yaml")
    logs = []
    again = isr2.run(cfg, out / "run", log=logs.append)
    assert any("already done" in m for m in logs)
    assert not any("fine-tuning" in m for m in logs)
    assert again["iterations"][0]["selected_seed"] == res["iterations"][0]["selected_seed"]
    assert again["baselines"]["s2r_ft"]["table8"] == res["baselines"]["s2r_ft"]["table8"]
