"""Past one device: a 1-D mesh over every visible device (all hosts), and the sharding rules
that spread BGS directions and sweep seeds over it while keeping results device-count-invariant.

Rule: the independent rollouts (directions x signs x repeats, or seeds) are sharded along their
leading axis; everything that reduces over them (ranking, the update, obs statistics) runs on
replicated, all-gathered values, so the arithmetic of the update is the single-device arithmetic
and a seed gives the same parameters on 1 CPU, 1 GPU or 8 GPUs.

Several hosts: JAX's own multi-process runtime. `initialize()` reads the standard variables
(`JAX_COORDINATOR_ADDRESS`, `JAX_NUM_PROCESSES`, `JAX_PROCESS_ID`, or a cluster JAX detects
itself, e.g. SLURM) and calls `jax.distributed.initialize` before any device is touched.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from ttjax.errors import InputError

AXIS = "batch"


def initialize() -> bool:
    """Join a multi-process JAX cluster when the environment describes one; True if joined."""
    addr = os.environ.get("JAX_COORDINATOR_ADDRESS")
    n = os.environ.get("JAX_NUM_PROCESSES")
    pid = os.environ.get("JAX_PROCESS_ID")
    if addr is None and n is None and "SLURM_JOB_ID" not in os.environ:
        return False
    if n is not None and int(n) <= 1:
        return False
    kwargs = {}
    if addr is not None:
        kwargs["coordinator_address"] = addr
    if n is not None:
        kwargs["num_processes"] = int(n)
    if pid is not None:
        kwargs["process_id"] = int(pid)
    jax.distributed.initialize(**kwargs)
    return True


def device_mesh(n_devices: int | None = None) -> Mesh | None:
    """A 1-D mesh over the first `n_devices` devices (all by default); None for one device."""
    devices = jax.devices()
    if n_devices is not None:
        if not 1 <= n_devices <= len(devices):
            raise InputError(f"asked for {n_devices} devices, {len(devices)} visible", field="devices")
        devices = devices[:n_devices]
    if len(devices) == 1:
        return None
    return Mesh(np.array(devices), (AXIS,))


def mesh_size(mesh: Mesh | None) -> int:
    return 1 if mesh is None else mesh.devices.size


def check_divisible(n: int, mesh: Mesh | None, what: str) -> None:
    k = mesh_size(mesh)
    if n % k:
        raise InputError(f"{what}={n} must be a multiple of the {k} devices it is spread over",
                         field=what)


def shard_leading(tree, mesh: Mesh | None):
    """Constrain every leaf's leading axis to be split over the mesh (inside jit)."""
    if mesh is None:
        return tree
    spec = NamedSharding(mesh, P(AXIS))
    return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, spec), tree)


def replicate(tree, mesh: Mesh | None):
    """Constrain every leaf to be whole on every device (inside jit): an all-gather."""
    if mesh is None:
        return tree
    spec = NamedSharding(mesh, P())
    return jax.tree.map(lambda x: jax.lax.with_sharding_constraint(x, spec), tree)


def mesh_for(n_items: int) -> Mesh | None:
    """The mesh over the most visible devices that split `n_items` evenly (None for one).

    The same command line then uses 1, 2, 4 or 8 devices without a flag: 200 directions go
    over 8 GPUs as 25 each, over 3 devices (which 200 does not divide) as 100 each on 2."""
    total = len(jax.devices())
    k = max(d for d in range(1, total + 1) if n_items % d == 0)
    return device_mesh(k)


def process_out_dir(out: str) -> str:
    """Join the cluster the environment describes (if any); the folder this process writes.

    Process 0 writes `out`; the others (same command on every host) write `out/process<i>`,
    so a shared file system never sees two writers of one file."""
    initialize()
    pid = jax.process_index()
    return out if pid == 0 else os.path.join(out, f"process{pid}")
