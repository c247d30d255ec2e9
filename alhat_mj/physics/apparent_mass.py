"""Apparent mass and inertia of the canopy (Lissaman & Brown 1993) and the Kirchhoff terms.

Frames and units
----------------
The tensors are diagonal in canopy body axes: M_F = diag(A, B, C) [kg] (x forward, y span,
z normal), I_F = diag(P, Q, R) [kg m^2], acting at the canopy's apparent-mass point, which here
is its centre of mass and aerodynamic centre.  Diagonal tensors are the same in FRD and FLU
axes.  The velocity terms take body-axis vectors as 3-tuples [m/s], [rad/s] and return body-axis
force [N] and moment [N m].

The equations of motion with apparent mass (Kirchhoff; Lamb, *Hydrodynamics*, section 124;
docs/physics.md section 3) for a body with air-relative velocity v and rate omega in body axes:

    force on body  = -(M_F dv/dt + omega x (M_F v))
    moment on body = -(I_F domega/dt + omega x (I_F omega) + v x (M_F v))

where d/dt differentiates body-axis components.  The acceleration parts are applied
implicitly (added to the joint-space inertia, ``alhat_mj.physics.dynamics``); the others are the
``kirchhoff_terms`` below.  These equations conserve the total kinetic energy of body and fluid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .params import ParafoilParams

__all__ = ["ApparentMass", "lissaman_brown", "kirchhoff_terms"]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ApparentMass:
    """Diagonal apparent mass [kg] and apparent inertia [kg m^2] in canopy body axes."""

    A: float
    B: float
    C: float
    P: float
    Q: float
    R: float

    @property
    def mass(self) -> Vec3:
        """diag(M_F) = (A, B, C) [kg]."""
        return (self.A, self.B, self.C)

    @property
    def inertia(self) -> Vec3:
        """diag(I_F) = (P, Q, R) [kg m^2]."""
        return (self.P, self.Q, self.R)


def lissaman_brown(span: float, chord: float, thickness: float, arc_height: float,
                   air_density: float) -> ApparentMass:
    """Apparent masses and inertias of an arched canopy (Lissaman & Brown 1993).

    Inputs in [m] and [kg/m^3].  With a* = a/b, t* = t/c, AR = b/c (docs/physics.md section 3):
    A = 0.666 (1 + 8/3 a*^2) t^2 b,  B = 0.267 (t^2 + 2 a^2 (1 - t*^2)) c,
    C = 0.785 sqrt(1 + 2 a*^2 (1 - t*^2)) AR/(1 + AR) c^2 b,
    P = 0.055 AR/(1 + AR) c^2 b^3,
    Q = 0.0308 AR/(1 + AR) [1 + pi/6 (1 + AR) AR a*^2 t*^2] c^4 b,
    R = 0.0555 (1 + 8 a*^2) t^2 b^3, all times rho.
    (Note the a*^2 in A: a propagated typo writes a*^3.)
    """
    for name, value in (("span", span), ("chord", chord), ("thickness", thickness),
                        ("arc_height", arc_height), ("air_density", air_density)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"lissaman_brown: {name} must be finite and > 0, got {value!r}")
    b, c, t, a, rho = span, chord, thickness, arc_height, air_density
    a_s = a / b
    t_s = t / c
    ar = b / c
    ar_f = ar / (1.0 + ar)
    return ApparentMass(
        A=rho * 0.666 * (1.0 + 8.0 / 3.0 * a_s ** 2) * t ** 2 * b,
        B=rho * 0.267 * (t ** 2 + 2.0 * a ** 2 * (1.0 - t_s ** 2)) * c,
        C=rho * 0.785 * math.sqrt(1.0 + 2.0 * a_s ** 2 * (1.0 - t_s ** 2)) * ar_f * c ** 2 * b,
        P=rho * 0.055 * ar_f * c ** 2 * b ** 3,
        Q=rho * 0.0308 * ar_f * (1.0 + math.pi / 6.0 * (1.0 + ar) * ar * a_s ** 2 * t_s ** 2)
        * c ** 4 * b,
        R=rho * 0.0555 * (1.0 + 8.0 * a_s ** 2) * t ** 2 * b ** 3,
    )


def of_params(params: ParafoilParams) -> ApparentMass:
    """The Lissaman–Brown tensors of a parameter set."""
    return lissaman_brown(params.span, params.chord, params.thickness, params.arc_height,
                          params.air_density)


def kirchhoff_terms(v_air: Vec3, omega: Vec3, am: ApparentMass) -> tuple[Vec3, Vec3]:
    """Velocity-dependent apparent-mass force and moment on the canopy, body axes.

    Returns (-omega x (M_F v), -omega x (I_F omega) - v x (M_F v)) for air-relative velocity
    ``v_air`` [m/s] and rate ``omega`` [rad/s] of the apparent-mass point; [N], [N m].
    """
    u, v, w = v_air
    p, q, r = omega
    pu, pv, pw = am.A * u, am.B * v, am.C * w          # M_F v
    lp, lq, lr = am.P * p, am.Q * q, am.R * r          # I_F omega
    force = (-(q * pw - r * pv), -(r * pu - p * pw), -(p * pv - q * pu))
    moment = (-(q * lr - r * lq) - (v * pw - w * pv),
              -(r * lp - p * lr) - (w * pu - u * pw),
              -(p * lq - q * lp) - (u * pv - v * pu))
    return force, moment
