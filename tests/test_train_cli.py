"""`ttjax train` / `ttjax sweep` end to end on the small reacher task: outputs, resume equals an
uninterrupted run, config errors exit 2 and write nothing."""

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "learners"))  # reacher_env

from ttjax.cli import main  # noqa: E402

# Long tier (`make test-all`): cases that repeat a capability the default tier covers with
# another input, kept out of `make test` so it stays within its time budget on 2 cores.
SLOW = pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")


CONFIG = """\
task: rally
player: reacher
seed: 3
updates: 4
checkpoint_every: 2
eval_episodes: 8
env_class: reacher_env:Reacher
env: {horizon: 20}
policy: {kind: cnn}
learner: {preset: bgs_sim, n_directions: 6, n_repeats: 2, horizon: 20, step_size: 0.05, sigma: 0.05}
progress_every_s: 0
"""


@pytest.fixture(scope="module")
def cfg_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("cfg") / "rally_reacher.yaml"
    p.write_text(CONFIG)
    return p


@pytest.fixture(scope="module")
def uninterrupted(cfg_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    assert main(["train", str(cfg_path), "--out", str(out)]) == 0
    return out


def test_outputs(uninterrupted):
    summary = json.loads((uninterrupted / "summary.json").read_text())
    assert {"algo", "player", "seed", "updates", "env_steps", "wall_s", "eval"} <= set(summary)
    assert set(summary["eval"]) >= {"hit_rate", "return_rate", "mean_sparse_reward"}
    assert summary["eval_initial"]["mean_return"] != summary["eval"]["mean_return"]
    assert summary["updates"] == 4 and summary["env_steps"] == 4 * 6 * 2 * 2 * 20 and summary["n_params"] == 976
    # the speed switches it ran with, by config section (the reacher env's config has none)
    assert summary["speed"] == {"speed": {"lanes_one_batch": True},
                                "learner.speed": {"compact_min_batch": 1024.0, "compact_fraction": 8,
                                                  "compact_stages": 1, "compact_more_above": 8192.0,
                                                  "compact_group": True},
                                "resolved": {"lanes_one_batch": True}}
    lines = (uninterrupted / "metrics.csv").read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith("update,env_steps,wall_s")
    assert (uninterrupted / "learning_curve.png").stat().st_size > 1000
    assert list((uninterrupted / "tb").glob("events.out.tfevents.*"))
    assert sorted(int(p.name) for p in (uninterrupted / "checkpoints").iterdir() if p.name.isdigit()) == [2, 4]


def test_resume_equals_uninterrupted(cfg_path, uninterrupted, tmp_path):
    out = tmp_path / "run"
    assert main(["train", str(cfg_path), "--set", "updates=2", "--out", str(out)]) == 0
    assert main(["train", str(cfg_path), "--out", str(out), "--resume", str(out)]) == 0
    np.testing.assert_array_equal(np.load(out / "theta.npy"), np.load(uninterrupted / "theta.npy"))
    rows = (out / "metrics.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3", "4"]
    # A resumed run cannot change what the checkpoint holds.
    assert main(["train", str(cfg_path), "--set", "learner.sigma=0.1", "--out", str(out), "--resume", str(out)]) == 2


@pytest.mark.parametrize("override,message", [
    ("learner.sigmaa=0.1", "field 'learner.sigmaa': unknown key"),
    ("learner.ranking=best", "field 'learner.ranking': must be one of"),
    ("updates=0", "field 'updates': must be >= 1"),
    ("task=golf", "field 'task': unknown task 'golf'"),
    ("env_class=nowhere:Env", "field 'env_class': cannot import"),
    ("env.gravity=3", "field 'env.gravity': unknown key"),
    ("learner.speed.compact_fraction=0", "field 'learner.speed.compact_fraction': must be >= 1"),
    ("speed.lanes_one_batch=maybe", "field 'speed.lanes_one_batch': must be true or false"),
])
def test_config_errors_exit_2_and_write_nothing(cfg_path, tmp_path, capsys, override, message):
    out = tmp_path / "never"
    assert main(["train", str(cfg_path), "--set", override, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_resume_may_change_the_speed_switches_only():
    """learner.speed and env.speed are not what a checkpoint holds: a resumed run may change them,
    and a checkpoint written before they were config fields (no speed keys) resumes."""
    from ttjax import config
    from ttjax.errors import InputError
    from ttjax.trainers import rally

    saved = rally.config_dict(rally.RallyConfig())
    del saved["speed"], saved["learner"]["speed"]              # a config.json of before
    here = rally.config_dict(config.from_dict(rally.RallyConfig, {
        "speed": {"lanes_one_batch": False}, "env": {"speed": {"unroll_impacts": True}},
        "learner": {"speed": {"compact_fraction": 2, "compact_group": False}}}))
    rally.check_resume(here, saved, 0, None)
    with pytest.raises(InputError, match="learner.sigma"):
        rally.check_resume({**here, "learner": {**here["learner"], "sigma": 0.5}}, saved, 0, None)


def test_unknown_key_names_line(tmp_path, capsys):
    p = tmp_path / "bad.yaml"
    p.write_text(CONFIG.replace("seed: 3", "seeed: 3"))
    assert main(["train", str(p), "--out", str(tmp_path / "o")]) == 2
    assert f"{p}:3: field 'seeed': unknown key" in capsys.readouterr().err


def test_resume_without_checkpoint(cfg_path, tmp_path, capsys):
    assert main(["train", str(cfg_path), "--out", str(tmp_path / "o"), "--resume", str(tmp_path / "none")]) == 2
    assert "no checkpoints to resume from" in capsys.readouterr().err


def test_sweep_vmaps_seeds_and_selects_best(tmp_path):
    p = tmp_path / "sweep.yaml"
    p.write_text(CONFIG.replace("updates: 4", "updates: 2") + "players: [reacher]\npresets: [bgs_sim, ars]\nseeds: [0, 1]\n")
    out = tmp_path / "sweep"
    assert main(["sweep", str(p), "--out", str(out)]) == 0
    table = json.loads((out / "sweep.json").read_text())
    assert [(r["preset"], r["player"]) for r in table["runs"]] == [("bgs_sim", "reacher"), ("ars", "reacher")]
    for r in table["runs"]:
        scores = [e["mean_sparse_reward"] for e in r["eval"]]
        assert len(scores) == 2 and r["best_seed"] == r["seeds"][int(np.argmax(scores))]
        assert len(r["curves"]) == 2
        assert r["speed"]["speed"] == {"lanes_one_batch": True} and r["speed"]["learner.speed"]["compact_fraction"] == 8
    assert "| bgs_sim | reacher |" in (out / "sweep.md").read_text()
    assert (out / "sweep.png").stat().st_size > 1000


@SLOW
def test_sweep_splits_a_players_batch_into_runs(tmp_path, monkeypatch):
    # The reacher has no throw boxes, so stand in one compiled batch of its lanes for two
    # "players": the sweep must split lanes player-major into per-player runs and tables.
    from ttjax.trainers import rally
    from ttjax.trainers._rally import sweep as sweep_mod

    monkeypatch.setattr(sweep_mod, "build_player_batch",
                        lambda cfg, players, n, learner, file=None: rally.build_group(cfg, players[0], learner, file))
    p = tmp_path / "sweep.yaml"
    p.write_text(CONFIG.replace("updates: 4", "updates: 2") + "players: [a, b]\npresets: [bgs_sim]\nseeds: [0, 1]\n")
    out = tmp_path / "sweep"
    assert main(["sweep", str(p), "--out", str(out)]) == 0
    table = json.loads((out / "sweep.json").read_text())
    assert [r["player"] for r in table["runs"]] == ["a", "b"] and all(r["batched_players"] == 2 for r in table["runs"])
    a, b = (json.loads((out / "bgs_sim" / q / "summary.json").read_text()) for q in "ab")
    # Same seeds and same env: lanes (a, s) and (b, s) are the same run, so their evals agree.
    assert a["eval"] == b["eval"] and (out / "bgs_sim" / "checkpoints").is_dir()
    assert len((out / "bgs_sim" / "a" / "metrics.csv").read_text().splitlines()) == 3
