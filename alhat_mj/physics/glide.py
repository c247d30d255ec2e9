"""Open-loop glide experiments and their steady-state figures (``alhat glide``).

Figures (world frame: x, y horizontal, z up; wind given in the same frame,
``alhat_mj.physics.wind``):

* ``horizontal_speed``     mean ground speed of C in the horizontal plane [m/s]
* ``horizontal_airspeed``  mean horizontal speed of C relative to the air there [m/s]
* ``sink_rate``            mean descent rate -v_z [m/s]
* ``glide_ratio``          horizontal_airspeed / sink_rate (air-relative L/D) [-]
* ``ground_glide_ratio``   horizontal_speed / sink_rate (over the ground; derived, not stored) [-]
* ``turn_rate``            slope of the canopy heading (aircraft yaw, unwrapped) [deg/s],
                           positive for a right turn (clockwise seen from above)
* ``turn_radius``          horizontal_airspeed / |turn_rate| [m], ``None`` when the turn rate is
                           below 0.05 deg/s (straight flight)
* ``angle_of_attack``      mean canopy angle of attack [deg]
* ``canopy_roll``          mean canopy bank angle [deg]

Each is averaged over the steady part of the flight: the samples after ``settle`` seconds
(default: the first half of the flight, at least 10 s, is discarded as transient).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from .flight import FlightModel
from .model import FlightConfig
from .params import ParafoilParams
from .reference import ReferenceModel
from .wind import WindField

__all__ = ["ENGINES", "DEMO_SCHEDULE", "GlideResult", "make_engine", "fly", "glide",
           "schedule_function", "steady_state"]

ENGINES = ("mujoco", "reference")
#: sample period of the recorded trajectory [s]
SAMPLE_PERIOD = 0.1

#: the schedule flown by ``alhat demo`` and the cross-engine test: (start [s], left, right)
DEMO_SCHEDULE = ((0.0, 0.0, 0.0), (5.0, 0.0, 0.6), (15.0, 0.3, 0.3), (20.0, 1.0, 0.0),
                 (30.0, 0.0, 0.0))


def schedule_function(schedule=DEMO_SCHEDULE):
    """(start, left, right) rows -> a function t -> (left, right)."""
    def f(t):
        left = right = 0.0
        for start, lft, rgt in schedule:
            if t >= start - 1e-9:
                left, right = lft, rgt
        return left, right
    return f


@dataclass(frozen=True)
class GlideResult:
    """Steady-state figures of one open-loop flight (see the module docstring for units)."""

    engine: str
    brakes: tuple[float, float]
    duration: float
    wind: dict
    horizontal_speed: float
    horizontal_airspeed: float
    sink_rate: float
    glide_ratio: float
    turn_rate: float
    turn_radius: float | None
    angle_of_attack: float
    canopy_roll: float
    final_position: tuple[float, float, float]

    @property
    def ground_glide_ratio(self) -> float:
        """Distance over the ground per height lost; in wind it differs from ``glide_ratio``."""
        return self.horizontal_speed / self.sink_rate if self.sink_rate > 0 else float("inf")

    def as_dict(self) -> dict:
        return asdict(self)


def make_engine(engine: str, params: ParafoilParams | None = None,
                config: FlightConfig | None = None):
    """A ``FlightModel`` ("mujoco") or a ``ReferenceModel`` ("reference") at the trim state.

    The reference engine starts from the MuJoCo trim keyframe, converted to its own state.
    """
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    config = config if config is not None else FlightConfig(scene=False)
    sim = FlightModel(params, config)
    if engine == "mujoco":
        return sim
    ref = ReferenceModel(sim.params, config)
    ref.set_state_from_mujoco(sim.data.qpos, sim.data.qvel, sim.data.act)
    sim.close()
    return ref


def fly(sim, duration: float, schedule: Callable[[float], tuple[float, float]]):
    """Fly ``duration`` s, commanding ``schedule(t) -> (left, right)`` every sample period.

    Returns a dict of arrays sampled every ``SAMPLE_PERIOD`` s: ``t`` [s], ``position`` (N, 3)
    [m], ``velocity`` (N, 3) [m/s], ``euler`` (N, 3) canopy (roll, pitch, yaw) [rad], ``alpha``
    [rad], ``brakes`` (N, 2) actual deflections.
    """
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be finite and > 0 s, got {duration!r}")
    substeps = max(1, round(SAMPLE_PERIOD / sim.config.timestep))
    n = int(round(duration / (substeps * sim.config.timestep)))
    rec = {k: [] for k in ("t", "position", "velocity", "air_velocity", "euler", "alpha",
                           "brakes")}

    def record():
        rec["t"].append(sim.time)
        rec["position"].append(sim.confluence_position)
        rec["velocity"].append(sim.confluence_velocity)
        rec["air_velocity"].append(sim.confluence_velocity - np.asarray(
            sim.wind.velocity(sim.time, float(sim.confluence_position[2]))))
        rec["euler"].append(sim.canopy_euler())
        rec["alpha"].append(sim.angle_of_attack())
        rec["brakes"].append(sim.brake_deflection)

    record()
    t0 = sim.time
    for _ in range(n):
        sim.set_brakes(*schedule(sim.time - t0))
        sim.step(substeps)
        record()
    return {k: np.asarray(v) for k, v in rec.items()}


def steady_state(track: dict, settle: float | None = None) -> dict:
    """Steady-state figures of a recorded ``track`` (see the module docstring): ground speed
    from its velocities, air speed from its air-relative velocities of C."""
    t = track["t"] - track["t"][0]
    duration = float(t[-1])
    if settle is None:
        settle = max(10.0, 0.5 * duration)
    keep = t >= settle
    if keep.sum() < 10:
        raise ValueError(f"duration {duration:.1f} s leaves fewer than 10 samples after the "
                         f"{settle:.1f} s settling time; fly longer")
    v = track["velocity"][keep]
    v_air = track["air_velocity"][keep]
    speed = float(np.mean(np.hypot(v[:, 0], v[:, 1])))
    airspeed = float(np.mean(np.hypot(v_air[:, 0], v_air[:, 1])))
    sink = float(-np.mean(v[:, 2]))
    yaw = np.unwrap(track["euler"][keep, 2])
    rate = float(np.degrees(np.polyfit(t[keep], yaw, 1)[0]))
    radius = airspeed / math.radians(abs(rate)) if abs(rate) >= 0.05 else None
    return dict(
        horizontal_speed=speed, horizontal_airspeed=airspeed, sink_rate=sink,
        glide_ratio=airspeed / sink if sink > 0 else float("inf"),
        turn_rate=rate, turn_radius=radius,
        angle_of_attack=float(np.degrees(np.mean(track["alpha"][keep]))),
        canopy_roll=float(np.degrees(np.mean(track["euler"][keep, 0]))),
    )


def glide(brakes: tuple[float, float] = (0.0, 0.0), duration: float = 60.0,
          engine: str = "mujoco", wind: Sequence[float] | WindField = (0.0, 0.0, 0.0),
          params: ParafoilParams | None = None, timestep: float | None = None,
          settle: float | None = None) -> tuple[GlideResult, dict]:
    """Fly open-loop from the trim keyframe with constant brakes; figures and the track.
    ``wind``: a ``WindField`` or a steady uniform wind, world frame [m/s]."""
    left, right = (float(b) for b in brakes)
    for name, value in (("left brake", left), ("right brake", right)):
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    kw = {} if timestep is None else {"timestep": timestep}
    config = FlightConfig(scene=False, wind=wind if isinstance(wind, WindField) else tuple(wind),
                          **kw)
    sim = make_engine(engine, params, config)
    track = fly(sim, duration, lambda t: (left, right))
    figures = steady_state(track, settle)
    result = GlideResult(engine=engine, brakes=(left, right), duration=float(duration),
                         wind=config.wind.to_dict(),
                         final_position=tuple(track["position"][-1].tolist()),
                         **figures)
    return result, track
