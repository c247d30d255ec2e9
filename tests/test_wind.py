"""The wind field (alhat_mj.physics.wind) and both engines flying it: shear, Dryden
turbulence statistics, the 1 - cos gust, bad input, cross-engine agreement, invariance of the
air-relative flight under a steady wind, timestep convergence."""

import math

import numpy as np
import pytest

from alhat_mj.physics import FlightConfig, FlightModel, ReferenceModel
from alhat_mj.physics.glide import fly, glide, make_engine, schedule_function
from alhat_mj.physics.wind import TURBULENCE_W20, WindField, dryden_scales, stationary_covariance


@pytest.mark.parametrize("changes, name", [
    (dict(speed=-1.0), "speed"), (dict(speed=math.nan), "speed"),
    (dict(direction=math.inf), "direction"), (dict(shear="cubic"), "shear"),
    (dict(shear_exponent=1.5), "shear_exponent"), (dict(reference_height=0.0), "reference_height"),
    (dict(roughness_length=20.0), "roughness_length"),
    (dict(turbulence_w20=-2.0), "turbulence_w20"),
    (dict(turbulence_seed=-1), "turbulence_seed"), (dict(turbulence_seed=1.5), "turbulence_seed"),
    (dict(steady=(1.0, 2.0)), "steady"), (dict(gust_amplitude=(0.0, 1.0, math.nan)), "gust"),
    (dict(gust_amplitude=(0.0, 2.0, 0.0)), "gust_duration"), (dict(airspeed=0.0), "airspeed"),
    (dict(sink_rate=-3.0), "sink_rate"),
])
def test_bad_wind_parameters_name_the_field_and_value(changes, name):
    with pytest.raises(ValueError, match=name):
        WindField(**changes)
    with pytest.raises(ValueError, match="unknown wind parameter.*known"):
        WindField.from_dict({"speeed": 3.0})


def test_shear_profiles_and_their_gradient():
    power = WindField(speed=4.0, direction=90.0, shear="power", shear_exponent=0.2)
    assert power.velocity(0.0, 10.0) == pytest.approx((0.0, 4.0, 0.0), abs=1e-12)
    assert power.velocity(0.0, 40.0)[1] == pytest.approx(4.0 * 4.0 ** 0.2)
    log = WindField(speed=4.0, shear="log", roughness_length=0.05)
    assert log.velocity(0.0, 10.0)[0] == pytest.approx(4.0)
    assert log.velocity(0.0, 0.04) == (0.0, 0.0, 0.0)          # no wind below z0
    assert WindField(speed=4.0, shear="none").velocity(0.0, 0.01)[0] == 4.0
    for field in (power, log):          # dW/dt along a point sinking at 3 m/s = dW/dz * vz
        for z in (0.5, 3.0, 60.0):
            rate = field.velocity_and_rate(0.0, z, -3.0)[3:]
            dz = 1e-6
            fd = (np.subtract(field.velocity(0.0, z + dz), field.velocity(0.0, z - dz))
                  / (2 * dz) * -3.0)
            np.testing.assert_allclose(rate, fd, rtol=1e-5, atol=1e-9)


def test_the_mean_vector_is_the_wind_at_the_reference_height():
    """WindField.mean_vector: the steady vector plus speed towards direction, which is the
    field's velocity at the reference height without turbulence or gusts (shear factor 1)."""
    wind = WindField(steady=(0.5, 0.0, 0.0), speed=3.0, direction=90.0, shear="log")
    assert wind.mean_vector == pytest.approx((0.5, 3.0, 0.0))
    assert wind.velocity(0.0, wind.reference_height) == pytest.approx(wind.mean_vector)
    assert wind.velocity(0.0, 2.0)[1] < 3.0                   # sheared below it
    assert WindField().mean_vector == (0.0, 0.0, 0.0)


def test_dryden_filter_covariance_solves_the_lyapunov_equation():
    for tau in (0.4, 2.0, 30.0):
        a = np.array([[0.0, 1.0], [-1.0 / tau ** 2, -2.0 / tau]])
        b = np.array([0.0, 1.0 / tau ** 2])
        p = np.diag(stationary_covariance(tau))
        np.testing.assert_allclose(a @ p + p @ a.T + np.outer(b, b), 0.0, atol=1e-12)


def test_dryden_turbulence_has_the_mil_spectra_statistics():
    """At a constant height: each component's variance is sigma^2 (MIL-HDBK-1797 scales) and
    its autocorrelation at lag L/V is the Dryden one: e^-1 (u), e^-1 / 2 (v, w)."""
    height, w20, v_air, dt = 10.0, TURBULENCE_W20["moderate"], 8.0, 0.1
    field = WindField(turbulence_w20=w20, start_height=height, sink_rate=0.0,
                      turbulence_duration=30_000.0, airspeed=v_air, turbulence_dt=dt)
    _, g = field.turbulence_series()
    l_uv, l_w, s_uv, s_w = dryden_scales(height, w20)
    assert s_w == pytest.approx(0.1 * w20) and l_w == pytest.approx(height)
    for comp, length, sigma, shape in ((0, l_uv, s_uv, 1.0), (1, l_uv, s_uv, 0.5),
                                       (2, l_w, s_w, 0.5)):
        x = g[:, comp]
        assert x.std() == pytest.approx(sigma, rel=0.05), comp
        lag = int(round(length / v_air / dt))
        r = np.mean(x[:-lag] * x[lag:]) / x.var()
        s = lag * dt * v_air / length
        expected = math.exp(-s) * (1.0 if shape == 1.0 else 1.0 - s / 2.0)
        assert r == pytest.approx(expected, abs=0.05), comp


def test_turbulence_is_seeded_and_follows_the_nominal_descent():
    a = WindField(turbulence_w20=7.7, turbulence_seed=4)
    assert np.array_equal(a.turbulence_series()[1], WindField(turbulence_w20=7.7,
                                                              turbulence_seed=4)
                          .turbulence_series()[1])
    assert not np.array_equal(a.turbulence_series()[1],
                              WindField(turbulence_w20=7.7, turbulence_seed=5)
                              .turbulence_series()[1])
    # between grid points the field is the linear interpolation, its rate the slope
    t, g = a.turbulence_series()
    mid = a.velocity_and_rate(t[7] + 0.25 * (t[8] - t[7]), 80.0, 0.0)
    np.testing.assert_allclose(mid[:3], g[7] + 0.25 * (g[8] - g[7]), atol=1e-12)
    np.testing.assert_allclose(mid[3:], (g[8] - g[7]) / (t[8] - t[7]), atol=1e-12)
    assert WindField().turbulence_series()[1].shape == (0, 3)


def test_one_minus_cosine_gust():
    gust = WindField(gust_amplitude=(0.0, 3.0, -1.0), gust_start=10.0, gust_duration=4.0)
    assert gust.velocity(9.9, 50.0) == (0.0, 0.0, 0.0)
    assert gust.velocity(12.0, 50.0) == pytest.approx((0.0, 3.0, -1.0))      # the peak
    assert gust.velocity(14.1, 50.0) == (0.0, 0.0, 0.0)
    rate = gust.velocity_and_rate(11.0, 50.0, 0.0)[3:]
    fd = np.subtract(gust.velocity(11.0 + 1e-6, 50.0), gust.velocity(11.0 - 1e-6, 50.0)) / 2e-6
    np.testing.assert_allclose(rate, fd, rtol=1e-6)


def test_a_steady_wind_only_translates_the_calm_flight():
    """Both engines, started with the same air-relative state: the flight in a steady uniform
    wind is the calm one seen from the moving air (air velocities equal, the track the calm
    track plus W t); ``glide``'s air-relative figures then hold in the wind too."""
    wind = np.array([2.0, -1.0, 0.0])
    schedule = schedule_function()
    for engine in (0, 1):
        calm = _engines((0.0, 0.0, 0.0), 0.02)[engine]
        sim, ref = _engines(tuple(wind), 0.02, shift=wind)
        windy = (sim, ref)[engine]
        a, b = fly(calm, 12.0, schedule), fly(windy, 12.0, schedule)
        np.testing.assert_allclose(b["air_velocity"], a["air_velocity"], atol=1e-9)
        np.testing.assert_allclose(b["position"] - a["position"], a["t"][:, None] * wind,
                                   atol=1e-8)
        np.testing.assert_allclose(b["alpha"], a["alpha"], atol=1e-10)
    calm, windy = glide((0.0, 0.5), duration=40.0)[0], glide((0.0, 0.5), duration=40.0,
                                                             wind=tuple(wind))[0]
    for name in ("horizontal_airspeed", "sink_rate", "glide_ratio", "turn_rate"):
        assert getattr(windy, name) == pytest.approx(getattr(calm, name), rel=1e-5), name
    assert windy.horizontal_speed != pytest.approx(calm.horizontal_speed, rel=1e-2)


def _engines(wind, timestep, altitude=None, shift=None):
    """Both engines at the trim state (at ``altitude``; ground velocity + ``shift``)."""
    cfg = FlightConfig(scene=False, wind=wind, timestep=timestep)
    sim = FlightModel(config=cfg)
    if altitude is not None:
        sim.reset(altitude=altitude)
    if shift is not None:
        sim.data.qvel[0:3] += shift
        sim._forward()
    ref = ReferenceModel(sim.params, cfg)
    ref.set_state_from_mujoco(sim.data.qpos, sim.data.qvel, sim.data.act)
    return sim, ref


TURBULENT = WindField(speed=4.0, direction=45.0, shear="log", turbulence_w20=15.4,
                      turbulence_seed=3, gust_amplitude=(0.0, 2.0, 0.5), gust_start=3.0,
                      gust_duration=3.0)


def test_engines_agree_in_shear_turbulence_and_gust():
    """The same seeded gust history flown by both engines: the confluence-point gap is
    integration error (it falls by about 16 when the step halves, RK4) and sub-millimetre.
    The flight starts 30 m up, where the shear is strong."""
    gaps = []
    for dt in (0.02, 0.01):
        tracks = [fly(e, 8.0, schedule_function()) for e in _engines(TURBULENT, dt, 30.0)]
        gaps.append(np.abs(tracks[0]["position"] - tracks[1]["position"]).max())
    assert gaps[1] < 1e-4 and gaps[0] / gaps[1] > 6, gaps
    # the wind did act: the flight differs from the calm one by metres
    calm = fly(_engines((0.0, 0.0, 0.0), 0.02, 30.0)[0], 8.0, schedule_function())
    assert np.abs(calm["position"] - tracks[0]["position"]).max() > 5.0


def test_timestep_convergence_in_turbulence():
    """A 20 s manoeuvring flight through shear, turbulence and a gust ends within 0.1 m of the
    same flight at a quarter of the step."""
    ends = [fly(make_engine("mujoco", config=FlightConfig(scene=False, wind=TURBULENT,
                                                          timestep=dt)),
                20.0, schedule_function())["position"][-1] for dt in (0.02, 0.005)]
    assert np.linalg.norm(ends[0] - ends[1]) < 0.1


def test_is_calm_means_no_air_motion_of_any_kind():
    assert WindField().is_calm
    assert not WindField(steady=(0.0, 0.5, 0.0)).is_calm
    assert not WindField(speed=1.0).is_calm
    assert not WindField(turbulence_w20=1.0, turbulence_seed=1).is_calm
    assert not WindField(gust_amplitude=(1.0, 0.0, 0.0), gust_start=1.0,
                         gust_duration=2.0).is_calm
