"""The loop's own test of the contact/lift pair the bounce readings point at (session of
2026-12-17): on the MPI throws the tangential speed a no-spin ball loses at its bounce exceeds
Coulomb's rolling cap (0.4 |u| for a shell) by ~16 %, and the post-bounce lift is about half of
k_M w for the spin that momentum conservation gives (grip_lift notes in NOTES.md). F, the final
set of the committed report, is fitted on all throws (as the CLI prepares them: auto frame, cut
at unmodelled impacts) by the loop's own search, then F + table_grip, + magnus_saturation, + both (and + both
+ magnus_strength) warm from it, 4-fold cross-validated and forecast by loop.evaluate and compared
with loop._paired as a search round compares them."""
import csv, os, sys, time
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import DATA, META
from ttjax.sysid import effects as E, frame, io, loop, segment

F = ("table_friction", "restitution_speed", "magnus_spin", "spin_drag")
t0 = time.time()
loop.use_compilation_cache()
traj = io.load_csv(DATA)
seg = segment.segment(traj)
traj, seg, _ = frame.to_world(traj, seg)
traj, seg, _ = segment.split_at_unmodelled(traj, seg)
with open(META) as f:
    rec_of = {m["traj_id"]: m["recording"] for m in csv.DictReader(f)}
rec = np.array([rec_of[t.split("/")[0]] for t in traj.traj_id])   # split flights are "<id>/<k>"
cfg = loop.LoopConfig()
pb = loop.prepare(traj, seg, cfg)
n = traj.n_trajectories
idx = np.arange(n)
# The loop's own path to F (greedy rounds with its spin starts on the search subset, then
# every throw's own quantities under those shared values): a cold fit of F stops at mu = 0.
res = loop.search(pb, cfg, log=print)
assert res["final"].effects == F, res["final"].effects
ev0 = res["final"]
local = ev0.local
print(f"F warm-up {time.time() - t0:.0f} s")
sets = [F, F + ("table_grip",), F + ("magnus_saturation",), F + ("table_grip", "magnus_saturation"),
        F + ("table_grip", "magnus_saturation", "magnus_strength")]
evs = loop.evaluate(pb, sets, idx, cfg, warm=[(ev0.shared, local)] * len(sets))
floor = seg.noise_floor_m
P = lambda ev, name: ev.shared[E.SHARED_INDEX[name]][0]
for s, ev in zip(sets, evs):
    z, gain = loop._paired(evs[0].holdout_sse, ev.holdout_sse, evs[0].count, floor)
    zf, gf = loop._paired(evs[0].forecast_sse, ev.forecast_sse, evs[0].forecast_count, floor)
    per = np.sqrt(ev.insample_sse / ev.count)
    print(f"{'+'.join(s[4:]) or 'F':<44} in {ev.rmse*1e3:.2f} held-out {ev.holdout_rmse*1e3:.2f} forecast "
          f"{ev.forecast_rmse*1e3:.2f} mm | vs F gain {gain:+.3f} z {z:.1f}, forecast {gf:+.3f} z {zf:.1f}, dBIC "
          f"{ev.bic - evs[0].bic:.0f} | mu {P(ev, 'table_friction'):.3f} e0 {P(ev, 'table_restitution'):.3f} "
          f"slope {P(ev, 'table_restitution_slope_s_per_m'):.3f} e_t {P(ev, 'table_tangential_restitution'):.3f} "
          f"c {P(ev, 'magnus_saturation'):.3f} kM {P(ev, 'magnus_km'):.4f} Kd {P(ev, 'drag_kd_per_m'):.3f} "
          f"K_S {P(ev, 'drag_spin_kd_per_m'):.3f}")
    print("    median per-throw RMSE by recording: " + ", ".join(
        f"{g} {np.median(per[rec == g])*1e3:.2f}" for g in np.unique(rec)))
print(f"done {time.time() - t0:.0f} s")
