"""Long tier (TTJAX_SLOW_TESTS=1): the committed sysid reports reproduce from a clean state.

Each case runs the documented command (`ttjax sysid ...`, its own process, so the CLI's XLA device
count and pinned CPU code apply) into a fresh folder with an empty compilation cache, and checks the
same effects as the committed report, with the held-out and forecast errors within 1 %. On the idle
2-core VM of 2026-12-25 rig_a took about 2 minutes, MPI about 8 (up to 25 on a loaded VM; docs/sysid.md).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SLOW = pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")
REL = 0.01

CASES = [
    pytest.param("rig_a", ["data/rig_a.csv"], marks=SLOW, id="rig_a"),
    pytest.param("mpi_launcher", ["data/real/mpi_launcher.csv", "--frame", "auto"], marks=SLOW, id="mpi_launcher"),
]


@pytest.mark.parametrize("name,args", CASES)
def test_the_committed_report_reproduces(name, args, tmp_path):
    from ttjax.sysid import _has_avx2

    if not _has_avx2():
        pytest.skip("not an x86-64 host with AVX2: XLA's CPU code is not pinned, the figures may differ")
    committed = json.loads((ROOT / "experiments" / "sysid" / name / "report.json").read_text())
    out = tmp_path / "out"
    env = {**os.environ, "TTJAX_JAX_CACHE": str(tmp_path / "jax_cache"), "JAX_PLATFORMS": "cpu"}
    env.pop("XLA_FLAGS", None)
    run = subprocess.run([sys.executable, "-m", "ttjax.cli", "sysid", *args, "--out", str(out)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=3600)
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    assert report["diagnosis"]["xla_cpu_code_pinned"] and committed["diagnosis"].get("xla_cpu_code_pinned")
    # numpy's and OpenBLAS's kernels too (ttjax.sysid.pin_host_numerics), or the figures are another
    # host's bits (a Zen 3 VM did not reproduce the MPI report written on a Zen 4 one before they were)
    assert report["diagnosis"]["host_numerics"]["pinned"], report["diagnosis"]["host_numerics"]
    assert committed["diagnosis"].get("host_numerics", {}).get("pinned")
    new, old = report["final"], committed["final"]
    assert new["terms"]["effects"] == old["terms"]["effects"], run.stderr[-6000:]
    for key in ("holdout_rmse_m", "forecast_rmse_m"):
        assert new[key] == pytest.approx(old[key], rel=REL), (key, run.stderr[-6000:])
    assert report["unexplained"] == committed["unexplained"]
