"""System identification on recorded ball trajectories (`ttjax sysid`)."""


def use_cpu_cores(max_devices: int = 8) -> int:
    """Ask XLA for one CPU device per core this process may use (at most `max_devices`), so the
    fitter's row chunks run side by side (fit.Fitter._chunked shards them); call before JAX starts its CPU
    backend, which reads XLA_FLAGS once (later it changes nothing). An XLA_FLAGS that already
    sets the count is kept. Only for a process that is sysid's own (the CLI command, a bench):
    it sets the devices of everything else in the process too. Returns the count asked for."""
    import os
    import re

    flags = os.environ.get("XLA_FLAGS", "")
    m = re.search(r"xla_force_host_platform_device_count=(\d+)", flags)
    if m:
        return int(m.group(1))
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:
        n = os.cpu_count() or 1
    n = max(1, min(n, max_devices))
    if n > 1:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
    return n
