"""Shared test setup: CPU JAX, a persistent compile cache, the recorded data (data/ in the repo)."""

import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
_cache = Path(__file__).resolve().parent.parent / ".cache" / "jax"
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_cache))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
# XLA's CPU compiles are most of the suite's time: with LLVM's expensive optimisation passes off, the four
# env modes' compile + 10 steps took 66 s against 84 s, and the heaviest env and cell test files 124 s
# against 152 s (-n 2), back to back on the 2-core VM (session 31); no number changes (the servo rollout
# digests of tests/envs/test_servo_model_rollout.py hold bit for bit; the suite passes). Tests only: ttjax
# keeps XLA's defaults (what the flag costs a long run's speed is not measured), and the tests that rerun a
# committed sysid report drop XLA_FLAGS for their subprocess.
#
# XLA's newer CPU fusion emitters (MLIR-based, on by default in jaxlib 0.10.2) compile about twice as slowly as
# the classic elemental emitters: the rally env's dynamics-mode step took 35.4 s of compile CPU with them and
# 15.6-18.4 s without (wall 22 -> 11-14 s, back to back on the idle 2-core VM, suite-speed branch), with the same
# numbers out (the servo rollout digests of tests/envs/test_servo_model_rollout.py hold bit for bit; the suite
# passes). Tests only, like the flag above.
_FAST_COMPILE = ("--xla_llvm_disable_expensive_passes=true", "--xla_cpu_use_fusion_emitters=false")
for _flag in _FAST_COMPILE:
    if _flag.split("=")[0] not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + _flag).strip()

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = REPO / "data"   # vendored recordings (data/README.md); the fixture keeps its old name


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.fail(f"recorded data not found at {SHARED_DATA} (vendored in the repository: data/README.md)")
    return SHARED_DATA
