"""Time `ttjax sysid` through the CLI on the committed cases (rig_a, MPI launcher), each from a cold
start: its own process, an empty JAX compilation cache, XLA_FLAGS unset (the CLI sets its devices and
pinned CPU code). Checks each run against the committed report (same effects; held-out and forecast
errors, relative difference) and writes a JSON of wall times, load averages and figures.

    python experiments/bench/sysid_cli_speed.py --out /tmp/speed.json
    python experiments/bench/sysid_cli_speed.py --repo /tmp/old_checkout --out /tmp/speed_old.json

`--repo` runs another checkout's code (its `ttjax` package, imported from its root) on its own data
files; the committed reports compared with are this checkout's. Run the old and new code back to back
on one machine: speeds of shared VMs move by 2x within an hour (record the load with each)."""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[2]
CASES = {
    "rig_a": ["data/rig_a.csv"],
    "mpi_launcher": ["data/real/mpi_launcher.csv", "--frame", "auto"],
}


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), platform.processor())
    except OSError:
        return platform.processor()


def _commit(repo: Path) -> str:
    run = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no", "--", "ttjax"],
                           capture_output=True, text=True).stdout.strip()
    return run.stdout.strip() + (" (ttjax/ modified)" if dirty else "")


def run_case(name: str, repo: Path, work: Path) -> dict:
    """One cold CLI run of case `name` with `repo`'s code; its wall time, load and figures."""
    out = work / name
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "PYTHONPATH")}
    env.update(TTJAX_JAX_CACHE=str(work / f"{name}_jax_cache"), JAX_PLATFORMS="cpu", PYTHONUNBUFFERED="1")
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    run = subprocess.run([sys.executable, "-m", "ttjax.cli", "sysid", *CASES[name], "--out", str(out)], cwd=repo,
                         env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    rec = {"case": name, "command": "ttjax sysid " + " ".join(CASES[name]), "wall_s": round(wall, 1),
           "load_avg_start": [round(x, 2) for x in load0], "load_avg_end": [round(x, 2) for x in os.getloadavg()],
           "returncode": run.returncode}
    if run.returncode != 0:
        rec["stderr_tail"] = run.stderr[-2000:]
        return rec
    (work / f"{name}.log").write_text(run.stderr)
    new = json.loads((out / "report.json").read_text())
    old = json.loads((HERE / "experiments" / "sysid" / name / "report.json").read_text())
    rec.update(effects=new["final"]["terms"]["effects"],
               same_effects=new["final"]["terms"]["effects"] == old["final"]["terms"]["effects"],
               xla_devices=new["diagnosis"].get("xla_devices"), xla_cpu_code_pinned=new["diagnosis"].get("xla_cpu_code_pinned"),
               # the process's own CPU seconds (its share of a loaded machine does not enter them)
               cpu_s=round(new["diagnosis"].get("cpu_time_s", float("nan")), 1),
               identify_wall_s=round(new["diagnosis"].get("wall_time_s", float("nan")), 1))
    for key in ("holdout_rmse_m", "forecast_rmse_m"):
        rec[key] = new["final"][key]
        rec[key.replace("_m", "_rel_diff")] = new["final"][key] / old["final"][key] - 1.0
    fit_new, fit_old = out / "fit.npz", HERE / "experiments" / "sysid" / name / "fit.npz"
    if fit_old.is_file() and fit_new.is_file():
        rec["fit_npz_identical"] = fit_new.read_bytes() == fit_old.read_bytes()
    return rec


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="rig_a,mpi_launcher", help="comma-separated, of " + ", ".join(CASES))
    ap.add_argument("--repo", default=str(HERE), help="checkout whose code runs (default: this one)")
    ap.add_argument("--out", required=True, help="JSON file to write")
    args = ap.parse_args()
    repo = Path(args.repo).resolve()
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    result = {"repo_commit": _commit(repo), "cpu": _cpu(), "cores_usable": cores, "runs": []}
    with tempfile.TemporaryDirectory(prefix="sysid_speed_") as tmp:
        for name in args.cases.split(","):
            rec = run_case(name, repo, Path(tmp))
            result["runs"].append(rec)
            print(json.dumps(rec), file=sys.stderr, flush=True)
            Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return 0 if all(r["returncode"] == 0 for r in result["runs"]) else 1


if __name__ == "__main__":
    sys.exit(main())
