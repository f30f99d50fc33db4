"""Why a continuous delay fit misreads the cell's hidden command-to-motion delay (issue 34's delay bar), taken
apart on the default cell's robot in plain MuJoCo (a replica of ttjax.cell.robot.CellRobot: the same mjModel
edits, delay line, slew limit and speed clip; checked against the cell's own mjx step log when given):

    python experiments/bench/sysid_robot_cell_delay.py [--steps LOGS/steps.csv] [--json OUT.json]

Readings, per joint, of the delay (the surrogate's semantics: the command taken at t_i acts from t_i + delay):
- `step_*`: the cell's small step (ttjax.sysid_robot.steps: 2 % of the speed limit at home, frictionloss 0)
  fitted with a continuous per-joint second order + delay (scipy least squares on qd, and on q), for the cell
  as it is, without its command slew limit, and without it at a tenth of the robot step;
- `coupled_*`: the same steps read with the coupled linear model of ttjax.sysid_robot.coupled (M(q)^-1 of the
  MJCF at home, the cell's TRUE gains, damping and slew; only the delay scanned), the velocity sample taken
  as it is (servo_dt 0) or as the position step over the last robot step (servo_dt = h);
- `own_windows_*`: the coupled model, true gains, on the single-joint windows (ttjax.sysid_robot.single)
  of the 20 % single-joint step episodes, with and without the cell's dry friction.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares


def cell_model(hidden, dt_s, limits, slew=True, frictionloss=None):
    """The cell's mjModel (ttjax.cell.robot.CellRobot's edits) -> (mj, qd_limit, qdd_limit)."""
    from ttjax import robot

    mj = robot.load_mjmodel()
    mj.opt.timestep = dt_s
    kp, kv, dof = mj.actuator_gainprm[:, 0].copy(), -mj.actuator_biasprm[:, 2].copy(), mj.actuator_trnid[:, 0]
    mj.actuator_gainprm[:, 0] = kp * hidden["kp_scale"]
    mj.actuator_biasprm[:, 1] = -kp * hidden["kp_scale"]
    mj.actuator_biasprm[:, 2] = -kv * hidden["kv_scale"]
    mj.dof_damping[dof] = hidden["damping_frac_kv"] * kv
    mj.dof_frictionloss[dof] = hidden["frictionloss"] if frictionloss is None else frictionloss
    qdl = hidden["qd_limit_frac"] * np.asarray(limits.qd_max)
    qddl = hidden["qdd_limit_frac"] * np.asarray(limits.qdd_max) * (1.0 if slew else 1e6)
    mj.actuator_ctrlrange[:, 0], mj.actuator_ctrlrange[:, 1] = -qdl, qdl
    mj.actuator_ctrllimited[:] = 1
    return mj, qdl, qddl


def cell_run(mj, qdl, qddl, delay_s, dt_s, tick_steps, cmds, q0):
    """CellRobot.step's arithmetic in plain MuJoCo: cmds (T, 8) one per tick -> q, qd (T, 8) at each tick."""
    import mujoco

    d = mujoco.MjData(mj)
    d.qpos[:], d.act[:], d.qvel[:] = q0, q0, 0.0
    steps = np.asarray(delay_s) / dt_s
    line = np.zeros((int(np.ceil(steps.max())) + 3, 8))
    i0 = np.floor(-steps)
    frac = -steps - i0
    old, new, cols = (-i0).astype(int), (-(i0 + 1)).astype(int), np.arange(8)
    target = np.zeros(8)
    q, qd = np.zeros(cmds.shape), np.zeros(cmds.shape)
    for i, c in enumerate(cmds):
        q[i], qd[i] = d.qpos, d.qvel
        for _ in range(tick_steps):
            line = np.concatenate([c[None], line[:-1]])
            u = line[old, cols] * (1 - frac) + line[new, cols] * frac
            target = np.clip(target + np.clip(u - target, -qddl * dt_s, qddl * dt_s), -qdl, qdl)
            d.ctrl[:] = target
            mujoco.mj_step(mj, d)
    return q, qd


def second_order_step(t, amp, tau, wn, dead, which):
    """qd (or q) of qd''/wn^2 + tau qd' + qd = amp step(t - dead), from rest."""
    a = np.maximum(t - dead, 0.0)
    disc = np.sqrt(complex((tau * wn ** 2) ** 2 - 4 * wn ** 2))
    p1, p2 = (-tau * wn ** 2 + disc) / 2, (-tau * wn ** 2 - disc) / 2
    if abs(p1 - p2) < 1e-9 * abs(p1):
        p2 = p1 * (1 + 1e-6)
    if which == "qd":
        y = 1 + (p2 * np.exp(p1 * a) - p1 * np.exp(p2 * a)) / (p1 - p2)
    else:
        y = a + (p2 / p1 * (np.exp(p1 * a) - 1) - p1 / p2 * (np.exp(p2 * a) - 1)) / (p1 - p2)
    return amp * y.real


def fit_second_order(t, y, amp, which):
    """(tau, wn, delay) of the least-squares second order + delay fit, multistart."""
    best = None
    for d0 in np.arange(0.0, 0.04, 0.004):
        for wn0 in (30.0, 60.0, 120.0):
            s = least_squares(lambda x: (second_order_step(t, amp, *x, which) - y) / amp, [0.03, wn0, d0],
                              bounds=([1e-4, 1.0, 0.0], [1.0, 3000.0, 0.08]), xtol=1e-12, ftol=1e-14)
            if best is None or s.cost < best.cost:
                best = s
    return best.x


def main(argv=None) -> int:
    from ttjax import robot
    from ttjax.cell import config as cellcfg
    from ttjax.robot.joint_log import read_joint_log
    from ttjax.sysid_robot import coupled as C
    from ttjax.sysid_robot import model as M
    from ttjax.sysid_robot import record, steps
    from ttjax.sysid_robot import single as SJ
    from ttjax.sysid_robot import windows as W

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=Path, help="the cell's own steps.csv (sysid_robot_logs.py), to check the replica")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    lim, q0 = robot.default_limits(), np.asarray(robot.home_q())
    cfg = cellcfg.load(None, None)
    hid = cellcfg.hidden_values(cfg)
    h, tick = cfg.robot.dt_s, cfg.recorder.joint_log_dt_s
    ts = int(round(tick / h))
    delay = hid["delay_ms"] * 1e-3
    sc = steps.step_commands(lim, tick)
    n_settle = int(round(steps.SETTLE_S / tick))
    out = {"hidden_delay_ms": hid["delay_ms"].tolist(), "robot_dt_s": h, "tick_s": tick, "readings_ms": {}}
    kp0, c0 = C.nominal_gains()

    def true_p(mj):
        kp, c = mj.actuator_gainprm[:, 0], -mj.actuator_biasprm[:, 2] + mj.dof_damping
        return np.stack([np.log(kp / kp0), np.log(c / c0), delay, np.log(hid["qdd_limit_frac"])], 1)

    if args.steps:   # the replica against the cell's own (mjx, float32) step log
        mj, qdl, qddl = cell_model(hid, h, lim)
        cell = read_joint_log(args.steps)
        err = [np.abs(cell_run(mj, qdl, qddl, delay, h, ts, sc[j], q0)[1][:, j] - cell.qd[j, :, j]).max()
               / sc[j, -1, j] for j in range(8)]
        out["replica_vs_cell_max_qd_err_over_step"] = err
        print("replica vs the cell's steps.csv: max |qd error| / step", np.round(err, 4).tolist(), flush=True)
    variants = {"step_cell": (h, ts, True), "step_no_slew": (h, ts, False), "step_no_slew_h_over_10": (h / 10, ts * 10, False)}
    logs = {}
    for name, (dt, n_sub, slew) in variants.items():
        mj, qdl, qddl = cell_model(hid, dt, lim, slew=slew, frictionloss=np.zeros(8))
        for which in ("qd", "q"):
            out["readings_ms"][f"{name}_{which}"] = []
        logs[name] = (mj, qdl, qddl, [cell_run(mj, qdl, qddl, delay, dt, n_sub, sc[j], q0) for j in range(8)])
        for j in range(8):
            qj, qdj = logs[name][3][j]
            t = (np.arange(len(qj) - n_settle - 1) + 1) * tick
            for which, y in (("qd", qdj[n_settle + 1:, j] - qdj[n_settle, j]), ("q", qj[n_settle + 1:, j] - qj[n_settle, j])):
                out["readings_ms"][f"{name}_{which}"].append(float(fit_second_order(t, y, float(sc[j, -1, j]), which)[2] * 1e3))
        print(name, "qd", np.round(out["readings_ms"][f"{name}_qd"], 2).tolist(), "q",
              np.round(out["readings_ms"][f"{name}_q"], 2).tolist(), flush=True)

    offsets = np.arange(-4e-3, 6e-3 + 1e-9, 0.05e-3)

    def scan_delay(p0, win, minv, const, joint_mask, history, servo_dt):
        sse = []
        for o in offsets:
            p = p0.copy()
            p[:, 2] += o
            obj = np.asarray(C._window_sse(jnp.asarray(p, jnp.float32), minv, win, const, dt_s=tick, history=history,
                                           servo_dt_s=servo_dt)[2])
            sse.append((obj * joint_mask).sum(0))
        return (delay + offsets[np.argmin(np.asarray(sse), 0)]) * 1e3

    # The steps through the coupled model (true gains, slew), only the delay scanned.
    n, length = sc.shape[:2]
    minv_home = jnp.asarray(C.inverse_mass_matrices(np.broadcast_to(q0, (n, 8))), jnp.float32)
    for name in ("step_cell", "step_no_slew_h_over_10"):
        mj, qdl, qddl, runs = logs[name]
        qs = np.stack([r[0] for r in runs])[:, n_settle:]
        qds = np.stack([r[1] for r in runs])[:, n_settle:]
        hist = 2
        win = {"q": jnp.asarray(qs, jnp.float32), "qd": jnp.asarray(qds, jnp.float32), "qdd0": jnp.zeros((n, 8), jnp.float32),
               "cmd": jnp.asarray(np.concatenate([np.zeros((n, hist, 8)), sc[:, n_settle:-1]], 1), jnp.float32)}
        const = {"kp": jnp.asarray(kp0, jnp.float32), "c": jnp.asarray(c0, jnp.float32),
                 "amax": jnp.asarray(lim.qdd_max, jnp.float32) * (1.0 if name == "step_cell" else 1e6),
                 "vmax": jnp.asarray(qdl, jnp.float32)}
        for servo_dt in (0.0, h if name == "step_cell" else h / 10):
            key = f"coupled_{name}_servo_dt_{servo_dt * 1e3:.3f}ms"
            out["readings_ms"][key] = scan_delay(true_p(mj), win, minv_home, const, np.eye(8), hist, servo_dt).tolist()
            print(key, np.round(out["readings_ms"][key], 2).tolist(), flush=True)

    # Own windows of the 20 % single-joint step episodes, with and without the dry friction.
    cm = record.commands(lim, q0, 0, 0, 2.4, dt_s=tick, extra_step_fractions=(0.2,))[8:]
    for fl_name, fl in (("no_friction", np.zeros(8)), ("friction", None)):
        mj, qdl, qddl = cell_model(hid, h, lim, frictionloss=fl)
        qq, qqd = zip(*[cell_run(mj, qdl, qddl, delay, h, ts, c, q0) for c in cm])
        w = W.make_windows(record._as_log("<replica>", cm, np.stack(qq), np.stack(qqd), tick), tick)
        own = SJ.own_windows(w, np.asarray(lim.qd_max))
        rows = np.flatnonzero(own.any(1))
        sub = w.subset(rows)
        const = {"kp": jnp.asarray(kp0, jnp.float32), "c": jnp.asarray(c0, jnp.float32),
                 "amax": jnp.asarray(lim.qdd_max, jnp.float32), "vmax": jnp.asarray(qdl, jnp.float32)}
        minv = jnp.asarray(C.inverse_mass_matrices(sub.q[:, 0]), jnp.float32)
        for servo_dt in (0.0, h):
            key = f"coupled_own_windows_20pct_{fl_name}_servo_dt_{servo_dt * 1e3:.3f}ms"
            out["readings_ms"][key] = scan_delay(true_p(mj), M.as_arrays(sub), minv, const, own[rows], w.history,
                                                 servo_dt).tolist()
            print(key, np.round(out["readings_ms"][key], 2).tolist(), flush=True)
    out["relative_error"] = {k: (np.asarray(v) / hid["delay_ms"] - 1).round(4).tolist() for k, v in out["readings_ms"].items()}
    out["device"] = "shared 2-core CPU VM"
    out["wall_s"] = time.perf_counter() - t0
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
