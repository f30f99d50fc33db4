"""Do the fitter's per-row results depend on the XLA CPU setup? Run from the repo root:

    python experiments/sysid/diag/cpu_bits.py

Each setting runs in its own process (XLA reads its flags once): the residuals, Hessians and
gradients of 40 rig_a rows (spins drawn at random, friction and spin free) under the starting model,
compared bit for bit with the first setting's. `pinned`: the flags `ttjax sysid` sets
(ttjax.sysid.use_cpu_cores).
"""

import os
import subprocess
import sys
import tempfile

import numpy as np

SETTINGS = {
    "1 device": "--xla_force_host_platform_device_count=1",
    "2 devices": "--xla_force_host_platform_device_count=2",
    "4 devices": "--xla_force_host_platform_device_count=4",
    "2 devices, AVX2": "--xla_force_host_platform_device_count=2 --xla_cpu_max_isa=AVX2",
    "pinned, 1 device asked": "pin --xla_force_host_platform_device_count=1",
    "pinned, 2 devices": "pin --xla_force_host_platform_device_count=2",
    "pinned, 4 devices": "pin --xla_force_host_platform_device_count=4",
    "pinned, 8 devices": "pin --xla_force_host_platform_device_count=8",
}


def probe(out: str) -> None:
    import jax

    from ttjax.sysid import effects as E
    from ttjax.sysid import io, loop, segment

    traj = io.load_csv("data/rig_a.csv")
    seg = segment.segment(traj)
    traj, seg, _ = segment.split_at_unmodelled(traj, seg)
    p = loop.prepare(traj, seg, loop.LoopConfig())
    f = p.fitter
    rows = np.arange(40)
    data = {k: v[rows] for k, v in p.data.items()}
    local = p.local_init[rows].copy()
    local[:, E.LOCAL_INDEX["spin0_radps"]] = np.random.default_rng(0).normal(0, 50, (40, 3))
    shared = np.broadcast_to(p.shared0, (40, E.N_SHARED)).astype(np.float32)
    fs, fl = E.free_masks(("table_friction", "magnus_spin"))
    basis = f._basis(np.concatenate([np.broadcast_to(fs, (40, len(fs))), np.broadcast_to(fl, (40, len(fl)))], 1))
    h, g, _ = f._linearize(shared, local, data, p.inlier[rows], basis, np.float32(p.seg.noise_floor_m))
    np.savez(out, residuals=f.residuals(shared, local, data), hessian=h, gradient=g,
             devices=len(jax.local_devices()))


def main() -> None:
    tmp = tempfile.mkdtemp()
    results = {}
    for name, flags in SETTINGS.items():
        env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": flags.replace("pin", "").strip(),
               "CPU_BITS_PIN": "1" if flags.startswith("pin") else ""}
        path = os.path.join(tmp, f"{len(results)}.npz")
        subprocess.run([sys.executable, __file__, "--probe", path], env=env, check=True)
        results[name] = np.load(path)
    ref_name = next(iter(results))
    for name, r in results.items():
        parts = []
        for key in ("residuals", "hessian", "gradient"):
            a, b = results[ref_name][key], r[key]
            if np.array_equal(a, b, equal_nan=True):
                parts.append(f"{key} same bits")
            else:
                rel = np.nanmax(np.abs(a - b) / (np.abs(a) + 1e-30))
                parts.append(f"{key} differ (max rel {rel:.1e})")
        print(f"{name:<24} ({int(r['devices'])} devices): " + ", ".join(parts) + f"  [against {ref_name}]")
    by_pin = [n for n in results if n.startswith("pinned")]
    same = all(all(np.array_equal(results[by_pin[0]][k], results[n][k], equal_nan=True)
                   for k in ("residuals", "hessian", "gradient")) for n in by_pin)
    print(f"pinned settings all the same bits: {same}")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--probe"]:
        if os.environ.get("CPU_BITS_PIN"):
            from ttjax.sysid import use_cpu_cores

            use_cpu_cores()
        probe(sys.argv[2])
    else:
        main()
