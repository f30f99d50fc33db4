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
