"""ttjax.ball: the analytic table-tennis ball, pure JAX (flight terms, integrators, impacts,
events). Knows nothing of envs; the simulator and the sysid fit call these same functions."""

from ttjax.ball.events import StepEvents, count_faults, summarize_rollout
from ttjax.ball.impacts import (BOUNCE_SCATTER_KEYS, TABLE_GRIP, TABLE_NORMAL_OFFSET, TABLE_NORMAL_SCATTER, TABLE_NORMAL_TILT,
                                TABLE_RESTITUTION_KICK, TABLE_RESTITUTION_SCATTER, TABLE_SPIN_KICK, TABLE_SPIN_SCATTER,
                                TABLE_RESTITUTION_REF_MPS, TABLE_RESTITUTION_SLOPE, collide, floor_impact, net_impact,
                                paddle_impact, table_impact, table_normal, table_restitution,
                                table_spin_kick)
from ttjax.ball.integrators import INTEGRATOR_FNS, fly, isr_step, rk4_step
from ttjax.ball.io import load_model, model_from_spec, save_model
from ttjax.ball.params import gao_model, isr_model, paddle_dimensions, preset_source, shell_inertia_factor, validate
from ttjax.ball.state import BallModel, BallParams, BallState, Paddle
from ttjax.ball.step import first_fall_time, paddle_at, rollout, step
from ttjax.ball.terms import (DRAG_KD_OFFSET, DRAG_KD_SCATTER, FLIGHT_SCATTER_KEYS, FLIGHT_TERMS, MAGNUS_SATURATION,
                              WIND_GRADIENT, air_velocity, derivatives, register_flight_term)

# Every scatter a fitted model can carry (the bounce's and the flight's): (per-event latent key, its
# spread's key, size). The sysid fit reads the latents, the envs draw them from the spreads.
SCATTER_KEYS = BOUNCE_SCATTER_KEYS + FLIGHT_SCATTER_KEYS

__all__ = [
    "BallModel", "BallParams", "BallState", "Paddle", "StepEvents", "FLIGHT_TERMS",
    "register_flight_term", "derivatives", "validate", "isr_model", "gao_model", "preset_source",
    "paddle_dimensions", "shell_inertia_factor", "step", "rollout", "fly", "isr_step", "rk4_step",
    "INTEGRATOR_FNS", "table_impact", "paddle_impact", "net_impact", "floor_impact", "collide",
    "table_restitution", "TABLE_RESTITUTION_SLOPE", "TABLE_RESTITUTION_REF_MPS", "TABLE_GRIP", "TABLE_NORMAL_OFFSET", "TABLE_NORMAL_TILT", "TABLE_NORMAL_SCATTER",
    "BOUNCE_SCATTER_KEYS", "TABLE_RESTITUTION_KICK", "TABLE_RESTITUTION_SCATTER", "TABLE_SPIN_KICK", "TABLE_SPIN_SCATTER", "table_normal", "table_spin_kick",
    "MAGNUS_SATURATION", "WIND_GRADIENT", "air_velocity", "DRAG_KD_OFFSET", "DRAG_KD_SCATTER", "FLIGHT_SCATTER_KEYS",
    "SCATTER_KEYS",
    "paddle_at", "first_fall_time", "save_model", "load_model", "model_from_spec", "summarize_rollout", "count_faults",
]
