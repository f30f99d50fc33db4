"""Run directories: metrics.csv, TensorBoard events, progress lines, plots, summary.json.

Every long job (train, sweep, table4, sysid, isr2) writes through `RunDir`, so
all of them show progress the same way (rate, ETA) and leave the same files.
Writes are atomic (temp file + rename): a killed run never leaves a
half-written JSON or PNG behind.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def normal_mode(path: str | Path) -> None:
    """Give a file from `tempfile.mkstemp` (0600) or a folder from `mkdtemp` (0700) the mode a
    plain `open`/`mkdir` would have (0644/0755 under the usual umask), before it is renamed into place."""
    os.chmod(path, (0o777 if Path(path).is_dir() else 0o666) & ~_umask())


def replace_dir(tmp: str | Path, out_dir: str | Path) -> None:
    """Put the finished folder `tmp` (beside `out_dir`) in `out_dir`'s place: an existing `out_dir`
    is moved aside first and deleted after, so old and new files never mix in it."""
    import shutil

    tmp, out_dir = Path(tmp), Path(out_dir)
    normal_mode(tmp)
    if not out_dir.exists():
        os.replace(tmp, out_dir)
        return
    old = Path(tempfile.mkdtemp(dir=out_dir.parent, prefix=f".{out_dir.name}.old."))
    os.replace(out_dir, old / out_dir.name)
    try:
        os.replace(tmp, out_dir)
    except BaseException:
        os.replace(old / out_dir.name, out_dir)
        raise
    finally:
        shutil.rmtree(old, ignore_errors=True)


def atomic_write_text(path: str | Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        normal_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if hasattr(x, "tolist"):
        return _jsonable(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json(path: str | Path, obj) -> None:
    atomic_write_text(path, json.dumps(_jsonable(obj), indent=2, sort_keys=False) + "\n")


def save_figure(fig, path: str | Path, dpi: int = 120) -> None:
    """Save a matplotlib figure atomically and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)


def plt():
    """matplotlib.pyplot with the non-interactive backend (headless machines, CI)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as pyplot

    return pyplot


def metrics_file(path: str | Path) -> Path | None:
    """`path` (a run's metrics.csv), or its gzipped copy `path`.gz where only that exists (a committed run's
    rows, gzipped where large); None where neither does."""
    path = Path(path)
    packed = path.with_name(path.name + ".gz")
    return path if path.exists() else packed if packed.exists() else None


def open_text(path: str | Path):
    """A text file for reading, gunzipped on the fly where its name ends in .gz."""
    import gzip

    path = Path(path)
    return gzip.open(path, "rt", newline="") if path.suffix == ".gz" else open(path, newline="")


class Progress:
    """One line per report: done/total, rate, ETA and the latest numbers."""

    def __init__(self, total: int, unit: str = "updates", stream=None, every_s: float = 2.0, start: int = 0):
        """`start`: units done before this process began (a resumed run); the rate and ETA count
        only this process's."""
        self.total, self.unit, self.start = int(total), unit, int(start)
        self.stream = stream or sys.stderr
        self.every_s = every_s
        self.t0 = time.perf_counter()
        self._last = -math.inf

    def update(self, done: int, force: bool = False, **numbers) -> None:
        now = time.perf_counter()
        if not force and now - self._last < self.every_s and done < self.total:
            return
        self._last = now
        elapsed = now - self.t0
        rate = (done - self.start) / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else float("nan")
        extra = "  ".join(f"{k}={_fmt(v)}" for k, v in numbers.items())
        print(f"[{done:>{len(str(self.total))}}/{self.total} {self.unit}] {rate:8.2f} {self.unit}/s "
              f"elapsed {_hms(elapsed)} ETA {_hms(eta)}  {extra}", file=self.stream, flush=True)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e5 else f"{v:.3e}"
    return str(v)


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "--:--"
    s = int(s)
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"


class RunDir:
    """The output folder of one run: metrics rows, TensorBoard scalars, plots, summary."""

    def __init__(self, path: str | Path, *, resume: bool = False, tensorboard: bool = True):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.metrics_path = self.path / "metrics.csv"
        self._rows: list[dict] = []
        self._keys: list[str] = []       # metrics.csv's columns, in order of first appearance
        self._written = 0                # rows of _rows that metrics.csv holds
        found = metrics_file(self.metrics_path) if resume else None
        if found is not None:
            with open_text(found) as fh:
                self._rows = [{k: _num(v) for k, v in r.items()} for r in csv.DictReader(fh)]
            for r in self._rows:
                self._keys.extend(k for k in r if k not in self._keys)
            # from a .gz: metrics.csv is written whole
            self._written = len(self._rows) if found == self.metrics_path else 0
        self._tb = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter

                self._tb = SummaryWriter(str(self.path / "tb"))
            except Exception:  # TensorBoard is a convenience; metrics.csv is the record
                self._tb = None

    @property
    def rows(self) -> list[dict]:
        return list(self._rows)

    def truncate(self, step_key: str, last_step: int) -> None:
        """Drop rows past `last_step` (resume from a checkpoint older than the CSV)."""
        self._rows = [r for r in self._rows if r.get(step_key, 0) <= last_step]
        self._rewrite()

    def log(self, row: Mapping[str, float], step_key: str = "update") -> None:
        row = {k: (float(v) if hasattr(v, "__float__") and not isinstance(v, (int, str)) else v)
               for k, v in row.items()}
        self._rows.append(row)
        if self._tb is not None:
            step = int(row.get(step_key, len(self._rows)))
            for k, v in row.items():
                if k != step_key and isinstance(v, (int, float)) and math.isfinite(v):
                    self._tb.add_scalar(k, v, step)
        self._flush()

    def _flush(self) -> None:
        """Append the rows metrics.csv lacks; rewrite it (atomically) only when a row brings a new
        column. Rewriting it on every row cost O(rows): 0.26 s per update at 11,400 rows (2-core VM),
        more than the GPU's update itself."""
        new = self._rows[self._written:]
        fresh = [k for r in new for k in r if k not in self._keys]
        if fresh or not self.metrics_path.exists():
            self._rewrite()
            return
        buf = io.StringIO()
        csv.DictWriter(buf, fieldnames=self._keys, restval="").writerows(new)
        with open(self.metrics_path, "a") as fh:   # one write per flush: a kill leaves whole rows
            fh.write(buf.getvalue())
        self._written = len(self._rows)

    def _rewrite(self) -> None:
        self._keys = []
        for r in self._rows:
            self._keys.extend(k for k in r if k not in self._keys)
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self._keys, restval="")
        w.writeheader()
        w.writerows(self._rows)
        atomic_write_text(self.metrics_path, buf.getvalue())
        self._written = len(self._rows)

    def learning_curve(self, x: str, ys: Iterable[str], name: str = "learning_curve.png",
                       title: str | None = None) -> Path:
        pyplot = plt()
        ys = [y for y in ys if any(y in r for r in self._rows)]
        fig, axes = pyplot.subplots(len(ys), 1, figsize=(7, 2.4 * max(1, len(ys))), squeeze=False,
                                    sharex=True)
        for ax, y in zip(axes[:, 0], ys):
            pts = [(r[x], r[y]) for r in self._rows if x in r and isinstance(r.get(y), (int, float))]
            if pts:
                xs, vs = np.array(pts).T
                ax.plot(xs, vs, lw=1.5)
            ax.set_ylabel(y)
            ax.grid(alpha=0.3)
        axes[-1, 0].set_xlabel(x)
        if title:
            axes[0, 0].set_title(title)
        out = self.path / name
        save_figure(fig, out)
        return out

    def summary(self, obj: dict, name: str = "summary.json") -> Path:
        out = self.path / name
        write_json(out, obj)
        return out

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()


def _num(v: str):
    try:
        f = float(v)
    except (TypeError, ValueError):
        return v
    return int(f) if f.is_integer() and "." not in v and "e" not in v.lower() else f
