"""Orbax checkpoints of a training run: the learner state pytree (params, normalizer, ES state,
update count; batched over seeds in a sweep) plus a JSON side file (config, RNG seed key, counters).

`Checkpointer(run_dir)` keeps the last few under run_dir/checkpoints/<update>; saves are
synchronous and atomic (orbax writes a temporary folder and renames it), so a killed run leaves
its last complete checkpoint behind and `--resume` continues from there.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import numpy as np

from ttjax.errors import InputError


def _ocp():
    import orbax.checkpoint as ocp  # imported lazily: orbax is slow to import

    return ocp


def _to_numpy(tree):
    return jax.tree_util.tree_map(lambda x: np.asarray(x), tree)


class Checkpointer:
    """Save/restore (state pytree, meta dict) by update count under `run_dir/checkpoints`."""

    def __init__(self, run_dir: str | Path, max_to_keep: int = 3, must_exist: bool = False):
        ocp = _ocp()
        self.dir = Path(run_dir).resolve() / "checkpoints"
        if must_exist and not self.dir.is_dir():
            raise InputError("no checkpoints to resume from", file=str(self.dir))
        options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True,
                                               enable_async_checkpointing=False)
        self._mgr = ocp.CheckpointManager(self.dir, options=options,
                                          item_names=("state", "meta"))

    def save(self, update: int, state: Any, meta: dict) -> None:
        ocp = _ocp()
        self._mgr.save(int(update), args=ocp.args.Composite(
            state=ocp.args.StandardSave(_to_numpy(state)), meta=ocp.args.JsonSave(meta)), force=True)
        self._mgr.wait_until_finished()

    def latest(self) -> int | None:
        return self._mgr.latest_step()

    def steps(self) -> list[int]:
        return list(self._mgr.all_steps())

    def meta(self, update: int | None = None) -> dict:
        """The JSON side file of checkpoint `update` (default: the latest), without the state: a
        cheap check that a checkpoint is there and readable before anything is built to restore it."""
        ocp = _ocp()
        update = self.latest() if update is None else update
        if update is None:
            raise InputError("no checkpoints to resume from", file=str(self.dir))
        try:
            out = self._mgr.restore(int(update), args=ocp.args.Composite(meta=ocp.args.JsonRestore()))
        except (KeyError, ValueError, OSError, RuntimeError) as err:
            first = str(err).strip().strip("'\"").splitlines()[0] if str(err).strip() else type(err).__name__
            raise InputError(f"cannot read checkpoint {update}: {first[:200]}",
                             file=str(self.dir / str(update))) from None
        return dict(out["meta"])

    def restore(self, like: Any, update: int | None = None) -> tuple[Any, dict]:
        """(state shaped like `like`, meta) of checkpoint `update` (default: the latest)."""
        ocp = _ocp()
        update = self.latest() if update is None else update
        if update is None:
            raise InputError("no checkpoints to resume from", file=str(self.dir))
        abstract = jax.tree_util.tree_map(lambda x: np.zeros(np.shape(x), np.asarray(x).dtype), like)
        try:
            out = self._mgr.restore(int(update), args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore()))
        except (KeyError, ValueError, OSError, RuntimeError) as err:
            # A checkpoint folder that is empty, truncated or of another state's shape: orbax's
            # message is pages of tensorstore spec; its first line says what is wrong.
            first = str(err).strip().strip("'\"").splitlines()[0] if str(err).strip() else type(err).__name__
            raise InputError(f"cannot restore checkpoint {update}: {first[:200]}",
                             file=str(self.dir / str(update))) from None
        state = jax.tree_util.tree_map(lambda ref, x: jax.numpy.asarray(x, dtype=np.asarray(ref).dtype),
                                       like, out["state"])
        return state, dict(out["meta"])

    def close(self) -> None:
        self._mgr.close()
