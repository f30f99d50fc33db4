"""The imitation warm start (ttjax/pretrain.py, `ttjax pretrain`) and `init_from:` on the real rally
env: the fit lowers the imitation error, and a BGS run started from the folder begins exactly
at the imitated policy (its initial evaluation equals the pretrain's final one)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import pretrain
from ttjax.cli import main

CONFIG = """\
task: rally
player: s2r_oracle
seed: 1
updates: 1
checkpoint_every: 1
eval_episodes: 4
env_class: envs.rally:RallyEnv
env: {robot_mode: servo, kinematics: chain, episode_steps: 110}
policy: {kind: cnn}
learner: {preset: bgs_sim, n_directions: 2, n_repeats: 1, horizon: 110}
pretrain: {rounds: 2, episodes: 6, fit_steps: 60, batch: 64, noise: 0.05}
progress_every_s: 0
"""


@pytest.fixture(scope="module")
def cfg_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("cfg") / "rally_pretrain.yaml"
    p.write_text(CONFIG)
    return p


@pytest.fixture(scope="module")
def pretrained(cfg_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("pre") / "run"
    assert main(["pretrain", str(cfg_path), "--out", str(out)]) == 0
    return out


def test_pretrain_outputs_and_rounds(pretrained):
    s = json.loads((pretrained / "summary.json").read_text())
    assert s["algo"] == "dagger_scripted" and s["rounds"] == 2 and s["n_params"] == 976
    rows = (pretrained / "metrics.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("round,")
    samples = [int(float(r.split(",")[2])) for r in rows[1:]]
    assert samples[1] > samples[0] > 0            # DAgger aggregates the rounds' data
    assert (pretrained / "config.json").is_file() and (pretrained / "checkpoints").is_dir()


def test_bgs_starts_from_the_pretrained_policy(cfg_path, pretrained, tmp_path):
    out = tmp_path / "warm"
    assert main(["train", str(cfg_path), "--set", f"init_from={pretrained}", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    pre = json.loads((pretrained / "summary.json").read_text())
    assert s["init_from"] == str(pretrained)
    # Same policy, same normaliser, same evaluation throws: the same numbers.
    assert s["eval_initial"]["mean_return"] == pytest.approx(pre["eval"]["mean_return"], abs=1e-5)
    assert s["eval_initial"]["hit_rate"] == pre["eval"]["hit_rate"]


def test_init_from_a_folder_that_is_not_a_run_is_one_line_exit_2(cfg_path, tmp_path, capsys):
    assert main(["train", str(cfg_path), "--set", f"init_from={tmp_path}", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert "field 'init_from'" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_fit_lowers_the_imitation_error():
    """A regression the fit must solve: targets made by a known CNN from random observations."""
    from ttjax import policies

    pol = policies.cnn()
    fp = policies.flat(pol, jax.random.PRNGKey(0))
    teacher = policies.flat(pol, jax.random.PRNGKey(1)).theta0
    scale = jnp.ones(8)
    obs = jax.random.normal(jax.random.PRNGKey(2), (512, 8, 11))
    target = jax.vmap(lambda o: fp.apply(teacher, o, scale))(obs)
    norm = pretrain.norm_from_data(np.asarray(obs), np.ones(512))
    mse = lambda th: float(jnp.mean((jax.vmap(lambda o: fp.apply(th, norm.normalize(o, 5.0), scale))(obs) - target) ** 2))  # noqa: E731
    fit = pretrain.make_fit(fp, scale, 5.0, steps=300, batch=128, lr=3e-3)
    theta, _ = fit(fp.theta0, norm, obs, target, jax.random.PRNGKey(3))
    assert mse(theta) < 0.3 * mse(fp.theta0)
