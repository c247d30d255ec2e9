"""Parameter validation: bad input is refused at construction, naming the field and value."""

import math

import pytest

from alhat_mj.physics import FlightConfig
from alhat_mj.physics.params import AeroCoefficients, ParafoilParams


@pytest.mark.parametrize("field", ["canopy_mass", "payload_mass", "area", "span", "chord",
                                   "air_density", "brake_time_constant", "thickness"])
@pytest.mark.parametrize("value", [0.0, -1.5])
def test_non_positive_refused(field, value):
    with pytest.raises(ValueError, match=rf"{field}.*{value}"):
        ParafoilParams(**{field: value})


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", ["payload_mass", "yaw_damping", "rigging_angle"])
def test_non_finite_refused(field, value):
    with pytest.raises(ValueError, match=rf"{field}.*finite.*{value}"):
        ParafoilParams(**{field: value})


def test_non_finite_coefficient_refused():
    with pytest.raises(ValueError, match=r"C_nda.*nan"):
        AeroCoefficients(C_nda=math.nan)


def test_bad_inertia_refused():
    with pytest.raises(ValueError, match="canopy_inertia"):
        ParafoilParams(canopy_inertia=(0.1, 0.1, -0.1))
    with pytest.raises(ValueError, match="triangle"):
        ParafoilParams(payload_inertia=(0.01, 0.01, 1.0))


def test_defaults_are_snowflake():
    p = ParafoilParams()
    assert p.total_mass == pytest.approx(2.4)
    assert p.area == 1.0 and p.span == 1.35 and p.chord == 0.75
    # the payload drag taken out of the whole-system C_D0 = 0.25 (no double counting)
    assert p.aero.C_D0 + p.payload_drag_area / p.area == pytest.approx(0.25)
    # canopy aerodynamic centre 1.11 m above the system centre of mass (Snowflake set)
    cg = (p.canopy_mass * p.canopy_height - p.payload_mass * p.payload_depth) / p.total_mass
    assert p.canopy_height - cg == pytest.approx(1.11, abs=0.01)


@pytest.mark.parametrize("kwargs, match", [
    (dict(timestep=0.0), "timestep"), (dict(timestep=-0.01), "timestep"),
    (dict(timestep=math.nan), "timestep"), (dict(integrator="leapfrog"), "integrator"),
    (dict(wind=(1.0, math.inf, 0.0)), "wind"), (dict(wind=(1.0, 2.0)), "wind"),
])
def test_flight_config_refuses(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FlightConfig(**kwargs)
