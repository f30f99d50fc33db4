"""System identification on recorded ball trajectories (`ttjax sysid`)."""

# XLA CPU options that make the fit's float32 results the same bits on every x86-64 machine with AVX2
# (and FMA), whatever its core count (see use_cpu_cores): code generated for AVX2 at most (an AVX-512
# host otherwise compiles other vector code: residuals differ by up to 1e-3 relative on rig_a rows),
# and no YNNPACK fusions (library kernels chosen at run time for the host's CPU).
PINNED_CPU_FLAGS = ("--xla_cpu_max_isa=AVX2", "--xla_cpu_prefer_vector_width=256",
                    "--xla_cpu_experimental_ynn_fusion_type=-reduce,-eltwise,-dot,-individual_dot,"
                    "-individual_convolution",
                    # XLA's classic CPU emitters, not its fusion emitters: the fit kernels compile in ~60 %
                    # of the time and run faster (rig_a through the CLI, cold, on the idle 2-core Zen 3 VM
                    # minutes apart: 154.9 -> 116.3 s wall, 252 -> 175 CPU s; the same effects, figures within
                    # 6e-6). Another float path: MPI's report moved with it (docs/sysid.md, reproducibility)
                    "--xla_cpu_use_fusion_emitters=false")
MIN_DEVICES = 2

# The host's float64 work (segmentation, the noise floor, the fit's per-trajectory solves and Schur
# step) picks its kernels at run time by the CPU as well: numpy's AVX-512 loops (X86_V4 and up) on an
# AVX-512 host, and OpenBLAS's core type (Haswell kernels on the AVX2 VM; an AVX-512 host gets AVX-512
# ones). Measured on rig_a (2026-12-25): a Zen 3 (AVX2) VM's noise floor was 1 ulp off the Zen 4
# (AVX-512) VM's that wrote the committed report, its fit.npz other bits from there on, and MPI's search
# took another path; another OpenBLAS core type moves the per-trajectory quantities by 1e-14 on one
# machine. Both libraries read their choice once, when numpy loads: pin_host_numerics sets these first
# (numpy 2.4's feature names, the version pyproject pins; a name it does not dispatch draws an
# ImportWarning).
PINNED_HOST_ENV = {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR", "OPENBLAS_CORETYPE": "Haswell"}


def _has_avx2() -> bool:
    """Whether this is an x86-64 host with AVX2 and FMA (Linux: /proc/cpuinfo; elsewhere assumed)."""
    import platform

    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line.split(":", 1)[1].split() for line in f if line.startswith("flags")), None)
    except OSError:
        return True
    return flags is None or {"avx2", "fma"} <= set(flags)


def gpu_visible() -> bool:
    """Whether this process's JAX will start a GPU backend (an NVIDIA driver on the host, and
    JAX_PLATFORMS, if set, naming one), told without starting JAX: a process that trains on the GPU
    and fits sysid beside it (`ttjax isr2`) then asks for its CPU devices with use_cpu_cores before
    JAX starts, which leaves the GPU's work as it is."""
    import os

    platforms = os.environ.get("JAX_PLATFORMS", "").lower()
    if platforms and not any(p in platforms for p in ("cuda", "gpu")):
        return False
    return os.path.exists("/proc/driver/nvidia/version") or os.path.exists("/dev/nvidiactl")


def use_cpu_cores(max_devices: int = 8, pin_code: bool = True) -> int:
    """Ask XLA for one CPU device per core this process may use (at least MIN_DEVICES, at most
    `max_devices`), so the fitter's row chunks run side by side (fit.Fitter._chunked shards them), and
    pin XLA's CPU code generation (PINNED_CPU_FLAGS, on x86-64 hosts with AVX2), so the fit, and the
    search's every decision, are the same on any such machine and any core count. Call before JAX
    starts its CPU backend, which reads XLA_FLAGS once (later it changes nothing). A device count that
    XLA_FLAGS already sets is kept, but raised to MIN_DEVICES: each device runs the program of one
    chunk (fit.Fitter), the same for 2 to 8 devices, but a one-device program compiles differently
    (other bits). Only for a process that is sysid's own (the CLI command, a bench) or whose training
    runs on a GPU (`ttjax isr2` there): it sets the CPU devices and code of everything else in the
    process too. The host's numpy and OpenBLAS kernels are pinned apart from this, before numpy loads
    (pin_host_numerics). pin_code=False asks for the devices only (XLA's own CPU code: a process whose
    GPU backend reads the same XLA_FLAGS). Returns the device count asked for."""
    import os
    import re

    flags = os.environ.get("XLA_FLAGS", "")
    m = re.search(r"--xla_force_host_platform_device_count=(\d+)", flags)
    if m:
        n = max(MIN_DEVICES, int(m.group(1)))
        flags = flags.replace(m.group(0), "").strip()
    else:
        try:
            cores = len(os.sched_getaffinity(0))
        except AttributeError:
            cores = os.cpu_count() or 1
        n = max(MIN_DEVICES, min(cores, max_devices))
    extra = [f"--xla_force_host_platform_device_count={n}"]
    if pin_code and _has_avx2():
        extra += [f for f in PINNED_CPU_FLAGS if f.split("=")[0] not in flags]
    os.environ["XLA_FLAGS"] = " ".join([flags] + extra).strip()
    return n


def pin_host_numerics() -> bool:
    """Set PINNED_HOST_ENV in this process's environment (a value already set is kept) on x86-64 hosts
    with AVX2, so numpy and its OpenBLAS, once imported, run the same kernels on every such machine.
    Effective only before numpy is imported (`ttjax sysid` calls it first thing, ttjax.cli.main);
    returns whether it was in time. host_numerics() says what is in force."""
    import os
    import sys

    if not _has_avx2():
        return False
    for key, value in PINNED_HOST_ENV.items():
        os.environ.setdefault(key, value)
    return "numpy" not in sys.modules


def _blas_core() -> str | None:
    """The core type of the OpenBLAS that numpy loaded (None: not found, or another BLAS)."""
    import ctypes

    try:
        with open("/proc/self/maps") as f:
            libs = sorted({line.split()[-1] for line in f if "openblas" in line.lower() and ".so" in line})
    except OSError:
        return None
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename64_",
                     "openblas_get_corename"):
            fn = getattr(lib, name, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return fn().decode()
    return None


def host_numerics() -> dict:
    """What numpy runs on this host: its highest x86 SIMD level in use, OpenBLAS's core type, and
    whether both are PINNED_HOST_ENV's (numpy below X86_V4, OpenBLAS Haswell)."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:         # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__ as features
    levels = [lv for lv in ("X86_V2", "X86_V3", "X86_V4") if features.get(lv)]
    simd = levels[-1] if levels else None
    core = _blas_core()
    pinned = _has_avx2() and simd != "X86_V4" and not features.get("AVX512F") and (core or "").lower() == "haswell"
    return {"numpy_simd": simd, "blas_core": core, "pinned": bool(pinned)}
