"""One-step inference time of an exported policy on one CPU core: onnxruntime and the numpy reference.

Exports the seed 000 Table 2 CNN (random init, or CKPT's trained weights with --ckpt) and times
a single 8x11 observation per call (the 75 Hz runtime's case; budget 13.3 ms, bar 0.2 ms).
`python experiments/bench/export_inference.py --json` prints the numbers; `--record` appends a
line to experiments/bench/RESULTS.md naming the CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", help="checkpoint to export (default: a random-init CNN)")
    ap.add_argument("--repeats", type=int, default=5000)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--record", action="store_true", help="append a line to experiments/bench/RESULTS.md")
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np

    from ttjax import export, policies
    from ttjax.robot.limits import default_limits

    # Pin this process to one core so the numpy reference is measured as onnxruntime is.
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "export"
        if args.ckpt:
            export.export_checkpoint(args.ckpt, out)
        else:
            limits = default_limits()
            pol = policies.make(policies.PolicyConfig(), (8, 11), 8)
            params = pol.init(jax.random.PRNGKey(0))
            export.write_export(
                out, kind="cnn", params=params, norm_mean=np.zeros(11), norm_std=np.ones(11), obs_clip=5.0,
                action_scale=np.asarray(limits.qd_max), obs_shape=(8, 11), dilations=policies.CNN_DILATIONS,
                observation={"channels": [], "frame_rate_hz": 75.0},
                action={"joints": [], "units": [], "meaning": "bench"}, rates_hz={"policy": 75.0},
                limits=export.limits_section(limits), safety=export.safety_section(limits, 1 / 75),
                latency_ms={}, source={"bench": "random init"})
        obs = np.random.default_rng(0).normal(size=(8, 11)).astype(np.float32)
        timing = export.time_one_step(out, obs, repeats=args.repeats)
    result = {"cpu": cpu_name(), "cores_used": 1, "policy": "cnn 976 params" if not args.ckpt else args.ckpt,
              **timing}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for k in ("onnxruntime", "numpy_reference"):
            print(f"{k}: median {timing[k]['median_ms']:.4f} ms, p99 {timing[k]['p99_ms']:.4f} ms")
    if args.record:
        line = (f"- export one-step inference (8x11 obs, CNN 976 params, 1 core, {result['cpu']}): "
                f"onnxruntime median {timing['onnxruntime']['median_ms']:.4f} ms (p99 "
                f"{timing['onnxruntime']['p99_ms']:.4f}), numpy reference median "
                f"{timing['numpy_reference']['median_ms']:.4f} ms (p99 {timing['numpy_reference']['p99_ms']:.4f}); "
                f"bar 0.2 ms — `python experiments/bench/export_inference.py --json`\n")
        path = Path(__file__).resolve().parent / "RESULTS.md"
        with open(path, "a") as fh:
            fh.write(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
