"""The first sim rounds of `ttjax isr2` batched (speed.batch_first_rounds): i-S2R's on D_0, S2R's on a
Table 9 column and S2R-Oracle's, from the same policy, in one compiled player batch. Each round's seeds
train as train_sim trains them alone (same seeds and keys: the same parameters to float round-off), each
is seed-selected and written where the loop's stages look (so they skip training), and a rerun
resumes the batch instead of training anew. Long tier: two compiles of the rally env's BGS update
and one of the reality's episodes (about a minute on 2 CPU cores)."""

import json
import os

import jax
import numpy as np
import pytest
import test_isr_loop
import yaml

from ttjax import config, isr2
from ttjax import human_models as hm

# test_isr_loop's tiny run, with its own S2R round on a Table 9 column and S2R-Oracle: three first rounds.
TINY = {**test_isr_loop.TINY,
        "budgets": {**test_isr_loop.TINY["budgets"], "sim_updates_first": 2, "finetune_updates": [1]},
        "baselines": ["s2r", "s2r_oracle"], "s2r_distribution": "large"}

pytestmark = pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")


@pytest.fixture(scope="module")
def batched(tmp_path_factory):
    out = tmp_path_factory.mktemp("first") / "run"
    path = out.parent / "cfg.yaml"
    path.write_text(yaml.safe_dump(TINY))
    cfg = config.load(isr2.ISR2Config, path)
    reality = isr2.make_reality(cfg)
    rounds0 = [hm.seed_tables()["player3_M0"]]
    names = isr2.first_rounds_batched(cfg, reality, out, rounds0, None, log=lambda m: None)
    return cfg, reality, out, rounds0, names


def test_the_three_first_rounds_are_one_batch_and_each_is_selected(batched):
    cfg, _, out, _, names = batched
    assert names == ["iter1", "s2r", "s2r_oracle"]
    for where in (out / "iter1", out / "s2r", out / "s2r_oracle"):
        sel = json.loads((where / "selection.json").read_text())
        assert sel["selected_seed"] in sel["seeds"] and len(sel["selection_scores"]) == 2
        assert (where / "sim_selected" / "config.json").is_file()
        rows = (where / "sim" / "metrics.csv").read_text().splitlines()
        assert len(rows) == 1 + TINY["budgets"]["sim_updates_first"]
    saved = json.loads((out / "s2r" / "sim_selected" / "config.json").read_text())
    assert saved["env"]["ball_distribution"] == "large"
    # Every member selected: the batch's own checkpoints are gone (a run folder carried between lent GPUs
    # would take 9 lanes of policy state along), its members' metrics and selections stay.
    assert not (out / "first_rounds" / "checkpoints").exists() and (out / "first_rounds" / "rounds.json").is_file()


def test_a_batched_round_trains_as_it_does_alone(batched, tmp_path):
    cfg, _, out, _, _ = batched
    from ttjax import eval as ev

    _, states, seeds = isr2.train_sim(cfg, cfg.oracle_distribution, TINY["budgets"]["sim_updates_first"],
                                      tmp_path / "alone")[1:]
    sel = json.loads((out / "s2r_oracle" / "selection.json").read_text())
    _, theta, _, _ = ev.load_run(out / "s2r_oracle" / "sim_selected")
    alone = np.asarray(jax.device_get(states.theta))[seeds.index(sel["selected_seed"])]
    np.testing.assert_allclose(np.asarray(theta), alone, rtol=1e-4, atol=1e-6)


def test_a_rerun_resumes_the_batch_and_trains_nothing(batched):
    cfg, reality, out, rounds0, _ = batched
    before = (out / "s2r" / "sim" / "metrics.csv").read_text()
    names = isr2.first_rounds_batched(cfg, reality, out, rounds0, None, log=lambda m: None)
    assert names == ["iter1", "s2r", "s2r_oracle"]
    assert (out / "s2r" / "sim" / "metrics.csv").read_text() == before
