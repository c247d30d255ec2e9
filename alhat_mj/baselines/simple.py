"""The reference baselines: ``straight`` (no brakes) and ``random`` (uniform brakes)."""

from __future__ import annotations

import zlib

import numpy as np

from .base import unwrapped

__all__ = ["StraightPolicy", "RandomPolicy"]


class StraightPolicy:
    """Zero brakes throughout: the trim glide along the initial heading (towards the world
    centre), i.e. the "do nothing" reference."""

    name = "straight"

    def __init__(self, seed: int = 0):
        del seed

    def reset(self, env, repeat: int | None = None) -> None:
        pass

    def act(self, obs, env) -> np.ndarray:
        return np.zeros(2, dtype=np.float32)


class RandomPolicy:
    """Brakes ~ U(0, 1)^2 every step.

    The generator is re-seeded in ``reset`` from ``seed`` and a CRC-32 of the episode's hazard
    centres (which the episode seed determines), so an evaluation is reproducible episode by
    episode, independent of the order or number of episodes run before.
    """

    name = "random"

    def __init__(self, seed: int = 0):
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)

    def reset(self, env, repeat: int | None = None) -> None:
        env = unwrapped(env)
        centres = np.ascontiguousarray(env.task.hazards.centers, dtype=np.float64)
        key = zlib.crc32(centres.tobytes()) ^ zlib.crc32(
            np.float64(env.task.initial_height).tobytes())
        self.rng = np.random.default_rng([self.seed, key])

    def act(self, obs, env) -> np.ndarray:
        return self.rng.uniform(0.0, 1.0, size=2).astype(np.float32)
