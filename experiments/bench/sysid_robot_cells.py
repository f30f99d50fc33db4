"""The robot identification's bars on more than one cell (issue 34): for each cell, its logs
(experiments/bench/sysid_robot_logs.py --cell FILE), `ttjax sysid-robot --coupled` on them and the bars of the
loaded model (experiments/bench/sysid_robot_bars.py: what servo_model.json holds and the rally env steps) ->
OUT/cells.json and OUT/cells.md (written here, never by hand).

    python experiments/bench/sysid_robot_cells.py --cell NAME=LOGS_DIR:FIT_DIR [--cell ...]
        [--out experiments/results/sysid_robot_cells] [--device TEXT]

A FIT_DIR without servo_model.json is fitted first (the CLI, minutes on a CPU). The logs as the issue's runs
made them: `sysid_robot_logs.py LOGS --cell experiments/cells/NAME.yaml --episodes 16 --extra-steps 0.1,0.2,0.3
--extra-stairs 0.08,0.15` (64 episodes of 2.4 s).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

JOINTS = ("gantry_x", "gantry_y", "j1", "j2", "j3", "j4", "j5", "j6")


def one_cell(name: str, logs: Path, fit: Path) -> dict:
    sys.path.insert(0, str(Path(__file__).parent))
    from sysid_robot_bars import bars

    if not (fit / "servo_model.json").is_file():
        from ttjax.cli import main as cli_main

        if cli_main(["sysid-robot", str(logs / "joints.csv"), "--out", str(fit), "--coupled"]) != 0:
            raise SystemExit(f"{logs / 'joints.csv'}: the fit failed")
    res = bars(logs, fit)
    hidden = json.loads((logs / "hidden.json").read_text())
    report = json.loads((fit / "report.json").read_text())
    per_joint = {}
    for n in JOINTS:
        v = res["per_joint"][n]
        per_joint[n] = {"hidden_delay_s": v["delay_hidden_s"], "cell_step_tau_s": v["cell_step_tau_s"],
                        "loaded": v["loaded"],
                        "per_joint_surrogate": {"delay_s": v["delay_fit_s"], "delay_rel_err": v["delay_rel_err"],
                                                "step_tau_s": v["fit_step_tau_s"], "step_tau_rel_err": v["tau_rel_err"],
                                                "track_q_ratio": v["track_q_ratio"]},
                        "delay_per_episode": (report["per_joint"][n].get("coupled") or {}).get("delay_per_episode")}
    s = res["summary"]
    return {"cell": hidden.get("cell") or "experiments/cells/default.yaml", "hidden": hidden["hidden"],
            "logs": {k: hidden[k] for k in ("episodes", "extra_steps", "extra_stairs", "duration_s", "seed", "tick_s")
                     if k in hidden},
            "fit": {"applied": report["applied"], "servo_model_format": s["loaded"]["format"]},
            "per_joint": per_joint, "summary": {"loaded": s["loaded"],
                                                "per_joint_surrogate": {k: s[k] for k in (
                                                    "delay_within_10pct", "step_tau_within_10pct",
                                                    "track_q_within_third", "track_q_ratio_max")}}}


def markdown(res: dict) -> str:
    pct = lambda x: f"{x:+.1%}"  # noqa: E731
    mark = lambda ok, text: f"**{text}**" if ok else text  # noqa: E731
    out = ["# The robot identification on two cells (issue 34)", "",
           f"Written by `experiments/bench/sysid_robot_cells.py` ({res['device']}; the fits by `ttjax sysid-robot "
           f"--coupled` at {res['fit_commit']}, the bars at {res['bars_commit']}). Per joint, the model the rally env "
           "loads (`ttjax sysid-robot --coupled`'s servo_model.json, format 2, stepped as the env steps it) against the "
           "cell's hidden values: the mean delay within 10 %, the first-order time constant of its step response at the "
           "reference pose against the same fit to the cell's step (within 10 %), the held-out q RMSE over the default "
           "surrogate's (<= 1/3); bold: within the bar. The per-joint surrogate (servo_model_per_joint.json) below for "
           "comparison.", ""]
    for name, c in res["cells"].items():
        pj, s = c["per_joint"], c["summary"]["loaded"]
        out += [f"## {name} (`{c['cell']}`)", "",
                f"Logs: {c['logs'].get('episodes')} episodes of {c['logs'].get('duration_s')} s (extra steps "
                f"{c['logs'].get('extra_steps')}, staircases {c['logs'].get('extra_stairs')}); the fit "
                f"{c['fit']['applied'].get('wall_time_s', 0):.0f} s wall.", "",
                "| | " + " | ".join(JOINTS) + " |", "|---|" + "---|" * len(JOINTS)]
        row = lambda label, f: out.append(f"| {label} | " + " | ".join(f(pj[n]) for n in JOINTS) + " |")  # noqa: E731
        row("hidden delay (ms)", lambda v: f"{v['hidden_delay_s'] * 1e3:.2f}")
        row("loaded delay (ms)", lambda v: f"{v['loaded']['delay_s'] * 1e3:.2f}")
        row("delay error", lambda v: mark(abs(v["loaded"]["delay_rel_err"]) <= 0.1, pct(v["loaded"]["delay_rel_err"])))
        row("delay spread kept (ms)", lambda v: f"{v['loaded']['delay_spread_s'] * 1e3:.2f}")
        row("cell step tau (ms)", lambda v: f"{v['cell_step_tau_s'] * 1e3:.1f}")
        row("loaded step tau (ms)", lambda v: f"{v['loaded']['step_tau_s'] * 1e3:.1f}")
        row("step tau error", lambda v: mark(abs(v["loaded"]["step_tau_rel_err"]) <= 0.1, pct(v["loaded"]["step_tau_rel_err"])))
        row("held-out q RMSE / default", lambda v: mark(v["loaded"]["track_q_ratio"] <= 1 / 3, f"{v['loaded']['track_q_ratio']:.3f}"))
        row("per-joint surrogate: delay", lambda v: mark(abs(v["per_joint_surrogate"]["delay_rel_err"]) <= 0.1,
                                                         pct(v["per_joint_surrogate"]["delay_rel_err"])))
        row("per-joint surrogate: step tau", lambda v: mark(abs(v["per_joint_surrogate"]["step_tau_rel_err"]) <= 0.1,
                                                            pct(v["per_joint_surrogate"]["step_tau_rel_err"])))
        row("per-joint surrogate: held-out q / default", lambda v: mark(v["per_joint_surrogate"]["track_q_ratio"] <= 1 / 3,
                                                                        f"{v['per_joint_surrogate']['track_q_ratio']:.3f}"))
        p = c["summary"]["per_joint_surrogate"]
        out += ["", f"Loaded model (format {s['format']}): delay {s['delay_within_10pct']}/8 (worst "
                f"{s['delay_rel_err_max']:.1%}), step tau {s['step_tau_within_10pct']}/8 (worst {s['step_tau_rel_err_max']:.1%}), "
                f"tracking {s['track_q_within_third']}/8 (worst {s['track_q_ratio_max']:.3f}); delay spread kept at most "
                f"{s['delay_spread_s_max'] * 1e3:.2f} ms. Per-joint surrogate: delay {p['delay_within_10pct']}/8, step tau "
                f"{p['step_tau_within_10pct']}/8, tracking {p['track_q_within_third']}/8.", ""]
    return "\n".join(out)


def _commit() -> str | None:
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def main(argv=None) -> int:
    from ttjax.runs import write_json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cell", action="append", required=True, metavar="NAME=LOGS_DIR:FIT_DIR")
    ap.add_argument("--out", type=Path, default=Path("experiments/results/sysid_robot_cells"))
    ap.add_argument("--device", default="shared 2-core CPU VM")
    ap.add_argument("--fit-commit", default=None, help="the commit the fits ran at (default: this one)")
    args = ap.parse_args(argv)
    cells = {}
    for spec in args.cell:
        name, _, dirs = spec.partition("=")
        logs, _, fit = dirs.partition(":")
        if not (name and logs and fit):
            ap.error(f"--cell {spec!r}: expected NAME=LOGS_DIR:FIT_DIR")
        cells[name] = one_cell(name, Path(logs), Path(fit))
        print(name, json.dumps(cells[name]["summary"]))
    here = _commit()
    res = {"device": args.device, "bars_commit": here, "fit_commit": args.fit_commit or here, "cells": cells}
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "cells.json", res)
    (args.out / "cells.md").write_text(markdown(res) + "\n")
    print(f"wrote {args.out / 'cells.json'}, {args.out / 'cells.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
