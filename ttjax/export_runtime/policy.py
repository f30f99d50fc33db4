"""Numpy reference of an exported policy: observation normalization, then the CNN or MLP.

The same arithmetic as `ttjax.policies` (and the ONNX graph), written with numpy only so the
robot runtime can run it, or check its own port against it, without jax.
"""

from __future__ import annotations

import numpy as np


def _dilated_conv(w, b, x, dilation):
    # Kernel 2, valid padding, along the time axis: out[t] = x[t] W0 + x[t + d] W1 + b.
    return x[..., :-dilation, :] @ w[0] + x[..., dilation:, :] @ w[1] + b


def _sigmoid(x):
    return 0.5 * (np.tanh(0.5 * x) + 1.0)


class ReferencePolicy:
    """obs (..., frames, channels) raw observations -> joint velocity commands (..., n_joints).

    `arrays` holds the normalization (`norm/mean`, `norm/std`, `norm/clip`), the action scale
    (`action/scale`) and the layer weights under their `ttjax.policies` names joined by '/'.
    """

    def __init__(self, kind: str, arrays: dict, dilations=(1, 2, 4)):
        if kind not in ("cnn", "mlp"):
            raise ValueError(f"unknown policy kind {kind!r}")
        self.kind = kind
        self.arrays = {k: np.asarray(v, np.float32) for k, v in arrays.items()}
        self.dilations = tuple(int(d) for d in dilations)
        self.mean = self.arrays["norm/mean"]
        self.std = self.arrays["norm/std"]
        self.clip = float(self.arrays["norm/clip"])
        self.scale = self.arrays["action/scale"]

    @classmethod
    def from_npz(cls, path, kind: str, dilations=(1, 2, 4)) -> "ReferencePolicy":
        with np.load(path) as data:
            return cls(kind, {k: data[k] for k in data.files}, dilations)

    def normalize(self, obs):
        return np.clip((np.asarray(obs, np.float32) - self.mean) / self.std, -self.clip, self.clip)

    def __call__(self, obs):
        x = self.normalize(obs)
        a = self.arrays
        if self.kind == "cnn":
            for i, dil in enumerate(self.dilations, start=1):
                h = np.tanh(_dilated_conv(a[f"conv{i}/tanh/w"], a[f"conv{i}/tanh/b"], x, dil))
                if f"conv{i}/gate/w" in a:
                    h = h * _sigmoid(_dilated_conv(a[f"conv{i}/gate/w"], a[f"conv{i}/gate/b"], x, dil))
                x = h
            out = x[..., -1, :]
        else:
            x = x.reshape(*x.shape[:-2], -1)
            i = 1
            while f"dense{i}/w" in a:
                x = np.tanh(x @ a[f"dense{i}/w"] + a[f"dense{i}/b"])
                i += 1
            out = x
        return (out * self.scale).astype(np.float32)
