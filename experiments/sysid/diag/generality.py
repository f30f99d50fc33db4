"""The loop on simulated rigs unlike the tests' (frame rate, duration: net and floor hits): a
hidden effect per run, the search on 16 throws, per-throw errors printed.
  python experiments/sysid/diag/generality.py KIND RATE_HZ DURATION_S NOISE_M
KIND: wind (0.5 m/s along y), spin (Magnus, 150 rad/s), friction (Coulomb table mu 0.25 with
Magnus and 100 rad/s spins). Session 5 results in NOTES.md."""
import sys, time
import numpy as np
from ttjax import ball
from ttjax.sysid import effects as E, loop, segment, synth
kind, rate, dur, noise = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
model, params = ball.isr_model()
model = model.replace(integrator="rk4", dt_s=0.002)
spin = 0.0
if kind == "spin":
    _, gao = ball.gao_model(); model = model.replace(flight_terms=model.flight_terms + ("magnus",))
    params = params.replace(magnus_km=gao.magnus_km); spin = 150.0
elif kind == "wind":
    params = params.replace(wind_mps=np.asarray([0.0, 0.5, 0.0], np.float32))
elif kind == "friction":
    model = model.replace(table_impact="coulomb"); params = params.replace(table_friction=np.float32(0.25)); spin = 100.0
    _, gao = ball.gao_model(); model = model.replace(flight_terms=model.flight_terms + ("magnus",)); params = params.replace(magnus_km=gao.magnus_km)
rig = synth.Rig(rate_hz=rate, duration_s=dur, noise_m=noise, substeps=max(1, int(round(500 / rate))))
traj = synth.record(model, params, synth.throws(16, 21, spin), rig, 21)
seg = segment.segment(traj)
print("noise floor", seg.noise_floor_m, "impacts/traj", np.isfinite(seg.impact_t_s).sum(1).tolist())
cfg = loop.LoopConfig(folds=3, search_trajectories=16, screen_keep=2, max_rounds=3)
problem = loop.prepare(traj, seg, cfg)
t0 = time.perf_counter()
res = loop.search(problem, cfg, log=lambda m: print(f"{time.perf_counter()-t0:6.1f} {m[:160]}"))
print("FINAL", res["final"].effects, res["final"].holdout_rmse / seg.noise_floor_m)
f = res["final"]
per = np.sqrt(f.insample_sse / np.maximum(f.count, 1))
ho = np.sqrt(f.holdout_sse / np.maximum(f.count, 1))
nimp = np.isfinite(seg.impact_t_s).sum(1)
for i in np.argsort(-ho):
    print(f"traj {i}: impacts {nimp[i]} table {seg.impact_is_table[i][:nimp[i]].tolist()} t {np.round(seg.impact_t_s[i][:nimp[i]],3).tolist()} insample {per[i]*1e3:.1f} mm holdout {ho[i]*1e3:.1f} mm")
print("shared", {k: f.shared[v].round(4).tolist() for k, v in E.SHARED_INDEX.items()})
