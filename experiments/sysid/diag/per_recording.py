"""Fit each MPI launcher recording on its own: split mpi_launcher.csv by the recording column of
mpi_launcher_meta.csv and run `ttjax sysid --frame auto` on each part (its own frame, effects and
shared values), to see whether differences between recording sessions (balls, air) are what keeps
the whole set off the noise floor. Run from the repo root; writes runs/per_rec/.

    python experiments/sysid/diag/per_recording.py
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

DATA = Path("data/real")
OUT = Path("runs/per_rec")


def main() -> int:
    meta = {r["traj_id"]: r["recording"] for r in csv.DictReader(open(DATA / "mpi_launcher_meta.csv"))}
    parts: dict[str, list[dict]] = {}
    for r in csv.DictReader(open(DATA / "mpi_launcher.csv")):
        parts.setdefault(meta[r["traj_id"]], []).append(r)
    OUT.mkdir(parents=True, exist_ok=True)
    for name, rows in parts.items():
        path = OUT / f"{name}.csv"
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=["traj_id", "t", "x", "y", "z"])
            w.writeheader()
            w.writerows(rows)
        out = OUT / f"out_{name}"
        run = subprocess.run([sys.executable, "-m", "ttjax.cli", "sysid", str(path), "--frame", "auto",
                              "--out", str(out)], capture_output=True, text=True)
        if run.returncode:
            print(f"{name}: {run.stderr.strip().splitlines()[-1]}")
            continue
        rep = json.loads((out / "report.json").read_text())
        print(f"{name} ({rep['n_trajectories']} trajectories): held-out {1e3 * rep['final']['holdout_rmse_m']:.2f} mm "
              f"= {rep['final']['holdout_rmse_m'] / rep['noise_floor_m']:.2f}x floor {1e3 * rep['noise_floor_m']:.2f} mm, "
              f"forecast {1e3 * rep['final']['forecast_rmse_m']:.1f} mm, effects {rep['final']['terms']['effects']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
