"""System identification on recorded ball trajectories (`ttjax sysid`)."""

# XLA CPU options that make the fit's float32 results the same bits on every x86-64 machine with AVX2
# (and FMA), whatever its core count (see use_cpu_cores): code generated for AVX2 at most (an AVX-512
# host otherwise compiles other vector code: residuals differ by up to 1e-3 relative on rig_a rows),
# and no YNNPACK fusions (library kernels chosen at run time for the host's CPU).
PINNED_CPU_FLAGS = ("--xla_cpu_max_isa=AVX2",
                    "--xla_cpu_experimental_ynn_fusion_type=-reduce,-eltwise,-dot,-individual_dot,"
                    "-individual_convolution")
MIN_DEVICES = 2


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


def use_cpu_cores(max_devices: int = 8) -> int:
    """Ask XLA for one CPU device per core this process may use (at least MIN_DEVICES, at most
    `max_devices`), so the fitter's row chunks run side by side (fit.Fitter._chunked shards them), and
    pin XLA's CPU code generation (PINNED_CPU_FLAGS, on x86-64 hosts with AVX2), so the fit, and the
    search's every decision, are the same on any such machine and any core count. Call before JAX
    starts its CPU backend, which reads XLA_FLAGS once (later it changes nothing). A device count that
    XLA_FLAGS already sets is kept, but raised to MIN_DEVICES: each device runs the program of one
    chunk (fit.Fitter), the same for 2 to 8 devices, but a one-device program compiles differently
    (other bits). Only for a process that is sysid's own (the CLI command, a bench): it sets the devices
    and code of everything else in the process too. Returns the device count asked for."""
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
    if _has_avx2():
        extra += [f for f in PINNED_CPU_FLAGS if f.split("=")[0] not in flags]
    os.environ["XLA_FLAGS"] = " ".join([flags] + extra).strip()
    return n
