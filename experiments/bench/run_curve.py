"""A rally run's learning curve so far, for a run that is still going or was cut short (a finished
`ttjax train` writes its own learning_curve.png): the C.1 evaluation rows of metrics.csv (hit and
return rate every eval_every updates), the first update at which each passes 50 % and 80 %, the
updates done and the wall time, as curve.json and learning_curve.png in --out.

  python experiments/bench/run_curve.py runs/isr2_cell_scratch --out experiments/results/isr2_cell_scratch
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from ttjax.errors import InputError
from ttjax.runs import RunDir, metrics_file, open_text, write_json

RATES = ("eval_hit_rate", "eval_return_rate")


def _rows(metrics: Path) -> list[dict]:
    found = metrics_file(metrics)      # or a committed run's metrics.csv.gz
    if found is None:
        raise InputError("no metrics.csv (not a ttjax train run folder?)", file=str(metrics))
    with open_text(found) as fh:
        rows = list(csv.DictReader(fh))
    if not rows or "update" not in rows[0]:
        raise InputError("field 'update' missing", file=str(metrics), line=1)
    return rows


def summarise(run: Path, target: int | None) -> dict:
    rows = _rows(run / "metrics.csv")
    evals = [{"update": int(r["update"]), **{k: float(r[k]) for k in RATES}}
             for r in rows if r.get(RATES[0])]
    passes = {k: {str(level): next((e["update"] for e in evals if e[k] >= level / 100), None)
                  for level in (50, 80)} for k in RATES}
    last = rows[-1]
    return {"run": run.name, "updates_done": int(last["update"]), "updates_target": target,
            "cut_short": target is not None and int(last["update"]) < target,
            "env_steps": float(last["env_steps"]), "wall_s": float(last["wall_s"]),
            "first_update_at_or_above": passes, "evals": evals}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a ttjax train run folder")
    ap.add_argument("--out", type=Path, default=None, help="folder for curve.json and the PNG (default: RUN)")
    ap.add_argument("--target", type=int, default=None, help="the run's planned updates (says whether it was cut short)")
    a = ap.parse_args(argv)
    try:
        out = summarise(a.run, a.target)
    except InputError as err:
        print(f"run_curve: {err}", file=sys.stderr)
        return 2
    dest = a.out or a.run
    dest.mkdir(parents=True, exist_ok=True)
    write_json(dest / "curve.json", out)
    rd = RunDir(a.run, resume=True, tensorboard=False)
    png = rd.learning_curve("update", ["return_mean", *RATES, "fault_frac"],
                            title=f"{a.run.name}: {out['updates_done']} updates"
                                  + (f" of {a.target} (cut short)" if out["cut_short"] else ""))
    if dest.resolve() != a.run.resolve():
        (dest / png.name).write_bytes(png.read_bytes())
    for e in out["evals"]:
        print(f"update {e['update']:>6}: hit {e['eval_hit_rate']:.3f} return {e['eval_return_rate']:.3f}")
    print(f"passes: {out['first_update_at_or_above']}; wall {out['wall_s']:.0f} s")
    print(dest / "curve.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
