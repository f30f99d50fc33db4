"""Shared test setup: CPU JAX, a persistent compile cache, the shared data path."""

import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
_cache = Path(__file__).resolve().parent.parent / ".cache" / "jax"
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_cache))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")

import pytest  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.fail(f"recorded data not found at {SHARED_DATA} (expected ../shared/data beside the checkout)")
    return SHARED_DATA
