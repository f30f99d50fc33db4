"""The env contract (MuJoCo Playground's shape): a `State` pytree and an `Env` with reset/step.

Everything an episode needs lives in the `State`, so `reset` and `step` are pure functions that
`jax.jit`, `jax.vmap` and `lax.scan` take as they are; per-episode randomness sits in `info`.
"""

from __future__ import annotations

import abc
from typing import Any

import jax
from flax import struct


@struct.dataclass
class State:
    """One env's state. `data`: the simulator's state (env-specific pytree); `obs`: what the
    policy sees; `reward`, `done`: of the last step (float32 scalars); `metrics`: named float32
    scalars of the last step (every reward term, events, faults); `info`: the rest of the
    episode's state (latency draws, delay lines, counters, the throw, keys)."""

    data: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array]
    info: dict[str, Any]

    def tree_replace(self, params: dict[str, Any]) -> "State":
        """Replace nested fields by dotted path, e.g. {'info.step': 0, 'data.q': q}."""
        new = self
        for path, value in params.items():
            new = _replace_path(new, path.split("."), value)
        return new


def _replace_path(node, parts, value):
    head, rest = parts[0], parts[1:]
    if isinstance(node, dict):
        child = node[head]
        out = dict(node)
        out[head] = _replace_path(child, rest, value) if rest else value
        return out
    child = getattr(node, head)
    return node.replace(**{head: _replace_path(child, rest, value) if rest else value})


class Env(abc.ABC):
    """An env: two pure methods and a few static sizes."""

    @abc.abstractmethod
    def reset(self, key: jax.Array) -> State:
        """A fresh episode: new throw, new latency draws, robot at home."""

    @abc.abstractmethod
    def step(self, state: State, action: jax.Array) -> State:
        """One policy step (several physics substeps)."""

    @property
    @abc.abstractmethod
    def observation_size(self) -> tuple[int, ...]:
        """Shape of `State.obs`."""

    @property
    @abc.abstractmethod
    def action_size(self) -> int:
        """Length of the action vector."""

    @property
    def dt(self) -> float:
        """Policy period in s."""
        return self.sim_dt * self.n_substeps

    @property
    def sim_dt(self) -> float:
        """Physics step in s (optional: a one-step env such as the stroke bandit has none)."""
        raise AttributeError(f"{type(self).__name__} has no physics step")

    @property
    def n_substeps(self) -> int:
        """Physics steps per policy step (optional, as sim_dt)."""
        raise AttributeError(f"{type(self).__name__} has no physics substeps")
