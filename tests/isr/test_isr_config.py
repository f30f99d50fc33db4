"""ISR2Config checks that run before anything is trained or written (fast: no env compiled)."""

import pytest

from ttjax import config, isr2
from ttjax.errors import InputError


def test_bad_init_from_is_one_error_and_writes_nothing(tmp_path):
    not_a_run = tmp_path / "empty"
    not_a_run.mkdir()
    cfg = config.from_dict(isr2.ISR2Config, {"player": "player3", "init_from": str(not_a_run)}, file="t.yaml")
    out = tmp_path / "out"
    with pytest.raises(InputError, match="init_from"):
        isr2.run(cfg, out, log=lambda m: None)
    assert not out.exists()
