"""Benchmark figures, reported as ratios measured in one run (``alhat bench``).

Timings on shared machines are noisy: each figure is the median of ``repeats`` interleaved
measurements, and what is meant to be compared is the ratio of two figures from the same run,
never an absolute number against a threshold.
"""

from __future__ import annotations

import platform
import statistics
import time

import mujoco

from .flight import FlightConfig, FlightModel
from .reference import ReferenceModel

__all__ = ["physics_bench", "run"]


def _time_per_call(fn, n: int) -> float:
    t0 = time.perf_counter()
    fn(n)
    return (time.perf_counter() - t0) / n


def physics_bench(steps: int = 2000, repeats: int = 5, config: FlightConfig | None = None) -> dict:
    """µs per physics step of the full model and of a bare ``mj_step`` of the same MJCF."""
    config = config if config is not None else FlightConfig(scene=False)
    sim = FlightModel(config=config)
    bare_model = sim.model            # the same compiled MJCF, stepped with no callback
    bare_data = mujoco.MjData(bare_model)
    mujoco.mj_resetDataKeyframe(bare_model, bare_data, 0)
    rng_brakes = [(0.0, 0.0), (0.3, 0.0), (0.0, 0.6), (0.5, 0.5)]

    def full(n):
        for k in range(n // 100):
            sim.set_brakes(*rng_brakes[k % 4])
            sim.step(100)

    def bare(n):
        for _ in range(n):
            mujoco.mj_step(bare_model, bare_data)

    ref = ReferenceModel(sim.params, config)
    ref.set_state_from_mujoco(sim.data.qpos, sim.data.qvel, sim.data.act)

    def reference(n):
        ref.step(n)

    full(200)
    bare(200)
    t_full, t_bare, t_ref = [], [], []
    for _ in range(repeats):
        sim.reset()
        t_full.append(_time_per_call(full, steps))
        t_bare.append(_time_per_call(bare, steps))
        t_ref.append(_time_per_call(reference, max(20, steps // 20)))
    full_us = statistics.median(t_full) * 1e6
    bare_us = statistics.median(t_bare) * 1e6
    ref_us = statistics.median(t_ref) * 1e6
    sim.close()
    return {
        "integrator": config.integrator,
        "timestep_s": config.timestep,
        "full_step_us": full_us,
        "bare_step_us": bare_us,
        "full_over_bare": full_us / bare_us,
        "physics_seconds_per_wall_second": config.timestep / (full_us * 1e-6),
        "reference_step_us": ref_us,
        "reference_over_full": ref_us / full_us,
    }


def run(quick: bool = False) -> dict:
    """All benchmark sections."""
    steps, repeats = (500, 3) if quick else (3000, 7)
    return {
        "machine": {"python": platform.python_version(), "mujoco": mujoco.__version__,
                    "processor": platform.machine()},
        "physics": physics_bench(steps=steps, repeats=repeats),
    }
