"""The fitter shards each call's rows over several XLA CPU devices where there are several
(`ttjax sysid` asks for one per core): the fit must be the same as on one device."""

import subprocess
import sys

import pytest

SCRIPT = r"""
import os
os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
os.environ["JAX_PLATFORMS"] = "cpu"
import jax, jax.numpy as jnp, numpy as np
from ttjax.sysid.fit import Fitter
assert len(jax.local_devices()) == 2

def residual(shared, local, data):          # y = a + b t + g t^2, g shared
    t = data["t"]
    return (local[0] + local[1] * t + shared[0] * t ** 2)[:, None] * jnp.ones(3) - data["y"]

rng = np.random.default_rng(0)
n, length = 40, 25                           # 2 calls of 2 x 16 rows, 24 of them padding
t = np.tile(np.linspace(0, 1, length), (n, 1)).astype(np.float32)
y = (rng.normal(size=(n, 1)) + rng.normal(size=(n, 1)) * t - 4.9 * t ** 2)[..., None] + 1e-3 * rng.normal(size=(n, length, 3))
data = {"t": jnp.asarray(t), "y": jnp.asarray(y, jnp.float32)}
out = []
for devs in (jax.local_devices(), jax.local_devices()[:1]):
    f = Fitter(residual, 1, 2)
    f.devices = devs
    res = f.fit(np.zeros(1, np.float32), np.zeros((n, 2), np.float32), data, np.ones(1, bool), np.ones(2, bool),
                np.ones(n), np.ones((n, length)), 1e-3, max_iterations=20)
    out.append((res.shared, res.local, f.residuals(res.shared, res.local, data)))
(s2, l2, r2), (s1, l1, r1) = out
assert abs(float(s2[0, 0]) + 4.9) < 0.01, s2
np.testing.assert_allclose(s2, s1, rtol=1e-5, atol=1e-6)
np.testing.assert_allclose(l2, l1, rtol=1e-5, atol=1e-6)
np.testing.assert_allclose(r2, r1, atol=1e-6)
print("ok")
"""


def test_two_cpu_devices_fit_like_one():
    run = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and run.stdout.strip().endswith("ok"), run.stderr[-3000:]


PIN_SCRIPT = r"""
import os
os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=1"
os.environ["JAX_PLATFORMS"] = "cpu"
from ttjax.sysid import PINNED_CPU_FLAGS, _has_avx2, use_cpu_cores
assert use_cpu_cores() == 2
import jax
assert len(jax.local_devices()) == 2
flags = os.environ["XLA_FLAGS"].split()
assert flags.count("--xla_force_host_platform_device_count=2") == 1, flags
assert all((f in flags) == _has_avx2() for f in PINNED_CPU_FLAGS), flags
print("ok")
"""


def test_the_cli_asks_for_two_devices_at_least_and_pins_the_cpu_code():
    """`ttjax sysid` (use_cpu_cores): a one-device program compiles to other bits than the per-chunk
    program of 2-8 devices, so even a 1-device request gets 2; on x86-64 with AVX2, XLA's CPU code is
    pinned to AVX2 without YNNPACK fusions (an AVX-512 host otherwise computes other bits)."""
    run = subprocess.run([sys.executable, "-c", PIN_SCRIPT], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0 and run.stdout.strip().endswith("ok"), run.stderr[-3000:]


HOST_SCRIPT = r"""
import os, sys
os.environ.pop("NPY_DISABLE_CPU_FEATURES", None)
os.environ["OPENBLAS_CORETYPE"] = sys.argv[1] if len(sys.argv) > 1 else ""
if not os.environ["OPENBLAS_CORETYPE"]:
    del os.environ["OPENBLAS_CORETYPE"]
from ttjax.sysid import PINNED_HOST_ENV, _has_avx2, host_numerics, pin_host_numerics
assert pin_host_numerics() == _has_avx2()
import numpy
print(host_numerics()["pinned"], host_numerics()["blas_core"])
"""


def test_ttjax_sysid_pins_numpy_and_openblas_kernels_before_numpy_loads():
    """numpy's AVX-512 loops and OpenBLAS's per-CPU kernels are chosen when numpy loads: the sysid
    process sets PINNED_HOST_ENV first (a value a user set is kept, and the record says it is not the
    pinned one); a call after numpy is imported is too late and says so."""
    from ttjax.sysid import _has_avx2

    if not _has_avx2():
        pytest.skip("not an x86-64 host with AVX2: nothing is pinned")
    run = subprocess.run([sys.executable, "-c", HOST_SCRIPT], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    pinned, core = run.stdout.split()
    assert core.lower() == "haswell" or core == "None"   # None: numpy without OpenBLAS (then not pinned)
    assert pinned == str(core != "None")
    kept = subprocess.run([sys.executable, "-c", HOST_SCRIPT, "Sandybridge"], capture_output=True, text=True,
                          timeout=120)
    assert kept.returncode == 0, kept.stderr[-2000:]
    if core != "None":
        assert kept.stdout.split() == ["False", "Sandybridge"]
    late = subprocess.run([sys.executable, "-c", "import numpy\nfrom ttjax.sysid import pin_host_numerics\n"
                           "print(pin_host_numerics())"], capture_output=True, text=True, timeout=120)
    assert late.stdout.strip() == "False", late.stderr[-2000:]


def test_isr2_on_a_gpu_host_asks_for_cpu_devices_and_leaves_the_code(monkeypatch):
    """`ttjax isr2` where JAX will start a GPU (gpu_visible): its identification fits get one CPU device
    per core, and XLA_FLAGS, which the GPU backend reads too, gets the device count and nothing else."""
    import os

    from ttjax import sysid

    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1 --xla_dump_to=/nonexistent")
    assert sysid.use_cpu_cores(pin_code=False) == sysid.MIN_DEVICES
    flags = os.environ["XLA_FLAGS"].split()
    assert flags == ["--xla_dump_to=/nonexistent", f"--xla_force_host_platform_device_count={sysid.MIN_DEVICES}"]
    monkeypatch.setattr(os.path, "exists", lambda p: p == "/dev/nvidiactl")
    monkeypatch.setenv("JAX_PLATFORMS", "cpu")
    assert not sysid.gpu_visible()
    monkeypatch.setenv("JAX_PLATFORMS", "cuda,cpu")
    assert sysid.gpu_visible()
    monkeypatch.delenv("JAX_PLATFORMS")
    assert sysid.gpu_visible()
    monkeypatch.setattr(os.path, "exists", lambda p: False)
    assert not sysid.gpu_visible()
