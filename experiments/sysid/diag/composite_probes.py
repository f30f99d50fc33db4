"""Composite probes: several hidden effects at once in simulated throws, written as CSV for
`ttjax sysid` (its defaults: 32 of the 40 throws searched, 4 folds, `--fit-step-ms auto`).

    python experiments/sysid/diag/composite_probes.py runs/probes offset_composite grip_wind
    ttjax sysid runs/probes/grip_wind.csv --out runs/probes/grip_wind

40 throws, 125 Hz, 0.8 s, 1.5 mm noise, 2 % false detections, 5 % missing frames (synth.Rig).
Results in NOTES.md (sessions of 2026-12-19 and -20).
"""

import dataclasses
import sys
from pathlib import Path

import numpy as np

from ttjax import ball
from ttjax.sysid import synth

KINDS = ("offset_composite", "offset_control", "grip_wind", "spindrag_tilt", "restitution_speed_height",
         "clock_tilt_spin", "friction_height_60hz", "axis_scales", "axis_skew")


def make(kind: str):
    model, params = ball.isr_model()
    _, gao = ball.gao_model()
    model = model.replace(integrator="rk4", dt_s=0.002)
    spin, seed = 0.0, 13
    rig = synth.Rig(duration_s=0.8, noise_m=0.0015)
    extra = dict(params.extra)
    if kind in ("offset_composite", "offset_control"):
        # friction 0.3, +-120 rad/s spins, a 0.4 m/s wind along the table; the normal force 2 mm
        # ahead of the centre (none in the control)
        model = model.replace(flight_terms=model.flight_terms + ("magnus",), table_impact="coulomb")
        params = params.replace(magnus_km=gao.magnus_km, table_friction=np.float32(0.3),
                                wind_mps=np.asarray([0.0, 0.4, 0.0], np.float32))
        extra[ball.TABLE_NORMAL_OFFSET] = np.float32(0.002 if kind == "offset_composite" else 0.0)
        spin, seed = 120.0, 11
    elif kind == "grip_wind":
        # the table's grip (e_t 0.25) under friction 0.6, +-80 rad/s spins, a 0.3 m/s cross wind
        model = model.replace(flight_terms=model.flight_terms + ("magnus",), table_impact="coulomb")
        extra[ball.TABLE_GRIP] = np.float32(0.25)
        params = params.replace(magnus_km=gao.magnus_km, table_friction=np.float32(0.6),
                                wind_mps=np.asarray([0.3, 0.0, 0.0], np.float32))
        spin = 80.0
    elif kind == "spindrag_tilt":
        # drag rising with the spin ratio (K_S 0.1 1/m), +-150 rad/s spins; the frame tilted 0.02 rad about y
        model = model.replace(flight_terms=model.flight_terms + ("magnus", "spin_drag"))
        extra["drag_spin_kd_per_m"] = np.float32(0.1)
        params = params.replace(magnus_km=gao.magnus_km, drag_kd_per_m=params.drag_kd_per_m - np.float32(0.045))
        spin = 150.0
    elif kind == "restitution_speed_height":
        # restitution falling with the approach speed (0.08 s/m), drag x 1.2, the table plane 2 cm off
        extra[ball.TABLE_RESTITUTION_SLOPE] = np.float32(0.08)
        params = params.replace(drag_kd_per_m=params.drag_kd_per_m * np.float32(1.2))
        rig = synth.Rig(duration_s=0.8, noise_m=0.0015, sensor_height_m=0.02)
    elif kind == "clock_tilt_spin":
        # timestamps 3 % fast, the frame tilted 0.02 rad about x, +-100 rad/s spins with Magnus
        model = model.replace(flight_terms=model.flight_terms + ("magnus",))
        params = params.replace(magnus_km=gao.magnus_km)
        spin = 100.0
    elif kind == "friction_height_60hz":
        # friction 0.4 with +-100 rad/s spins, the table plane 1.5 cm off, a 60 Hz camera with 2.5 mm noise
        model = model.replace(flight_terms=model.flight_terms + ("magnus",), table_impact="coulomb")
        params = params.replace(magnus_km=gao.magnus_km, table_friction=np.float32(0.4))
        spin = 100.0
        rig = synth.Rig(rate_hz=60.0, duration_s=0.8, noise_m=0.0025, substeps=8, sensor_height_m=0.015)
    elif kind in ("axis_scales", "axis_skew"):
        # a stereo calibration error and nothing else: axes read at 1.00, 1.03, 0.98, or z read as
        # z + 0.02 y (the cameras' frames sheared)
        seed = 5
    else:
        raise SystemExit(f"composite_probes.py: unknown kind {kind!r} (one of {', '.join(KINDS)})")
    traj = synth.record(model, params.replace(extra=extra), synth.throws(40, seed, spin), rig, seed)
    if kind == "spindrag_tilt":
        c, s = np.cos(0.02), np.sin(0.02)
        traj = traj.transformed(np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]), np.zeros(3))
    elif kind == "clock_tilt_spin":
        c, s = np.cos(0.02), np.sin(0.02)
        traj = traj.transformed(np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]), np.zeros(3))
        traj = dataclasses.replace(traj, t_s=traj.t_s / 1.03)          # true time = t (1 + 0.03)
    elif kind == "axis_scales":
        traj = traj.transformed(np.diag([1.00, 1.03, 0.98]), np.zeros(3))
    elif kind == "axis_skew":
        traj = traj.transformed(np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.02, 1.0]]), np.zeros(3))
    return traj


if __name__ == "__main__":
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    for kind in sys.argv[2:] or KINDS:
        synth.write_csv(make(kind), out / f"{kind}.csv")
        print(out / f"{kind}.csv")
