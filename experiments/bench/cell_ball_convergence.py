"""Ball step by convergence for the cell's MuJoCo ball (ttjax/cell/ball_mjx.py; issue 33's bar).

A grid of impacts is run at each ball substep dt and at dt/4, through `MjxBall.step` exactly as the
cell calls it (robot steps of `--robot-step-ms`, the paddle interpolated between their poses):
- table: speeds x incidence angles (from the table plane) x spins (none, top, back, side), the
  paddle parked far away;
- paddle: relative speeds up to 25 m/s (ball toward the robot at 40 %, blade toward it at 60 %) x
  face tilts x ball spin (none, top) x swing (none, an angular velocity about world z with an
  off-centre hit).
For each case the ball's velocity and world-frame spin are taken `--window-ms` after the start
(the impact is over by then) and compared with the dt/4 run:
  vel error = |v - v_ref| / |v_ref|,   spin error = |w - w_ref| / max(|w_ref|, |w_in|, SPIN_FLOOR_RADPS)
(the impact's spin scale: a backspin ball whose spin friction nearly cancels leaves with a few rad/s,
and 1 % of that is far below anything its flight shows; the absolute spin errors are reported too).
Each run also counts pass-throughs (`BallEvents.n_pass_throughs`) and the contact events, and the
reference run reports the impacts' normal restitution (relative normal speed out / in, from the
1 ms samples around the contact; gravity and drag move it by < 0.5 %).

Writes experiments/results/cell_ball/convergence.json and convergence.png; prints a table.
CPU:  JAX_PLATFORMS=cpu .venv/bin/python experiments/bench/cell_ball_convergence.py
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.cell.ball_mjx import MjxBall, MjxBallParams

OUT = Path(__file__).resolve().parents[1] / "results" / "cell_ball"
SPIN_FLOOR_RADPS = 10.0
BAR = 0.01


def _rx(deg):
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def _rz(rad):
    c, s = math.cos(rad), math.sin(rad)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# Paddle frame with the face normal rot[:, 2] toward the opponent (+y): local z -> world +y.
FACE_OPP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


def cases(t_contact_s: float, radius_m: float, half_thick_m: float):
    """Every case: initial ball state and the paddle's (pos0, rot0, vel, world ang vel)."""
    out = []
    spins = {"none": (0, 0, 0), "top": (150, 0, 0), "back": (-150, 0, 0), "side": (0, 0, 150)}
    far = (np.array([0.0, -3.0, 0.5]), np.eye(3), np.zeros(3), np.zeros(3))
    for speed in (2.0, 6.0, 12.0):
        for ang in (90.0, 45.0, 20.0):
            for sname, w in spins.items():
                a = math.radians(ang)
                vel = speed * np.array([0.0, -math.cos(a), -math.sin(a)])
                hit = np.array([0.2, -0.6, radius_m])
                pos = hit - vel * t_contact_s
                pos[2] += 0.5 * 9.81 * t_contact_s ** 2
                out.append(dict(kind="table", label=f"table {speed:g} m/s {ang:g} deg spin {sname}",
                                pos=pos, vel=vel, spin=np.array(w, float), paddle=far, speed=speed))
    for rel in (5.0, 15.0, 25.0):
        for tilt in (0.0, 30.0, 60.0):
            for sname in ("none", "top"):
                for swing in (0.0, 30.0):
                    rot0 = _rx(tilt) @ FACE_OPP
                    n = rot0[:, 2]
                    vb, vp = np.array([0, -0.4 * rel, 0]), np.array([0, 0.6 * rel, 0])
                    c0 = np.array([0.0, -1.2, 0.3])
                    w_world = np.array([0, 0, swing])
                    off = rot0[:, 0] * (0.03 if swing else 0.0)      # off-centre along the blade's x
                    # Paddle pose at contact (rotation about world z through the blade centre).
                    rot_c = _rz(swing * t_contact_s) @ rot0
                    xc = c0 + vp * t_contact_s + _rz(swing * t_contact_s) @ off \
                        + rot_c[:, 2] * (radius_m + half_thick_m + 1e-4)
                    pos = xc - vb * t_contact_s
                    pos[2] += 0.5 * 9.81 * t_contact_s ** 2
                    out.append(dict(kind="paddle", label=f"paddle {rel:g} m/s tilt {tilt:g} spin {sname} swing {swing:g}",
                                    pos=pos, vel=vb, spin=np.array(spins[sname], float),
                                    paddle=(c0, rot0, vp, w_world), speed=rel, normal=n))
    return out


def paddle_pose(paddle, t):
    c0, rot0, vp, w = paddle
    return c0 + vp * t, _rz(w[2] * t) @ rot0


# The dt is chosen under MuJoCo's solver converged: mjx.step's own loop of 4 Newton iterations (to its
# tolerance) and 8 line-search iterations, as MjxBallParams' defaults were when this was measured;
# cell_ball_gated.py judges cheaper solves against the same.
REF_SOLVER = {"solver_unrolled": False, "solver_iterations": 4, "ls_iterations": 8}


def run(params: MjxBallParams, cs, step_s: float, n_steps: int):
    ball = MjxBall(params)
    times = np.arange(n_steps + 1) * step_s
    poses = [[paddle_pose(c["paddle"], t) for t in times] for c in cs]
    pp = jnp.asarray(np.array([[p for p, _ in row] for row in poses]), jnp.float32)   # (N, T+1, 3)
    pr = jnp.asarray(np.array([[r for _, r in row] for row in poses]), jnp.float32)   # (N, T+1, 3, 3)
    f = lambda k: jnp.asarray(np.array([c[k] for c in cs]), jnp.float32)  # noqa: E731

    def one(pos, vel, spin, pp, pr):
        st = ball.init(pos, vel, spin, pp[0], pr[0])

        def body(st, k):
            st, ev = ball.step(st, pp[k], pr[k], pp[k + 1], pr[k + 1], step_s)
            return st, (MjxBall.ball(st), st.in_contact, ev)
        return jax.lax.scan(body, st, jnp.arange(n_steps))

    fn = jax.jit(jax.vmap(one))
    t0 = time.time()
    st, (traj, on, ev) = fn(f("pos"), f("vel"), f("spin"), pp, pr)
    jax.block_until_ready(traj)
    t1 = time.time()
    st, (traj, on, ev) = fn(f("pos"), f("vel"), f("spin"), pp, pr)
    jax.block_until_ready(traj)
    t2 = time.time()
    to_np = lambda x: np.asarray(x)  # noqa: E731
    return dict(pos=to_np(traj[0]), vel=to_np(traj[1]), spin=to_np(traj[2]), on=to_np(on),
                ev_struct=jax.tree_util.tree_map(to_np, ev),
                compile_s=t1 - t0, run_s=t2 - t1, substeps=int(math.ceil(step_s / params.dt_s - 1e-9)) * n_steps)


def restitution(cs, r, step_s):
    """Normal restitution of each case's first contact from the step samples around it."""
    out = []
    for i, c in enumerate(cs):
        k = 0 if c["kind"] == "table" else 1
        on = r["on"][i, :, k]
        if not on.any():
            out.append(float("nan"))
            continue
        first = int(np.argmax(on))
        last = first + int(np.argmax(~on[first:])) if (~on[first:]).any() else len(on) - 1
        v_in = r["vel"][i, first - 1] if first > 0 else c["vel"]
        v_out = r["vel"][i, last]
        if c["kind"] == "table":
            n, s_in, s_out = np.array([0, 0, 1.0]), v_in, v_out
        else:
            t_in, t_out = first * step_s, (last + 1) * step_s
            n = paddle_pose(c["paddle"], (first + 1) * step_s)[1][:, 2]
            vp = c["paddle"][2]
            s_in, s_out = v_in - vp, v_out - vp    # swing: the surface point's own velocity left out (small at 3 cm)
            del t_in, t_out
        out.append(float(-(s_out @ n) / (s_in @ n)))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dts-us", default="50,25,12.5,6.25,3.125,1.5625", help="ball substeps to test (us); each is compared with dt/4 when that is in the list")
    ap.add_argument("--robot-step-ms", type=float, default=1.0)
    ap.add_argument("--window-ms", type=float, default=6.0)
    ap.add_argument("--contact-ms", type=float, default=1.0, help="time from the start to the first contact")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--set", action="append", default=[], help="MjxBallParams field=value (a float), e.g. table_dampratio=0.04")
    a = ap.parse_args(argv)
    base = MjxBallParams().replace(**REF_SOLVER)
    over = {}
    for s in a.set:
        k, v = s.split("=")
        over[k] = type(getattr(base, k))(float(v)) if not isinstance(getattr(base, k), tuple) else tuple(float(x) for x in v.split(","))
    base = base.replace(**over)
    step_s, n_steps = a.robot_step_ms * 1e-3, int(round(a.window_ms / a.robot_step_ms))
    cs = cases(a.contact_ms * 1e-3, base.ball_radius_m, base.paddle_half_thickness_m)
    dts = [float(x) * 1e-6 for x in a.dts_us.split(",")]
    runs = {}
    for dt in dts:
        r = run(base.replace(dt_s=dt), cs, step_s, n_steps)
        runs[dt] = r
        ev = r["ev_struct"]
        print(f"dt {dt * 1e6:7.2f} us: {r['substeps']} substeps, compile {r['compile_s']:.1f} s, run {r['run_s']:.2f} s, "
              f"pass-throughs {int(ev.n_pass_throughs.sum())}", flush=True)
    kinds = np.array([c["kind"] for c in cs])
    rows = []
    for dt in dts:
        ref = next((d for d in dts if abs(d - dt / 4) < 1e-12), None)
        r = runs[dt]
        ev = r["ev_struct"]
        row = dict(dt_us=dt * 1e6, substeps=r["substeps"], run_s=r["run_s"], compile_s=r["compile_s"],
                   pass_throughs=int(ev.n_pass_throughs.sum()),
                   pass_throughs_paddle_25mps=int(ev.n_pass_throughs[np.array([c["kind"] == "paddle" and c["speed"] == 25 for c in cs])].sum()),
                   table_bounces=ev.n_table_bounces.sum(1).tolist(), paddle_hits=ev.paddle_hit.sum(1).tolist(),
                   nonfinite=int(ev.nonfinite.any(1).sum()))
        if ref is not None:
            v, w = r["vel"][:, -1], r["spin"][:, -1]
            vr, wr = runs[ref]["vel"][:, -1], runs[ref]["spin"][:, -1]
            ve = np.linalg.norm(v - vr, axis=1) / np.linalg.norm(vr, axis=1)
            w_in = np.linalg.norm(np.array([c["spin"] for c in cs]), axis=1)
            we = np.linalg.norm(w - wr, axis=1) / np.maximum(np.maximum(np.linalg.norm(wr, axis=1), w_in), SPIN_FLOOR_RADPS)
            wa = np.linalg.norm(w - wr, axis=1)
            row.update(ref_dt_us=ref * 1e6)
            for k in ("table", "paddle"):
                m = kinds == k
                row[f"{k}_vel_rel_err_max"] = float(ve[m].max())
                row[f"{k}_vel_rel_err_worst_case"] = cs[int(np.flatnonzero(m)[np.argmax(ve[m])])]["label"]
                row[f"{k}_spin_rel_err_max"] = float(we[m].max())
                row[f"{k}_spin_abs_err_max_radps"] = float(wa[m].max())
                row[f"{k}_spin_rel_err_worst_case"] = cs[int(np.flatnonzero(m)[np.argmax(we[m])])]["label"]
            row["per_case_vel_rel_err"] = ve.tolist()
            row["per_case_spin_rel_err"] = we.tolist()
        rows.append(row)
    finest = dts[-1]
    e = restitution(cs, runs[finest], step_s)
    fin = runs[finest]
    physics = [dict(label=c["label"], restitution=e[i], vel_in=c["vel"].tolist(), spin_in=c["spin"].tolist(),
                    vel_out=fin["vel"][i, -1].tolist(), spin_out=fin["spin"][i, -1].tolist())
               for i, c in enumerate(cs)]
    converged = [r for r in rows if "ref_dt_us" in r and max(r["table_vel_rel_err_max"], r["paddle_vel_rel_err_max"],
                                                                r["table_spin_rel_err_max"], r["paddle_spin_rel_err_max"]) <= BAR
                 and r["pass_throughs"] == 0]
    chosen = max((r["dt_us"] for r in converged), default=None)

    print(f"\n{'dt us':>7} {'ref':>6} {'table v':>8} {'table w':>8} {'paddle v':>8} {'paddle w':>8} {'|dw| max':>9} {'pass':>5} {'run s':>6}")
    for r in rows:
        if "ref_dt_us" in r:
            print(f"{r['dt_us']:7.2f} {r['ref_dt_us']:6.2f} {r['table_vel_rel_err_max']:8.2%} {r['table_spin_rel_err_max']:8.2%} "
                  f"{r['paddle_vel_rel_err_max']:8.2%} {r['paddle_spin_rel_err_max']:8.2%} "
                  f"{max(r['table_spin_abs_err_max_radps'], r['paddle_spin_abs_err_max_radps']):9.2f} {r['pass_throughs']:5d} {r['run_s']:6.2f}")
        else:
            print(f"{r['dt_us']:7.2f} {'-':>6} {'':>8} {'':>8} {'':>8} {'':>8} {'':>9} {r['pass_throughs']:5d} {r['run_s']:6.2f}")
    tab = [x for x, c in zip(e, cs) if c["kind"] == "table" and "90 deg spin none" in c["label"]]
    pad = [x for x, c in zip(e, cs) if c["kind"] == "paddle" and "tilt 0 spin none swing 0" in c["label"]]
    print(f"\nnormal restitution at {finest * 1e6:g} us: table (2, 6, 12 m/s) {', '.join(f'{x:.3f}' for x in tab)}; "
          f"paddle (5, 15, 25 m/s rel) {', '.join(f'{x:.3f}' for x in pad)}")
    print(f"largest dt within {BAR:.0%} of dt/4 with no pass-through: {chosen} us")

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    res = dict(what="cell ball (ttjax.cell.ball_mjx) exit velocity / spin at dt vs dt/4",
               device=f"CPU ({platform.processor() or platform.machine()}, shared 2-core VM)",
               date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
               command=" ".join(["JAX_PLATFORMS=cpu .venv/bin/python experiments/bench/cell_ball_convergence.py"]
                                + list(sys.argv[1:] if argv is None else argv)),
               robot_step_ms=a.robot_step_ms, window_ms=a.window_ms, spin_floor_radps=SPIN_FLOOR_RADPS, bar=BAR,
               params_overrides=over, cases=[c["label"] for c in cs], rows=rows, chosen_dt_us=chosen,
               physics_at_finest_dt=physics)
    (out / "convergence.json").write_text(json.dumps(res, indent=1))
    _plot(rows, cs, out / "convergence.png")
    print(f"wrote {out / 'convergence.json'} and convergence.png")


def _plot(rows, cs, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rr = [r for r in rows if "ref_dt_us" in r]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    kinds = np.array([c["kind"] for c in cs])
    for k, mk in (("table", "o"), ("paddle", "s")):
        m = kinds == k
        for j, (key, name) in enumerate((("per_case_vel_rel_err", "exit velocity"), ("per_case_spin_rel_err", "exit spin"))):
            x = [r["dt_us"] for r in rr]
            mx = [np.max(np.asarray(r[key])[m]) for r in rr]
            md = [np.median(np.asarray(r[key])[m]) for r in rr]
            ax[j].loglog(x, mx, mk + "-", label=f"{k}: max over {m.sum()} impacts")
            ax[j].loglog(x, md, mk + ":", alpha=0.6, label=f"{k}: median")
            ax[j].set_title(f"{name}: error vs the dt/4 run")
    for j in range(2):
        ax[j].axhline(BAR, color="k", lw=0.8, ls="--", label="1 % bar")
        ax[j].set_xlabel("ball substep dt (us)")
        ax[j].set_ylabel("relative error" + (f" (spin: / max(|w|, |w_in|, {SPIN_FLOOR_RADPS:g} rad/s))" if j else ""))
        ax[j].grid(True, which="both", alpha=0.3)
        ax[j].legend(fontsize=7)
    fig.suptitle("ttjax.cell.ball_mjx: ball substep convergence (CPU)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
