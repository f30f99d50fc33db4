"""Shared test setup: CPU JAX, a persistent compile cache, the recorded data (data/ in the repo)."""

import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
_cache = Path(__file__).resolve().parent.parent / ".cache" / "jax"
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_cache))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = REPO / "data"   # vendored recordings (data/README.md); the fixture keeps its old name


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.fail(f"recorded data not found at {SHARED_DATA} (vendored in the repository: data/README.md)")
    return SHARED_DATA
