"""Contact-gated stepping of the cell's ball (ttjax/cell/ball_gated.py) against stepping at dt throughout.

The 72 impacts of cell_ball_convergence.py (36 table, 36 paddle up to 25 m/s relative) are run
1. by `MjxBall.step` at dt/4 (the reference of issue 33's convergence bar), with mjx.step's own
   solver loop of 4 Newton iterations (converged),
2. by `MjxBall.step` at dt, the same solver (what the cell ran before gating),
3. by `GatedMjxBall.advance` at dt with the default solver (2 unrolled iterations): one policy step of --window-ms in robot steps of --robot-step-ms,
   free flight by conservative advancement and RK4, fine mjx.steps only within the gate margin.
and the exit velocity and spin of 2 and 3 are compared with 1 (the bar's measure: within 1 %), as well
as 3 with 2. Pass-throughs and contact events are counted in each.

Writes experiments/results/cell_ball/gated.json and gated.png; prints a table.
CPU:  JAX_PLATFORMS=cpu .venv/bin/python experiments/bench/cell_ball_gated.py
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from cell_ball_convergence import BAR, OUT, REF_SOLVER, SPIN_FLOOR_RADPS, cases, paddle_pose, run  # noqa: E402

from ttjax.cell.ball_gated import GatedMjxBall  # noqa: E402
from ttjax.cell.ball_mjx import MjxBallParams  # noqa: E402


def run_gated(params: MjxBallParams, cs, step_s: float, n_steps: int) -> dict:
    ball = GatedMjxBall(params)
    times = np.arange(n_steps + 1) * step_s
    poses = [[paddle_pose(c["paddle"], t) for t in times] for c in cs]
    pp = jnp.asarray(np.array([[p for p, _ in row] for row in poses]), jnp.float32)
    pr = jnp.asarray(np.array([[r for _, r in row] for row in poses]), jnp.float32)
    f = lambda k: jnp.asarray(np.array([c[k] for c in cs]), jnp.float32)  # noqa: E731

    def one(pos, vel, spin, pp, pr):
        st, ev, _ = ball.advance(ball.init(pos, vel, spin), pp, pr, step_s)
        return GatedMjxBall.ball(st), st.n_pass_throughs, ev

    fn = jax.jit(jax.vmap(one))
    t0 = time.time()
    jax.block_until_ready(fn(f("pos"), f("vel"), f("spin"), pp, pr))
    t1 = time.time()
    (pos, vel, spin), npt, ev = jax.block_until_ready(fn(f("pos"), f("vel"), f("spin"), pp, pr))
    t2 = time.time()
    return dict(vel=np.asarray(vel), spin=np.asarray(spin), n_pass=np.asarray(npt),
                ev={k: np.asarray(v) for k, v in ev.items()}, compile_s=t1 - t0, run_s=t2 - t1)


def errors(v, w, vr, wr, w_in):
    ve = np.linalg.norm(v - vr, axis=1) / np.linalg.norm(vr, axis=1)
    we = np.linalg.norm(w - wr, axis=1) / np.maximum(np.maximum(np.linalg.norm(wr, axis=1), w_in), SPIN_FLOOR_RADPS)
    return ve, we


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt-us", type=float, default=12.5)
    ap.add_argument("--robot-step-ms", type=float, default=1.0)
    ap.add_argument("--window-ms", type=float, default=6.0)
    ap.add_argument("--contact-ms", type=float, default=1.0)
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--set", action="append", default=[], help="MjxBallParams field=value, e.g. gate_margin_m=0.0005")
    ap.add_argument("--set-gated", action="append", default=[],
                    help="MjxBallParams field=value for the gated run only (the dt and dt/4 references keep --set's), "
                         "e.g. solver_iterations=1: a cheaper solve judged against the converged reference")
    a = ap.parse_args(argv)
    base = MjxBallParams().replace(dt_s=a.dt_us * 1e-6)
    over = {k: type(getattr(base, k))(float(v)) for k, v in (x.split("=") for x in a.set)}
    base = base.replace(**over)
    over_g = {k: type(getattr(base, k))(float(v)) for k, v in (x.split("=") for x in a.set_gated)}
    step_s, n_steps = a.robot_step_ms * 1e-3, int(round(a.window_ms / a.robot_step_ms))
    cs = cases(a.contact_ms * 1e-3, base.ball_radius_m, base.paddle_half_thickness_m)
    # The references step MuJoCo's solver as mjx.step does (its while loop, 4 iterations up to its
    # tolerance: converged); the gated ball runs the defaults (2 unrolled iterations) unless set.
    conv = base.replace(**{k: v for k, v in REF_SOLVER.items() if k not in over})
    ref = run(conv.replace(dt_s=base.dt_s / 4), cs, step_s, n_steps)
    fine = run(conv, cs, step_s, n_steps)
    gated = run_gated(base.replace(**over_g), cs, step_s, n_steps)
    kinds = np.array([c["kind"] for c in cs])
    w_in = np.linalg.norm(np.array([c["spin"] for c in cs]), axis=1)
    vr, wr = ref["vel"][:, -1], ref["spin"][:, -1]
    res = {}
    for name, v, w in (("fine_vs_ref", fine["vel"][:, -1], fine["spin"][:, -1]),
                       ("gated_vs_ref", gated["vel"], gated["spin"]),
                       ("gated_vs_fine", gated["vel"], gated["spin"])):
        rv, rw = (fine["vel"][:, -1], fine["spin"][:, -1]) if name == "gated_vs_fine" else (vr, wr)
        ve, we = errors(v, w, rv, rw, w_in)
        res[name] = {f"{k}_{q}_rel_err_max": float(e[kinds == k].max()) for k in ("table", "paddle")
                     for q, e in (("vel", ve), ("spin", we))}
        res[name]["per_case_vel_rel_err"] = ve.tolist()
        res[name]["per_case_spin_rel_err"] = we.tolist()
    ev_f, ev_g = fine["ev_struct"], gated["ev"]
    same_events = {
        "table_bounces": bool(np.array_equal(ev_f.n_table_bounces.sum(1), ev_g["n_table_bounces"])),
        "paddle_hits": bool(np.array_equal(ev_f.paddle_hit.any(1), ev_g["paddle_hit"])),
        "net_hits": bool(np.array_equal(ev_f.net_hit.any(1), ev_g["net_hit"]))}
    out = dict(what="cell ball: contact-gated stepping (ttjax.cell.ball_gated) vs MjxBall.step at dt and dt/4",
               device=f"CPU ({platform.processor() or platform.machine()}, shared 2-core VM)",
               date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
               command="JAX_PLATFORMS=cpu .venv/bin/python experiments/bench/cell_ball_gated.py "
                       + " ".join(sys.argv[1:] if argv is None else argv),
               dt_us=a.dt_us, params_overrides=over, gated_overrides=over_g, reference_solver=REF_SOLVER, robot_step_ms=a.robot_step_ms, window_ms=a.window_ms, bar=BAR, cases=[c["label"] for c in cs],
               errors=res, same_event_counts=same_events,
               pass_throughs={"fine": int(ev_f.n_pass_throughs.sum()), "gated": int(gated["n_pass"].sum())},
               unresolved=int(ev_g["unresolved"].sum()),
               run_s={"ref": ref["run_s"], "fine": fine["run_s"], "gated": gated["run_s"]},
               compile_s={"ref": ref["compile_s"], "fine": fine["compile_s"], "gated": gated["compile_s"]})
    print(f"{'':14} {'table v':>8} {'table w':>8} {'paddle v':>8} {'paddle w':>8}")
    for name, r in res.items():
        print(f"{name:14} {r['table_vel_rel_err_max']:8.2%} {r['table_spin_rel_err_max']:8.2%} "
              f"{r['paddle_vel_rel_err_max']:8.2%} {r['paddle_spin_rel_err_max']:8.2%}")
    print(f"same event counts: {same_events}; pass-throughs {out['pass_throughs']}; unresolved {out['unresolved']}")
    print(f"run s (72 impacts, CPU): ref {ref['run_s']:.2f}, fine {fine['run_s']:.2f}, gated {gated['run_s']:.2f}")
    d = Path(a.out)
    d.mkdir(parents=True, exist_ok=True)
    (d / "gated.json").write_text(json.dumps(out, indent=1))
    _plot(res, kinds, d / "gated.png")
    print(f"wrote {d / 'gated.json'} and gated.png")
    return 0


def _plot(res, kinds, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for j, key in enumerate(("per_case_vel_rel_err", "per_case_spin_rel_err")):
        for name, mk in (("fine_vs_ref", "o"), ("gated_vs_ref", "x")):
            e = np.asarray(res[name][key])
            ax[j].semilogy(np.arange(len(e)), np.maximum(e, 1e-6), mk, label=name.replace("_", " "), alpha=0.8)
        ax[j].axhline(BAR, color="k", ls="--", lw=0.8, label="1 % bar")
        ax[j].axvline((kinds == "table").sum() - 0.5, color="grey", lw=0.6)
        ax[j].set_xlabel("impact (0-35 table, 36-71 paddle)")
        ax[j].set_ylabel("relative error vs dt/4")
        ax[j].set_title("exit velocity" if j == 0 else "exit spin")
        ax[j].legend(fontsize=8)
        ax[j].grid(True, alpha=0.3)
    fig.suptitle("cell ball: contact-gated stepping vs stepping at dt throughout (CPU)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
