# Two entry points (README): `make run` installs and runs the main job on a
# small CPU default; `make test` installs and runs the test suite.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
OUT ?= runs/quickstart

.PHONY: install run test test-all bench clean

$(BIN)/ttjax: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	@touch $(BIN)/ttjax

install: $(BIN)/ttjax

run: install
	$(BIN)/ttjax quickstart --out $(OUT)

# Two workers, one test file each (module-scoped compiled fixtures stay within a worker):
# XLA compiles are mostly single-threaded, so this halves the wall time on 2 cores. The heaviest
# files go first (pytest drops the repeats in `tests`) so that no long file starts last: on the
# 2-core VM of session 21, 616 s in collection order, 588 s this way (the files' times sum to 1133 s).
# test_env_modes.py (the four env modes' compiles, 119 s of a 1,129 s sum in session 31) goes first.
HEAVY_FIRST = tests/envs/test_env_modes.py tests/sysid/test_loop.py tests/envs/test_pretrain.py tests/stroke/test_env.py \
	tests/test_train_cli.py tests/stroke/test_td3.py tests/learners/test_es_policy.py
test: install
	JAX_PLATFORMS=cpu $(BIN)/python -m pytest -n 2 --dist loadfile --durations=15 $(HEAVY_FIRST) tests

# Everything, the long tier included (TTJAX_SLOW_TESTS=1: more sysid hidden effects, the
# end-to-end i-S2R loop, the sweep's player batch); its four sysid cases alone took 438 s on
# the slow 2-core VM of experiments/bench/RESULTS.md.
test-all: install
	TTJAX_SLOW_TESTS=1 JAX_PLATFORMS=cpu $(BIN)/python -m pytest -n 2 --dist loadfile --durations=15 $(HEAVY_FIRST) tests

clean:
	rm -rf $(VENV) runs .cache
