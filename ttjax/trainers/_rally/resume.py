"""Resuming a rally run: what a resumed run may not change, and its output folder."""

from __future__ import annotations

import shutil
from pathlib import Path

from ttjax.errors import InputError

# Config sections that fix what a checkpoint contains: a resumed run must not change them
# (except their speed switches, RESUME_FREE: how the updates run, not what they compute).
RESUME_FIXED = ("player", "seed", "env_class", "env", "policy", "learner", "init_from")


RESUME_FREE = ("learner.speed", "env.speed")


def first_difference(a, b, prefix: str) -> str | None:
    if prefix in RESUME_FREE:
        return None
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            found = first_difference(a.get(k), b.get(k), f"{prefix}.{k}")
            if found:
                return found
        return None
    return None if a == b else prefix


def lookup(d, dotted: str):
    for part in dotted.split("."):
        d = d.get(part) if isinstance(d, dict) else None
    return d


def check_resume(cfg_dict: dict, saved: dict, saved_update: int, file: str | None):
    for key in RESUME_FIXED:
        where = first_difference(cfg_dict.get(key), saved.get(key), key)
        if where is not None:
            raise InputError(f"differs from the checkpointed run's ({lookup(saved, where)!r} there, "
                             f"{lookup(cfg_dict, where)!r} here); a resumed run keeps its config",
                             file=file, field=where)
    if cfg_dict["updates"] < saved_update:
        raise InputError(f"the checkpoint is already at update {saved_update}", file=file, field="updates")


def prepare_out(out_dir: Path, resume: Path | None) -> None:
    if resume is not None and resume.resolve() != out_dir.resolve():
        out_dir.mkdir(parents=True, exist_ok=True)
        for name in ("metrics.csv", "metrics.csv.gz"):
            if (resume / name).exists():
                shutil.copy2(resume / name, out_dir / name)
        if (resume / "checkpoints").is_dir() and not (out_dir / "checkpoints").exists():
            shutil.copytree(resume / "checkpoints", out_dir / "checkpoints")
