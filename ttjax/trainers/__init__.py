"""Trainers: one module per task; `ttjax train` and `ttjax sweep` dispatch on a config's `task:` key.

A config file's top-level `task: <name>` selects `ttjax.trainers.<name>` (rally: BGS/ARS on the
i-S2R rally env; stroke: the TD3 family on the Gao stroke env).

The interface a trainer module provides (the stroke engineer follows this):

    CONFIG: type
        A frozen dataclass (ttjax/config.py) that is the whole schema of the task's YAML, with a
        field `task: str` whose default is the module's name. `load_config(path, overrides)`
        below builds it, so an unknown key or bad value is one `InputError` naming file/line/field.

    train(config_path, overrides, out_dir, resume=None) -> dict
        config_path: str | Path of the YAML; overrides: list of "dotted.key=value" (`--set`);
        out_dir: the run folder (created; written through `ttjax.runs.RunDir`: metrics.csv,
        tb/, learning_curve.png, summary.json; checkpoints under out_dir/checkpoints);
        resume: None, or a run folder whose last checkpoint the run continues from (usually the
        same folder as out_dir). A resumed run must reach the same parameters as an
        uninterrupted run with the same seed.
        Returns the summary dict that was written to out_dir/summary.json. Its keys are
        {"algo", "seed", "updates", "env_steps", "wall_s", "eval": {...}} plus task keys (rally
        adds "player" and eval {"hit_rate", "return_rate", "mean_sparse_reward"}).
        Progress goes to stderr through `ttjax.runs.Progress`; nothing is printed to stdout
        except by the CLI.

    sweep(config_path, overrides, out_dir) -> dict           (optional)
        Many runs in one go (rally: seeds x players, the seeds of one player vmapped); writes a
        table (sweep.md + sweep.json) and a PNG into out_dir and returns the table as a dict.
        A trainer without `sweep` makes `ttjax sweep` exit 2 with a clear message.

Bad input raises `ttjax.errors.InputError` before anything is written to out_dir.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path
from types import ModuleType

from ttjax import config
from ttjax.errors import InputError


def available() -> list[str]:
    """Names of the trainer modules in this package (the valid values of `task:`)."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def task_of(config_path: str | Path, overrides: list[str] | None = None) -> str:
    """The `task:` key of a config file (after `--set` overrides), validated against `available()`."""
    data = config.apply_overrides(config.load_yaml(config_path), overrides)
    lines = getattr(data, "lines", {})
    if "task" not in data:
        raise InputError(f"missing key 'task' (one of: {', '.join(available())})",
                         file=str(config_path), line=1, field="task")
    task = data["task"]
    if task not in available():
        raise InputError(f"unknown task {task!r} (one of: {', '.join(available())})",
                         file=str(config_path), line=lines.get("task"), field="task")
    return task


def get(task: str) -> ModuleType:
    """The trainer module for `task`."""
    if task not in available():
        raise InputError(f"unknown task {task!r} (one of: {', '.join(available())})", field="task")
    return importlib.import_module(f"{__name__}.{task}")


def load_config(cls, config_path: str | Path, overrides: list[str] | None = None):
    """Load and validate a trainer's config; shared so every task reports errors alike."""
    return config.load(cls, config_path, overrides)


def train(config_path: str | Path, overrides: list[str] | None, out_dir: str | Path,
          resume: str | Path | None = None) -> dict:
    """Dispatch to `ttjax.trainers.<task>.train` by the config's `task:` key."""
    return get(task_of(config_path, overrides)).train(config_path, overrides or [], out_dir, resume)


def sweep(config_path: str | Path, overrides: list[str] | None, out_dir: str | Path) -> dict:
    """Dispatch to `ttjax.trainers.<task>.sweep`; a task without one is an `InputError`."""
    task = task_of(config_path, overrides)
    mod = get(task)
    if not hasattr(mod, "sweep"):
        raise InputError(f"task {task!r} has no sweep", file=str(config_path), field="task")
    return mod.sweep(config_path, overrides or [], out_dir)
