"""Typical joint-velocity command sequences for fitting and checking the robot modes:
smooth random commands within the limits, made safe along their own ideal trajectory.

Pure JAX (`lax.scan` over steps, vmappable over keys).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ttjax.robot.safety import safety_layer


def smooth_random_commands(key, limits, n_steps: int, dt_s: float, speed_fraction: float = 0.5,
                           n_sines: int = 3, freq_hz=(0.3, 2.0)):
    """(n_steps, 8) joint-velocity commands: per joint a sum of n_sines sinusoids (random
    frequency in freq_hz, phase, weight), scaled so |qd| <= speed_fraction qd_max and the
    sum's acceleration bound stays <= qdd_max."""
    k_f, k_p, k_a = jax.random.split(key, 3)
    n_j = limits.qd_max.shape[0]
    freq = jax.random.uniform(k_f, (n_sines, n_j), minval=freq_hz[0], maxval=freq_hz[1])
    phase = jax.random.uniform(k_p, (n_sines, n_j), maxval=2 * jnp.pi)
    weight = jax.random.uniform(k_a, (n_sines, n_j), minval=0.2, maxval=1.0)
    t = jnp.arange(n_steps)[:, None, None] * dt_s
    wave = jnp.sum(weight * jnp.sin(2 * jnp.pi * freq * t + phase), axis=1)
    speed_scale = speed_fraction * limits.qd_max / jnp.sum(weight, axis=0)
    accel_scale = limits.qdd_max / jnp.sum(weight * 2 * jnp.pi * freq, axis=0)
    return wave * jnp.minimum(speed_scale, accel_scale)


def safe_sequence(limits, q0, raw_cmds, dt_s: float):
    """Run the safety layer along the ideal trajectory q += qd dt of its own output, so the
    sequence is safe for a perfect follower; returns (safe_cmds (n, 8), q_ideal (n, 8))."""
    def step(carry, cmd):
        q, prev = carry
        safe = safety_layer(limits, q, prev, cmd, dt_s)
        q = q + safe * dt_s
        return (q, safe), (safe, q)

    _, (cmds, qs) = jax.lax.scan(step, (q0, jnp.zeros_like(q0)), raw_cmds)
    return cmds, qs
