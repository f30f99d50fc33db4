import dataclasses

import pytest

from ttjax import config
from ttjax.errors import InputError


@dataclasses.dataclass(frozen=True)
class Inner:
    sigma: float = config.bounded(0.025, lo=0.0, lo_open=True)
    mode: str = config.choice("servo", "servo", "dynamics")


@dataclasses.dataclass(frozen=True)
class Outer:
    seed: int = 0
    inner: Inner = config.nested(Inner)
    players: tuple[int, ...] = (1, 2)


def _write(tmp_path, text):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return p


def test_load_and_override(tmp_path):
    p = _write(tmp_path, "seed: 3\ninner:\n  sigma: 0.5\n")
    cfg = config.load(Outer, p, ["inner.mode=dynamics", "players=[3,4,5]"])
    assert cfg.seed == 3 and cfg.inner.sigma == 0.5 and cfg.inner.mode == "dynamics"
    assert cfg.players == (3, 4, 5)


def test_unknown_key_names_file_line_field(tmp_path):
    p = _write(tmp_path, "seed: 3\ninner:\n  sigmaa: 0.5\n")
    with pytest.raises(InputError) as e:
        config.load(Outer, p)
    msg = str(e.value)
    assert f"{p}:3" in msg and "inner.sigmaa" in msg and "unknown key" in msg


def test_bad_value_and_type(tmp_path):
    with pytest.raises(InputError, match=r"inner.sigma.*> 0"):
        config.load(Outer, _write(tmp_path, "inner:\n  sigma: 0\n"))
    with pytest.raises(InputError, match=r"c.yaml:1.*seed.*integer"):
        config.load(Outer, _write(tmp_path, "seed: abc\n"))
    with pytest.raises(InputError, match=r"inner.mode.*one of"):
        config.load(Outer, _write(tmp_path, "inner:\n  mode: fast\n"))
