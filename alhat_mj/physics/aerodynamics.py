"""Aerodynamic forces and moments of canopy and payload (paper eqs. 7–8), as plain functions.

Frames and units
----------------
All inputs and outputs are in the body's own axes in the aircraft convention x forward,
y right, z down (FRD); velocities are **air-relative** velocities of the point where the force
acts [m/s], angular rates the body's rate relative to the earth [rad/s] (a steady wind does not
rotate), forces [N] and moments [N m] about that point.  Vectors are plain 3-tuples of floats:
these functions run inside MuJoCo's passive callback at every physics step, where hand-written
scalar arithmetic is several times faster than numpy calls on 3-vectors (docs/physics.md section 4).

Conventions
-----------
* angle of attack alpha = atan2(w, u), sideslip beta = asin(v / V)  [rad];
* brakes delta_L, delta_R in [0, 1]; delta_a = delta_R - delta_L, delta_s = min(delta_L,
  delta_R) (paper eq. 8); a positive delta_a (right brake) gives a right turn through
  C_n_delta_a > 0;
* rate derivatives are normalised by b/(2V) for roll and yaw, c/(2V) for pitch (docs/physics.md
  section 1);
* the canopy's aerodynamic centre coincides with its centre of mass (x_pc = 0 in eq. 7).
"""

from __future__ import annotations

import math

from .params import ParafoilParams

__all__ = ["canopy_coefficients", "canopy_force_moment", "payload_drag", "steady_munk_moment"]

Vec3 = tuple[float, float, float]


def canopy_coefficients(alpha: float, beta: float, p_hat: float, q_hat: float, r_hat: float,
                        delta_a: float, delta_s: float, params: ParafoilParams):
    """Aerodynamic coefficients (C_L, C_D, C_Y, C_l, C_m, C_n) of the canopy.

    Paper eq. 8 with the Snowflake model form (docs/physics.md section 1):
    C_L = C_L0 + C_La alpha + C_Lds delta_s, C_D = C_D0 + C_Da2 alpha^2 + C_Dds delta_s,
    C_Y = C_Yb beta, C_l = C_lb beta + C_lp p_hat + C_lr r_hat + C_lda delta_a,
    C_m = C_m0 + C_ma alpha + C_mq q_hat, C_n = C_nb beta + C_np p_hat + C_nr r_hat
    + C_nda delta_a, with p_hat = p b/(2V), q_hat = q c/(2V), r_hat = r b/(2V).
    """
    k = params.aero
    c_l_lift = k.C_L0 + k.C_La * alpha + k.C_Lds * delta_s
    c_d = k.C_D0 + k.C_Da2 * alpha * alpha + k.C_Dds * delta_s
    c_y = k.C_Yb * beta
    c_roll = k.C_lb * beta + k.C_lp * p_hat + k.C_lr * r_hat + k.C_lda * delta_a
    c_pitch = k.C_m0 + k.C_ma * alpha + k.C_mq * q_hat
    c_yaw = k.C_nb * beta + k.C_np * p_hat + k.C_nr * r_hat + k.C_nda * delta_a
    return c_l_lift, c_d, c_y, c_roll, c_pitch, c_yaw


def canopy_force_moment(v_air: Vec3, omega: Vec3, delta_left: float, delta_right: float,
                        params: ParafoilParams) -> tuple[Vec3, Vec3]:
    """Canopy aerodynamic force [N] and moment about the aerodynamic centre [N m], FRD axes.

    ``v_air`` is the air-relative velocity of the canopy's aerodynamic centre in canopy axes
    [m/s]; ``omega`` the canopy's angular rate (p, q, r) in canopy axes [rad/s].
    Force: paper eq. 7, F = qbar S [C_X, C_Y, C_Z] with eq. 8's rotation of lift and drag into
    body axes, C_X = (-u C_D + w C_L)/V, C_Z = (-w C_D - u C_L)/V.  Moment: qbar S [b C_l,
    c C_m, b C_n].  Zero airspeed gives zero force and moment.
    """
    u, v, w = v_air
    speed_sq = u * u + v * v + w * w
    if speed_sq < 1e-18:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    speed = math.sqrt(speed_sq)
    b = params.span
    c = params.chord
    alpha = math.atan2(w, u)
    s = v / speed
    beta = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    half_b_over_v = 0.5 * b / speed
    p, q, r = omega
    delta_a = delta_right - delta_left
    delta_s = delta_left if delta_left < delta_right else delta_right
    c_lift, c_drag, c_y, c_roll, c_pitch, c_yaw = canopy_coefficients(
        alpha, beta, p * half_b_over_v, q * 0.5 * c / speed, r * half_b_over_v,
        delta_a, delta_s, params)
    qs = 0.5 * params.air_density * speed_sq * params.area
    inv_v = 1.0 / speed
    force = (qs * (-u * c_drag + w * c_lift) * inv_v,
             qs * c_y,
             qs * (-w * c_drag - u * c_lift) * inv_v)
    moment = (qs * b * c_roll, qs * c * c_pitch, qs * b * c_yaw)
    return force, moment


def steady_munk_moment(v_air: Vec3, apparent_mass: Vec3) -> Vec3:
    """The steady potential-flow (Munk) moment -v x (M_F v) on the canopy [N m], body axes.

    ``apparent_mass`` is the diagonal (A, B, C) of M_F [kg].  The Kirchhoff equations of the
    apparent-mass model (``alhat_mj.physics.apparent_mass``) contain this moment; the Snowflake
    coefficients were identified in steady flight, so their C_m already holds it (docs/physics.md
    section 2: the Yakimenko-form set has no steady Munk term).  The engines therefore add
    ``-steady_munk_moment`` to the canopy's aerodynamic moment, which cancels the term in
    flight while the apparent-mass model on its own stays energy-conserving.
    """
    u, v, w = v_air
    ma, mb, mc = apparent_mass
    pu, pv, pw = ma * u, mb * v, mc * w
    return (-(v * pw - w * pv), -(w * pu - u * pw), -(u * pv - v * pu))


def payload_drag(v_air: Vec3, params: ParafoilParams) -> Vec3:
    """Payload drag force [N] at the payload centre of mass, in the axes ``v_air`` is given in.

    Paper eq. 7 with the sign that opposes motion: F = -1/2 rho |v| (C_D S)_B v, where
    ``v_air`` is the payload's air-relative velocity [m/s].
    """
    u, v, w = v_air
    k = -0.5 * params.air_density * params.payload_drag_area * math.sqrt(u * u + v * v + w * w)
    return (k * u, k * v, k * w)
