"""Building the MuJoCo flight model: its settings (``FlightConfig``) and the MJCF with the
parameters applied (``make_spec``, ``build_model``).

The MJCF (``models/parafoil/``) holds geometry and topology; ``make_spec`` writes the masses,
inertias, site positions and brake lag of a validated ``ParafoilParams`` into it.  Frames and
units: see ``alhat_mj.physics.flight``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco

from . import callbacks, names
from .params import ParafoilParams
from .wind import WindField

__all__ = ["FlightConfig", "SimulationDivergedError", "INTEGRATORS", "build_model", "make_spec"]

INTEGRATORS = {"Euler": mujoco.mjtIntegrator.mjINT_EULER, "RK4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}


#: the implementations of the passive callback (``FlightConfig.callback``)
CALLBACKS = ("auto", "native", "python")


class SimulationDivergedError(RuntimeError):
    """The state became non-finite or MuJoCo flagged it as unstable."""


@dataclass(frozen=True)
class FlightConfig:
    """Simulation settings of the MuJoCo flight model (validated on construction).

    timestep:      physics step [s]; 0.02 s with RK4 converges in the timestep (measured by
                   tests/test_flight.py::test_timestep_convergence against 2.5 ms).
    integrator:    "RK4" (default), "Euler" or "implicitfast".
    wind:          the wind (``wind.WindField``), or a steady uniform wind as three numbers,
                   world frame (x, y, z up) [m/s]; stored as a ``WindField``.
    aerodynamics, apparent_mass, gravity, yaw_joint: switches for the energy and unit tests.
    scene:         build ``scene.xml`` (with a ground plane) instead of the bare parafoil.
    callback:      the passive callback's implementation: "native" (compiled C,
                   ``physics.native``), "python" (``physics.dynamics``, the specification), or
                   "auto" (default): ``$ALHAT_CALLBACK`` if set, else native where it can be
                   built, else Python with a one-line notice.
    """

    timestep: float = 0.02
    integrator: str = "RK4"
    wind: WindField | tuple[float, float, float] = WindField()
    aerodynamics: bool = True
    apparent_mass: bool = True
    gravity: bool = True
    yaw_joint: bool = True
    scene: bool = True
    callback: str = "auto"

    def __post_init__(self) -> None:
        if self.callback not in CALLBACKS:
            raise ValueError(f"FlightConfig.callback must be one of {CALLBACKS}, got "
                             f"{self.callback!r}")
        if not (
            isinstance(self.timestep, (int, float))
            and math.isfinite(self.timestep)
            and 0 < self.timestep <= 0.1
        ):
            raise ValueError(f"FlightConfig.timestep must be in (0, 0.1] s, got {self.timestep!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(
                f"FlightConfig.integrator must be one of {sorted(INTEGRATORS)}, "
                f"got {self.integrator!r}"
            )
        if not isinstance(self.wind, WindField):
            try:
                wind = tuple(float(w) for w in self.wind)
            except (TypeError, ValueError):
                wind = ()
            if len(wind) != 3 or not all(math.isfinite(w) for w in wind):
                raise ValueError(f"FlightConfig.wind must be a WindField or three finite "
                                 f"numbers [m/s], got {self.wind!r}")
            object.__setattr__(self, "wind", WindField(steady=wind))


def build_model(params: ParafoilParams, config: FlightConfig) -> mujoco.MjModel:
    """Compile the MJCF with masses, geometry and brake lag taken from ``params``."""
    return callbacks.compile_spec(make_spec(params, config))


def make_spec(params: ParafoilParams, config: FlightConfig) -> mujoco.MjSpec:
    """The MJCF as an ``MjSpec`` with ``params`` applied (callers may add to it, e.g. the
    hazards of the landing task, before compiling with ``callbacks.compile_spec``)."""
    spec = mujoco.MjSpec.from_file(str(names.SCENE_XML if config.scene else names.PARAFOIL_XML))
    canopy = spec.body(names.CANOPY)
    canopy.mass = params.canopy_mass
    canopy.ipos = [0.0, 0.0, params.canopy_height]
    canopy.inertia = list(params.canopy_inertia)
    payload = spec.body(names.PAYLOAD)
    payload.mass = params.payload_mass
    payload.ipos = [0.0, 0.0, -params.payload_depth]
    payload.inertia = list(params.payload_inertia)
    spec.site(names.CANOPY_AC_SITE).pos = [0.0, 0.0, params.canopy_height]
    spec.site(names.PAYLOAD_CM_SITE).pos = [0.0, 0.0, -params.payload_depth]
    spec.geom(names.PAYLOAD_GEOM).pos = [0.0, 0.0, -params.payload_depth]
    spec.geom(names.CANOPY_GEOM).pos = [0.0, 0.0, params.canopy_height]
    for name in (names.BRAKE_LEFT, names.BRAKE_RIGHT):
        act = spec.actuator(name)
        prm = list(act.dynprm)
        prm[0] = params.brake_time_constant
        act.dynprm = prm
        # first-order lag: RK4 integrates "filter" to 1e-7 over one time constant, while its
        # "filterexact" lags half a step; for Euler-type integrators "filterexact" is exact
        act.dyntype = (
            mujoco.mjtDyn.mjDYN_FILTER
            if config.integrator == "RK4"
            else mujoco.mjtDyn.mjDYN_FILTEREXACT
        )
    spec.option.timestep = config.timestep
    spec.option.integrator = INTEGRATORS[config.integrator]
    spec.option.gravity = [0.0, 0.0, -params.gravity if config.gravity else 0.0]
    spec.option.density = 0.0
    spec.option.viscosity = 0.0
    return spec
