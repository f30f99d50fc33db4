"""Bad stroke configs and table4 flags are one-line InputErrors (exit 2), before any work."""

import pytest

from ttjax.cli import main
from ttjax.errors import InputError
from ttjax.learners import td3
from ttjax.trainers import stroke as trainer


def test_bad_config_names_file_line_field(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("task: stroke\nalgo:\n  backbone: td3\n  batch_sise: 64\n")
    with pytest.raises(InputError) as err:
        trainer.load_config(cfg)
    assert "bad.yaml:4" in str(err.value) and "algo.batch_sise" in str(err.value)
    cfg.write_text("task: stroke\nenv:\n  racket_restitution: 1.5\n")
    with pytest.raises(InputError, match="env.racket_restitution"):
        trainer.load_config(cfg)
    cfg.write_text("task: stroke\nalgo:\n  episodes_per_epoch: 30\n  update_every: 50\n")
    with pytest.raises(InputError, match="must divide"):
        trainer.load_config(cfg)


def test_retraining_protocol_is_table3_right_column():
    c = td3.TD3Config(protocol="retraining")
    assert (c.batch_size, c.episodes_per_epoch, c.learning_rate) == (50, 20, 5e-5)
    t = td3.TD3Config()
    assert (t.batch_size, t.epochs, t.episodes_per_epoch, t.learning_rate, t.buffer_size) == (512, 100, 100, 1e-4, 5000)


def test_table4_bad_rows_exit_2(tmp_path, capsys):
    rc = main(["table4", "--out", str(tmp_path / "t4"), "--rows", "TD4"])
    assert rc == 2
    assert "unknown row 'TD4'" in capsys.readouterr().err
    assert not (tmp_path / "t4").exists()


def test_table4_reuses_finished_rows_and_clears_other_folders(tmp_path, monkeypatch, capsys):
    """A row folder with summary.json and the same config.json is reused (no training); one with
    another config is cleared and trained from scratch. No JAX work: the trainer is stubbed."""
    import argparse
    import json

    from ttjax import config as cfgmod
    from ttjax.cli import table4
    from ttjax.runs import write_json

    out = tmp_path / "t4"
    p = argparse.ArgumentParser()
    table4.add_arguments(p)
    args = p.parse_args(["--out", str(out), "--seeds", "2", "--rows", "DDPG,TD3"])
    per_seed = [{"eps_d_cm": 10.0, "eps_h_cm": 12.0, "success_rate": 0.99},
                {"eps_d_cm": 14.0, "eps_h_cm": 16.0, "success_rate": 0.97}]
    ddpg = table4._config(args, "ddpg", False, False)
    write_json(out / "ddpg" / "config.json", cfgmod.to_dict(ddpg))
    write_json(out / "ddpg" / "summary.json", {"per_seed": per_seed, "wall_s": 300.0, "compile_s": 20.0})
    td3 = table4._config(args, "td3", False, False)
    other = cfgmod.to_dict(td3)
    other["algo"]["learning_rate"] = 1e-3
    write_json(out / "td3" / "config.json", other)
    write_json(out / "td3" / "summary.json", {"per_seed": per_seed, "wall_s": 1.0, "compile_s": 0.0})
    (out / "td3" / "checkpoints" / "10").mkdir(parents=True)
    calls = []

    def fake_run(cfg, run_dir, resume=None, **kw):
        assert not (run_dir / "checkpoints").exists() and not (run_dir / "summary.json").exists()
        calls.append((cfg.algo.name, resume))
        return {"per_seed": per_seed, "wall_s": 5.0, "compile_s": 1.0}

    monkeypatch.setattr(trainer, "run", fake_run)
    monkeypatch.setattr(table4, "_plot", lambda *a, **k: None)
    assert main(["table4", "--out", str(out), "--seeds", "2", "--rows", "DDPG,TD3"]) == 0
    assert calls == [("TD3", None)]
    assert "DDPG: reused the finished run" in capsys.readouterr().out
    rows = {r["algo"]: r for r in json.loads((out / "table4.json").read_text())["rows"]}
    assert rows["DDPG"]["eps_d_cm"] == 12.0 and rows["DDPG"]["wall_s"] == 300.0
    assert rows["TD3"]["wall_s"] == 5.0
