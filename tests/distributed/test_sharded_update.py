"""BGS directions spread over 4 simulated host devices give the single-device update.

XLA_FLAGS must be set before jax starts, so the comparison runs in a fresh interpreter."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]

SCRIPT = r"""
import json, sys
import jax, jax.numpy as jnp, numpy as np
sys.path.insert(0, str(sys.argv[1]))
from reacher_env import Reacher
from ttjax import distributed, policies
from ttjax.learners import es

assert jax.device_count() == 4, jax.devices()
env = Reacher(horizon=12)
pol = policies.make(policies.PolicyConfig(kind="mlp"), (8, 11), 8)
fp = policies.flat(pol, jax.random.PRNGKey(0))
cfg = es.preset("bgs_sim", n_directions=8, n_repeats=2, horizon=12)
strategy = es.Strategy(cfg.resolved())
state0 = strategy.init(jax.random.PRNGKey(1), fp.theta0, 11)
key = jax.random.PRNGKey(2)
out = {}
for name, mesh in (("single", None), ("sharded", distributed.mesh_for(8))):
    upd = jax.jit(es.make_update(env, fp, cfg, jnp.ones(8), 5.0, mesh=mesh))
    s = state0
    for _ in range(3):
        s, m = upd(s, key)
    out[name] = np.asarray(s.theta).tolist()
    if mesh is not None:
        out["mesh_devices"] = int(mesh.devices.size)
        out["hlo_all_gather"] = "all-gather" in upd.lower(state0, key).compile().as_text()
out["mesh_for_6"] = distributed.mesh_size(distributed.mesh_for(6))   # 6 on 4 devices: 3 of them
print(json.dumps(out))
"""


# Long tier since session 31 (the 10-minute suite; 22 s, a fresh interpreter with 4 simulated devices).
@pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")
def test_sharded_update_matches_single_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(REPO / "tests" / "learners")],
                          capture_output=True, text=True, env=env, cwd=REPO, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["mesh_devices"] == 4
    assert res["hlo_all_gather"], "the sharded update never gathered: it did not run distributed"
    single, sharded = (np.asarray(res[k]) for k in ("single", "sharded"))
    assert np.abs(single - sharded).max() <= 1e-6, np.abs(single - sharded).max()
    assert np.abs(single).max() > 0
    assert res["mesh_for_6"] == 3
