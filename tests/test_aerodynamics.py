"""Analytic checks of the aerodynamic and apparent-mass functions (no MuJoCo)."""

import math

import numpy as np
import pytest

from alhat_mj.physics.aerodynamics import canopy_force_moment, payload_drag, steady_munk_moment
from alhat_mj.physics.apparent_mass import ApparentMass, kirchhoff_terms, lissaman_brown, of_params
from alhat_mj.physics.params import ParafoilParams

P = ParafoilParams()


def test_zero_airspeed_gives_zero():
    f, m = canopy_force_moment((0.0, 0.0, 0.0), (0.1, 0.2, 0.3), 0.5, 0.2, P)
    assert f == (0.0, 0.0, 0.0) and m == (0.0, 0.0, 0.0)
    assert payload_drag((0.0, 0.0, 0.0), P) == (0.0, 0.0, 0.0)


def test_pure_headwind_drag_and_lift():
    """alpha = 0: drag along -x, lift along -z (up, FRD), values by hand from eq. 7-8."""
    v = 8.0
    f, m = canopy_force_moment((v, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, P)
    q = 0.5 * P.air_density * v * v * P.area
    assert f[0] == pytest.approx(-q * P.aero.C_D0)
    assert f[1] == pytest.approx(0.0)
    assert f[2] == pytest.approx(-q * P.aero.C_L0)
    assert m[0] == pytest.approx(0.0) and m[2] == pytest.approx(0.0)
    assert m[1] == pytest.approx(q * P.chord * P.aero.C_m0)


def test_hand_computed_general_case():
    u, v, w = 6.5, 0.8, 3.2
    p, q, r = 0.1, -0.2, 0.3
    dl, dr = 0.2, 0.7
    f, m = canopy_force_moment((u, v, w), (p, q, r), dl, dr, P)
    k = P.aero
    V = math.sqrt(u * u + v * v + w * w)
    alpha, beta = math.atan2(w, u), math.asin(v / V)
    da, ds = dr - dl, min(dl, dr)
    cl = k.C_L0 + k.C_La * alpha + k.C_Lds * ds
    cd = k.C_D0 + k.C_Da2 * alpha ** 2 + k.C_Dds * ds
    qs = 0.5 * P.air_density * V * V * P.area
    b, c = P.span, P.chord
    assert f[0] == pytest.approx(qs * (-u * cd + w * cl) / V)
    assert f[2] == pytest.approx(qs * (-w * cd - u * cl) / V)
    assert f[1] == pytest.approx(qs * k.C_Yb * beta)
    cn = k.C_nb * beta + b / (2 * V) * (k.C_np * p + k.C_nr * r) + k.C_nda * da
    cm = k.C_m0 + k.C_ma * alpha + c / (2 * V) * k.C_mq * q
    cr = k.C_lb * beta + b / (2 * V) * (k.C_lp * p + k.C_lr * r) + k.C_lda * da
    assert m == pytest.approx((qs * b * cr, qs * c * cm, qs * b * cn))
    # eq. 8 rotates by the x-z airspeed over |v|: drag along it, lift perpendicular
    uw = math.hypot(u, w)
    assert -(f[0] * u + f[2] * w) / uw == pytest.approx(qs * cd * uw / V)
    assert (f[0] * w - f[2] * u) / uw == pytest.approx(qs * cl * uw / V)


def test_right_brake_yaws_right():
    _, m_r = canopy_force_moment((7.0, 0.0, 3.5), (0.0, 0.0, 0.0), 0.0, 1.0, P)
    _, m_l = canopy_force_moment((7.0, 0.0, 3.5), (0.0, 0.0, 0.0), 1.0, 0.0, P)
    assert m_r[2] > 0 > m_l[2]            # FRD: positive yaw moment = nose right
    assert m_r[2] == pytest.approx(-m_l[2])


def test_symmetric_brakes_no_lateral_terms():
    f, m = canopy_force_moment((7.0, 0.0, 3.5), (0.0, 0.0, 0.0), 0.4, 0.4, P)
    assert f[1] == 0.0 and m[0] == 0.0 and m[2] == 0.0


def test_payload_drag_opposes_velocity():
    v = (3.0, -4.0, 12.0)
    f = payload_drag(v, P)
    speed = 13.0
    assert np.linalg.norm(f) == pytest.approx(0.5 * P.air_density * P.payload_drag_area * speed**2)
    assert np.dot(f, v) == pytest.approx(-np.linalg.norm(f) * speed)


def test_kirchhoff_terms_do_no_work():
    """omega . M + v . F = 0 for the velocity terms: they conserve kinetic energy."""
    rng = np.random.default_rng(0)
    am = of_params(P)
    for _ in range(20):
        v, w = rng.normal(size=3) * 5, rng.normal(size=3)
        f, m = kirchhoff_terms(tuple(v), tuple(w), am)
        scale = np.linalg.norm(f) * 5 + np.linalg.norm(m)
        assert abs(np.dot(v, f) + np.dot(w, m)) < 1e-12 * max(1.0, scale)


def test_steady_munk_moment_matches_kirchhoff_part():
    am = of_params(P)
    v = (7.0, 0.5, 3.5)
    _, m_k = kirchhoff_terms(v, (0.0, 0.0, 0.0), am)
    assert steady_munk_moment(v, am.mass) == pytest.approx(m_k)


def test_lissaman_brown_heavy_parafoil():
    """Published apparent masses of the 1555 kg / 100 m^2 heavy-parafoil code
    (github.com/Ceaser626/Parafoil_sim, src/six_dof_parafoil.cpp: b 14.3, c 5.8, t 0.87,
    a 2.16 m, rho 1.225; m_a = diag(9.39, 18.75, 336.64) kg, J_a = diag(4.72e3, 4.4e2, 1.8e2)
    kg m^2).  Within 1%, or within the rounding of the published value where it is printed
    to two significant figures (Q, R: +-5 in the last digit is 1.1-2.8%)."""
    am = lissaman_brown(14.3, 5.8, 0.87, 2.16, 1.225)
    published = dict(
        A=(9.39, 0.0),
        B=(18.75, 0.0),
        C=(336.64, 0.0),
        P=(4.72e3, 0.0),
        Q=(4.4e2, 5.0),
        R=(1.8e2, 5.0),
    )
    for name, (value, half_unit) in published.items():
        got = getattr(am, name)
        assert abs(got - value) <= max(0.01 * value, half_unit), (name, got, value)
    # the a*^3 typo would give A = 8.91 kg: 5% off
    assert abs(am.A - 8.91) > 0.03 * 8.91


def test_lissaman_brown_snowflake():
    """docs/physics.md section 3 (derived): A 0.0063, B 0.0062, C 0.472 kg; P 0.060, Q 0.0104,
    R 0.00098 kg m^2."""
    am = of_params(P)
    expected = ApparentMass(A=0.0063, B=0.0062, C=0.472, P=0.060, Q=0.0104, R=0.00098)
    for name in "ABCPQR":
        assert getattr(am, name) == pytest.approx(getattr(expected, name), rel=0.02), name
    # heave apparent mass is several times the canopy's own mass (docs/physics.md section 3)
    assert am.C > 1.5 * P.canopy_mass


def test_lissaman_brown_refuses_bad_geometry():
    with pytest.raises(ValueError, match="thickness.*-0.1"):
        lissaman_brown(1.35, 0.75, -0.1, 0.1, 1.225)
