"""The export manifest: its schema, its content hashes, and the loader that refuses a bad one.

A manifest names every file of the export with its SHA-256 and carries the SHA-256 of its own
canonical JSON, so an edited manifest, a swapped file or a schema from another version is
refused before anything runs.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

SCHEMA = "ttjax.export/1"
MANIFEST_NAME = "manifest.json"

# Required keys and their JSON types; nested dicts are checked recursively.
_NUM = (int, float)
SCHEMA_KEYS = {
    "schema": str,
    "manifest_sha256": str,
    "created_utc": str,
    "versions": {"ttjax": str, "jax": str, "numpy": str, "onnx_opset": int},
    "policy": {"kind": str, "onnx": str, "reference_params": str, "input_name": str,
               "output_name": str, "n_params": int, "dilations": list},
    "observation": {"frames": int, "channels": list, "frame_rate_hz": _NUM,
                    "normalization": {"mean": list, "std": list, "clip": _NUM}},
    "action": {"joints": list, "units": list, "scale": list, "meaning": str},
    "rates_hz": {"policy": _NUM},
    "limits": {"joints": list, "q_min": list, "q_max": list, "qd_max": list, "qdd_max": list,
               "units": dict},
    "safety": {"dt_s": _NUM, "table_scale_iters": int, "table_scale_aim_m": _NUM},
    "latency_ms": dict,
    "files": dict,
}


class ManifestError(ValueError):
    """The export folder cannot be trusted: wrong schema, missing field, or a hash mismatch."""


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def canonical_sha256(manifest: dict) -> str:
    """SHA-256 of the manifest's canonical JSON without its own `manifest_sha256` field."""
    body = {k: v for k, v in manifest.items() if k != "manifest_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _check_keys(obj, spec, where):
    for key, tp in spec.items():
        path = f"{where}.{key}" if where else key
        if not isinstance(obj, dict) or key not in obj:
            raise ManifestError(f"{MANIFEST_NAME}: missing field '{path}'")
        value = obj[key]
        if isinstance(tp, dict):
            _check_keys(value, tp, path)
        elif not isinstance(value, tp) or isinstance(value, bool) and tp is not bool:
            raise ManifestError(f"{MANIFEST_NAME}: field '{path}' has the wrong type "
                                f"({type(value).__name__})")


def load_manifest(folder) -> dict:
    """Read and verify `folder/manifest.json`: schema, own hash, and the hash of every file."""
    folder = Path(folder)
    path = folder / MANIFEST_NAME
    if not path.is_file():
        raise ManifestError(f"{path}: no manifest")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ManifestError(f"{path}:{err.lineno}: not valid JSON ({err.msg})") from None
    if not isinstance(manifest, dict):
        raise ManifestError(f"{path}: top level must be an object")
    if manifest.get("schema") != SCHEMA:
        raise ManifestError(f"{path}: field 'schema' is {manifest.get('schema')!r}, this loader "
                            f"reads {SCHEMA!r}")
    _check_keys(manifest, SCHEMA_KEYS, "")
    if canonical_sha256(manifest) != manifest["manifest_sha256"]:
        raise ManifestError(f"{path}: field 'manifest_sha256' does not match the manifest's "
                            "content (edited after export)")
    for name in (manifest["policy"]["onnx"], manifest["policy"]["reference_params"]):
        if name not in manifest["files"]:
            raise ManifestError(f"{path}: field 'files' has no hash for {name!r}")
    for name, digest in manifest["files"].items():
        fpath = folder / name
        if Path(name).is_absolute() or ".." in Path(name).parts:
            raise ManifestError(f"{path}: field 'files' names {name!r} outside the export folder")
        if not fpath.is_file():
            raise ManifestError(f"{path}: file {name!r} listed in 'files' is missing")
        if sha256_file(fpath) != digest:
            raise ManifestError(f"{path}: file {name!r} does not match its SHA-256 in 'files'")
    return manifest


class Export:
    """A verified export: its manifest, the numpy reference policy and safety limits."""

    def __init__(self, folder, manifest):
        from .policy import ReferencePolicy
        from .safety import limits_from_manifest

        self.folder = Path(folder)
        self.manifest = manifest
        p = manifest["policy"]
        self.policy = ReferencePolicy.from_npz(self.folder / p["reference_params"], p["kind"],
                                               p["dilations"])
        self.limits = limits_from_manifest(manifest["limits"], manifest["safety"])
        self.dt_s = float(manifest["safety"]["dt_s"])
        self.onnx_path = self.folder / p["onnx"]

    def safe_command(self, q, qd_prev_cmd, qd_cmd):
        from .safety import safety_layer

        return safety_layer(self.limits, q, qd_prev_cmd, qd_cmd, self.dt_s)


def load(folder) -> Export:
    """Verify `folder` (see `load_manifest`) and return its reference policy and safety layer."""
    return Export(folder, load_manifest(folder))
