"""Control of the cell's ball recordings (issue 33): a cell set to the analytic ball with the training
defaults (the i-S2R model, no spin) is recorded by the cell's camera (125 Hz, 2 mm noise, false
detections, dropouts) and `ttjax sysid` on it adds nothing: the recorder and the segmentation bring
in no effect of their own. Long tier (TTJAX_SLOW_TESTS=1): a cell recording and a sysid run.
"""

import json
import os
from pathlib import Path

import jax
import pytest

from ttjax.cell import config as cellcfg
from ttjax.cell import recorders
from ttjax.cell.env import CellEnv
from ttjax.cli import main as cli_main

REPO = Path(__file__).resolve().parents[2]
RECORDED = REPO / "data" / "real" / "deepmind_ball_states"
TRAINING_DEFAULTS = ["ball.model=analytic", "ball.analytic_model=isr", "throws.spin=none",
                     f"throws.distribution=recorded:{RECORDED}"]
N_EPISODES, N_STEPS = 48, 60          # 0.8 s per episode: the incoming flight, the bounce, past the still robot
slow = pytest.mark.skipif(not os.environ.get("TTJAX_SLOW_TESTS"), reason="long tier (TTJAX_SLOW_TESTS=1)")


@slow
def test_sysid_on_a_cell_with_the_training_ball_adds_nothing(tmp_path):
    cfg = cellcfg.load(None, TRAINING_DEFAULTS)
    env = CellEnv(cfg, record=True)
    rec = recorders.record_episodes(env, recorders.zero_controller(env), N_EPISODES, jax.random.PRNGKey(11),
                                    batch=16, n_steps=N_STEPS)
    files = recorders.write_recordings(rec, cfg.recorder, tmp_path / "rec", seed=0)
    out = tmp_path / "sysid"
    assert cli_main(["sysid", str(files["ball_csv"]), "--out", str(out), "--search-trajectories", "24",
                     "--max-rounds", "3"]) == 0
    report = json.loads((out / "report.json").read_text())
    effects = report["final"]["terms"]["effects"]
    assert effects == [], report["summary"] if "summary" in report else effects
    # ... and the baseline already sits at the camera's noise floor.
    assert report["final"]["holdout_rmse_m"] <= 1.3 * report["noise_floor_m"], report["final"]
