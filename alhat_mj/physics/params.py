"""Validated physical parameters of the parafoil–payload system.

Frames and units
----------------
Every quantity is SI: lengths [m], masses [kg], inertias [kg m^2] about the body's own centre
of mass in its own body axes, angles [rad], time [s], density [kg/m^3].  Body axes here are the
aircraft convention x forward, y right, z down (FRD); the MuJoCo model uses x forward, y left,
z up (FLU), a rotation of pi about x, so diagonal tensors are the same in both (see
``alhat_mj.physics.flight``).

Sources
-------
The default preset is the Snowflake set (Yakimenko, *Precision Aerial Delivery Systems*, AIAA
2015, ch. 5), as collected in ``docs/physics.md`` section 1.  That set is 6-DOF; its
9-DOF split (canopy / payload masses, confluence geometry, inertias) is a modelling choice made
here and documented field by field and in ``models/parafoil/README.md``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields

__all__ = ["AeroCoefficients", "ParafoilParams", "snowflake", "PRESETS"]


def _check_finite(obj) -> None:
    for f in fields(obj):
        value = getattr(obj, f.name)
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                if dataclasses.is_dataclass(v):
                    continue
                raise ValueError(f"{type(obj).__name__}.{f.name} must be a number, got {value!r}")
            if not math.isfinite(v):
                raise ValueError(f"{type(obj).__name__}.{f.name} must be finite, got {value!r}")


@dataclass(frozen=True)
class AeroCoefficients:
    """Canopy aerodynamic coefficients (paper eq. 8; Snowflake set, docs/physics.md section 1).

    Angles in [rad]; rate derivatives are per normalised rate p b/(2V), q c/(2V), r b/(2V);
    control derivatives per unit deflection (delta in [0, 1]).  With
    delta_a = delta_R - delta_L and delta_s = min(delta_L, delta_R) (paper eq. 8).
    """

    C_L0: float = 0.091
    C_La: float = 0.90
    C_Lds: float = 0.21
    #: Canopy zero-lift drag.  Snowflake's C_D0 = 0.25 is a whole-system value that already
    #: lumps lines and payload (docs/physics.md section 2); the payload's share
    #: (``ParafoilParams.payload_drag_area`` / S = 0.02) is taken out here and applied at the
    #: payload instead, so nothing is counted twice.
    C_D0: float = 0.23
    C_Da2: float = 0.12
    C_Dds: float = 0.10
    C_Yb: float = -0.23
    C_lb: float = -0.036
    C_lp: float = -0.84
    C_lr: float = -0.082
    C_lda: float = -0.0035
    C_m0: float = 0.35
    C_ma: float = -0.72
    C_mq: float = -1.49
    C_nb: float = -0.0015
    C_np: float = -0.082
    C_nr: float = -0.27
    C_nda: float = 0.0115

    def __post_init__(self) -> None:
        _check_finite(self)


@dataclass(frozen=True)
class ParafoilParams:
    """Mass, geometry and aerodynamic parameters of the 9-DOF parafoil–payload model.

    Positional geometry (confluence point C, canopy centre of mass and aerodynamic centre,
    payload centre of mass) is given as distances along the body z-axis: the canopy's centre
    of mass, aerodynamic centre and apparent-mass point coincide ``canopy_height`` [m] above
    C, straight above it (the trim property of docs/physics.md section 2), and the payload's centre
    of mass hangs ``payload_depth`` [m] below C.
    """

    #: canopy reference area S [m^2] (Snowflake)
    area: float = 1.0
    #: span b [m] (Snowflake)
    span: float = 1.35
    #: chord c [m] (Snowflake)
    chord: float = 0.75
    #: canopy thickness t [m] (Snowflake)
    thickness: float = 0.075
    #: spanwise arc height a [m] (assumed, docs/physics.md section 1)
    arc_height: float = 0.1
    #: rigging angle mu [rad] (Snowflake, -12 deg).  The coefficient set is referenced to the
    #: canopy body x-axis, which is horizontal at trim; mu only tilts the drawn canopy.
    rigging_angle: float = math.radians(-12.0)
    #: canopy fabric + lines mass [kg] (9-DOF split: about 0.27 kg/m^2 of fabric)
    canopy_mass: float = 0.27
    #: payload mass [kg] (9-DOF split: Snowflake total 2.4 kg minus the canopy)
    payload_mass: float = 2.13
    #: canopy principal inertia about its CoM [kg m^2]: a 1.35 x 0.75 m plate of 0.27 kg
    canopy_inertia: tuple[float, float, float] = (0.041, 0.0127, 0.0536)
    #: payload principal inertia about its CoM [kg m^2]: a 0.15 m cube of 2.13 kg
    payload_inertia: tuple[float, float, float] = (0.008, 0.008, 0.008)
    #: height of the canopy CoM / aerodynamic centre above C [m] (9-DOF split)
    canopy_height: float = 1.1
    #: depth of the payload CoM below C [m]; 0.15 puts the canopy 1.11 m above the system
    #: CoM, as in the Snowflake set
    payload_depth: float = 0.15
    #: payload drag area C_D S [m^2] (docs/physics.md section 1 gives 0.05 as typical; 0.02
    #: keeps the published glide, see C_D0)
    payload_drag_area: float = 0.02
    #: air density rho [kg/m^3] (sea-level ISA)
    air_density: float = 1.225
    #: gravitational acceleration [m/s^2]
    gravity: float = 9.81
    #: first-order brake servo time constant [s] (docs/physics.md section 1: 0.2–0.5 s typical)
    brake_time_constant: float = 0.3
    #: relative-yaw spring at C [N m/rad]: Slegers & Costello 2003's 0.47 for 4.7 kg, scaled
    #: by mass to 2.4 kg
    yaw_stiffness: float = 0.24
    #: relative-yaw damper at C [N m s/rad]: 0.034 for 4.7 kg, scaled by mass
    yaw_damping: float = 0.0174
    #: canopy aerodynamic coefficients
    aero: AeroCoefficients = field(default_factory=AeroCoefficients)

    _POSITIVE = (
        "area",
        "span",
        "chord",
        "thickness",
        "arc_height",
        "canopy_mass",
        "payload_mass",
        "canopy_height",
        "air_density",
        "brake_time_constant",
    )
    _NON_NEGATIVE = (
        "payload_depth",
        "payload_drag_area",
        "gravity",
        "yaw_stiffness",
        "yaw_damping",
    )

    def __post_init__(self) -> None:
        _check_finite(self)
        if not isinstance(self.aero, AeroCoefficients):
            raise ValueError(f"ParafoilParams.aero must be AeroCoefficients, got {self.aero!r}")
        for name in self._POSITIVE:
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"ParafoilParams.{name} must be > 0, got {value!r}")
        for name in self._NON_NEGATIVE:
            value = getattr(self, name)
            if value < 0:
                raise ValueError(f"ParafoilParams.{name} must be >= 0, got {value!r}")
        for name in ("canopy_inertia", "payload_inertia"):
            value = getattr(self, name)
            if len(value) != 3 or not all(v > 0 for v in value):
                raise ValueError(
                    f"ParafoilParams.{name} must be three positive principal inertias, "
                    f"got {value!r}"
                )
            a, b, c = value
            if a + b < c or b + c < a or a + c < b:
                raise ValueError(
                    f"ParafoilParams.{name} violates the triangle inequality, got {value!r}"
                )

    @property
    def total_mass(self) -> float:
        """Canopy plus payload mass [kg]."""
        return self.canopy_mass + self.payload_mass

    def replace(self, **changes) -> ParafoilParams:
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)


def snowflake() -> ParafoilParams:
    """The default Snowflake preset (docs/physics.md section 1)."""
    return ParafoilParams()


PRESETS = {"snowflake": snowflake}
