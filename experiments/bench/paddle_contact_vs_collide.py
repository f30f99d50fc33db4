"""The cell's paddle contact (MuJoCo's, ttjax.cell.ball_mjx) against the training sim's impact law
(ttjax.ball.impacts.collide) on the same impacts: is the fitted sim's paddle wrong in its tangential part?

Reads the paddle cases of experiments/results/cell_ball/convergence.json (cell_ball_convergence.py: the
ball's exit velocity and spin at the finest substep, blade without swing; tilts 0/30/60 deg, relative
speeds 5/15/25 m/s, spin none or 150 rad/s top) and predicts each exit with `collide` at the blade's
nominal restitution (its spring-damper's) and a range of friction coefficients; prints the tangential exit speed error
(relative to the blade) per case and its RMS per friction, and writes paddle_contact_vs_collide.json.

    JAX_PLATFORMS=cpu .venv/bin/python experiments/bench/paddle_contact_vs_collide.py
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from cell_ball_convergence import cases  # noqa: E402

from ttjax.ball.impacts import collide  # noqa: E402
from ttjax.cell.ball_mjx import MjxBallParams  # noqa: E402

RESULTS = HERE.parent / "results" / "cell_ball"
FRICTIONS = (1.0, 0.5, 0.3, 0.1)


def main() -> int:
    conv = json.loads((RESULTS / "convergence.json").read_text())
    p = MjxBallParams()
    # the blade's face-on restitution, that of MuJoCo's spring-damper at its damping ratio (ball_mjx docstring)
    z = p.paddle_dampratio
    e_blade = math.exp(-z * math.pi / math.sqrt(1.0 - z * z))
    phys = {x["label"]: x for x in conv["physics_at_finest_dt"]}
    rows = []
    for c in cases(1e-3, p.ball_radius_m, p.paddle_half_thickness_m):
        if c["kind"] != "paddle" or "swing 30" in c["label"] or c["label"] not in phys:
            continue
        x = phys[c["label"]]
        vp, n = c["paddle"][2], c["normal"]
        u_in, u_out = np.array(x["vel_in"]) - vp, np.array(x["vel_out"]) - vp

        def tang(u):
            return u - (u @ n) * n
        row = {"case": c["label"], "ut_in_mps": float(np.linalg.norm(tang(u_in))),
               "cell_ut_out_mps": float(np.linalg.norm(tang(u_out))), "cell_un_out_mps": float(u_out @ n), "err_mps": {}}
        for mu in FRICTIONS:
            v, _ = collide(u_in[None], np.array(x["spin_in"])[None], n[None], np.zeros((1, 3)), e_blade, mu, p.ball_radius_m)
            row["err_mps"][str(mu)] = float(np.linalg.norm(tang(np.asarray(v, np.float64)[0]) - tang(u_out)))
        rows.append(row)
        print(f"{row['case']:45s} ut in {row['ut_in_mps']:5.2f} cell out {row['cell_ut_out_mps']:5.2f}  "
              + "  ".join(f"mu {mu}: {row['err_mps'][str(mu)]:.2f}" for mu in FRICTIONS))
    rms = {str(mu): float(np.sqrt(np.mean([r["err_mps"][str(mu)] ** 2 for r in rows]))) for mu in FRICTIONS}
    print("tangential exit error RMS (m/s): " + ", ".join(f"mu {k}: {v:.3f}" for k, v in rms.items()))
    out = RESULTS / "paddle_contact_vs_collide.json"
    out.write_text(json.dumps({"what": __doc__.splitlines()[0], "restitution": e_blade, "rms_tangential_err_mps": rms,
                               "cases": rows, "source": "experiments/results/cell_ball/convergence.json"}, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
