"""`ttjax export RUN --out DIR`: what the robot runtime loads (ONNX policy with its observation
normalization, hashed manifest, numpy reference of the policy and the safety layer)."""

from __future__ import annotations

import json
import sys

HELP = "export a trained rally policy for the robot runtime (ONNX + manifest + numpy reference)"


def add_arguments(p):
    p.add_argument("run", help="rally run folder (ttjax train output: config.json + checkpoints/)")
    p.add_argument("--out", required=True, help="export folder to write (replaced atomically)")
    p.add_argument("--check", type=int, default=10_000,
                   help="observations to check onnxruntime vs numpy reference vs JAX on (0: skip)")
    p.add_argument("--json", action="store_true", help="print the manifest summary and checks as JSON")


def check_out(args) -> None:
    """--out is replaced whole: refuse a folder that is not an earlier export (a run folder, a home)."""
    from pathlib import Path

    from ttjax.errors import InputError

    out = Path(args.out)
    if out.is_dir() and any(out.iterdir()) and not (out / "manifest.json").is_file():
        raise InputError("holds files that are not an export (it would be replaced whole); name a new or "
                         "empty folder", file=str(out), field="--out")


def run(args) -> int:
    import numpy as np

    from ttjax import export

    manifest, jax_apply, mean, std = export._export_run(args.run, args.out)
    report = {"out": args.out, "schema": manifest["schema"], "files": manifest["files"],
              "policy": manifest["policy"]["kind"], "n_params": manifest["policy"]["n_params"]}
    if args.check:
        rng = np.random.default_rng(0)
        shape = (args.check, manifest["observation"]["frames"], len(mean))
        obs = (rng.normal(size=shape) * 2 * std + mean).astype(np.float32)
        agree = export.agreement(args.out, jax_apply, obs)
        report["agreement"] = agree
        report["timing_ms"] = export.time_one_step(args.out, obs[0], repeats=1000)
        if not export.agreement_ok(agree):
            print(json.dumps(report, indent=2))
            print(f"ttjax export: error: exported policy disagrees with JAX by more than {export.AGREEMENT_REL_TOL:g} "
                  f"x the largest action ({agree})", file=sys.stderr)
            return 1
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"wrote {args.out}: {', '.join(manifest['files'])}, manifest.json")
        if "agreement" in report:
            a, t = report["agreement"], report["timing_ms"]
            print(f"check on {a['n']} observations: onnx-jax {a['onnx_vs_jax']:.2e}, numpy-jax {a['numpy_vs_jax']:.2e}; "
                  f"one step on 1 core: onnxruntime {t['onnxruntime']['median_ms']:.4f} ms, "
                  f"numpy {t['numpy_reference']['median_ms']:.4f} ms (median)")
    return 0
