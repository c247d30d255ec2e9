"""The policy protocol of the landing task and helpers the baselines share.

Protocol (``Policy``): a policy has a ``name``, ``reset(env, repeat=None)`` — called after every
``env.reset`` with the *unwrapped* ``ParafoilALHATEnv`` (``repeat``: see ``Policy.reset``) — and
``act(obs, env)``, which maps the frame stack ``obs`` (uint8 (n_o, V, U),
``alhat_mj.task.envs``) to the brake commands ``np.float32 [left, right]`` in [0, 1].
Evaluation (``alhat_mj.evaluation``) and rendering drive every policy through it.

Conventions (``alhat_mj.physics.flight``, ``alhat_mj.task.observation``): world x, y
horizontal [m], z up; heading angles psi [rad] counter-clockwise from +x; a right brake above
the left turns the canopy right (clockwise seen from above, psi decreasing), a left brake left.
In a frame, row 0 is ahead of the canopy and column 0 its left; free ground is 1, hazard > 1.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Policy", "differential_brakes", "wrap_angle", "unwrapped", "task_and_period"]


@runtime_checkable
class Policy(Protocol):
    """What evaluation and rendering need of a policy."""

    name: str

    def reset(self, env, repeat: int | None = None) -> None:
        """Called after each ``env.reset``; ``env`` is the unwrapped ``ParafoilALHATEnv``.
        ``repeat``: the policy is asked once per decision of ``repeat`` control steps (an agent
        trained with action repeat drives a residual base so); None: every control step, or as
        often as the ``ActionRepeat`` wrappers around ``env`` say.  Only policies that count
        time (the circle heuristic) use it."""

    def act(self, obs: np.ndarray, env) -> np.ndarray:
        """Brake commands (left, right), float32 shape (2,), in [0, 1]."""


def unwrapped(env):
    """The unwrapped env of a (possibly wrapped) Gymnasium env."""
    return getattr(env, "unwrapped", env)


def task_and_period(env, repeat: int | None = None):
    """(the ``TaskConfig`` of ``env`` — the default one without an env —, the decision period
    [s]): the control timestep times ``repeat`` (``Policy.reset``), or, with ``repeat`` None,
    times the ``repeat`` of every ``ActionRepeat`` wrapper around ``env``."""
    from ..task.config import TaskConfig
    cfg = TaskConfig() if env is None else unwrapped(env).task.config
    if repeat is None:
        repeat, e = 1, env
        while e is not None:
            repeat *= int(getattr(e, "repeat", 1))
            e = getattr(e, "env", None)
    elif int(repeat) != repeat or repeat < 1:
        raise ValueError(
            f"repeat must be a positive whole number of control steps, got {repeat!r}"
        )
    return cfg, float(cfg.control_timestep) * int(repeat)


def differential_brakes(turn: float) -> np.ndarray:
    """Brakes for a turn command ``turn`` in [-1, 1]: > 0 turns left (left brake = turn),
    < 0 turns right (right brake = -turn); the other brake stays at zero (no symmetric
    brake)."""
    u = float(np.clip(turn, -1.0, 1.0))
    return np.array([max(u, 0.0), max(-u, 0.0)], dtype=np.float32)


def wrap_angle(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
