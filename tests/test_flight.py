"""The MuJoCo flight model: published glide figures, turns, apparent mass, energy, stability,
bad input and divergence."""

import math

import mujoco
import numpy as np
import pytest

from alhat_mj.physics import callbacks, names
from alhat_mj.physics.aerodynamics import canopy_force_moment, payload_drag
from alhat_mj.physics.apparent_mass import of_params
from alhat_mj.physics.flight import FLIP, FlightModel
from alhat_mj.physics.glide import glide
from alhat_mj.physics.model import FlightConfig, SimulationDivergedError, build_model
from alhat_mj.physics.params import ParafoilParams
from alhat_mj.physics.trim import find_trim
from alhat_mj.physics.wind import WindField


@pytest.fixture(scope="module")
def straight():
    return glide((0.0, 0.0), duration=60.0)[0]


def test_published_straight_glide(straight):
    """Snowflake: 7.2 m/s, 3.66 m/s sink, glide 2:1 (docs/physics.md section 2)."""
    assert straight.horizontal_speed == pytest.approx(7.2, abs=0.7)
    assert straight.sink_rate == pytest.approx(3.66, abs=0.4)
    assert 1.7 <= straight.glide_ratio <= 2.3
    assert abs(straight.turn_rate) < 0.01 and straight.turn_radius is None
    # trim angle of attack near C_m0 / |C_ma| = 27.9 deg, canopy axis about horizontal
    assert straight.angle_of_attack == pytest.approx(27.9, abs=2.0)


def test_full_right_brake_turns_right_within_published_radius():
    right = glide((0.0, 1.0), duration=60.0)[0]
    left = glide((1.0, 0.0), duration=60.0)[0]
    assert right.turn_rate > 0 > left.turn_rate
    assert right.turn_radius == pytest.approx(15.2, rel=0.35)
    assert right.turn_radius == pytest.approx(left.turn_radius, rel=1e-6)
    # clockwise seen from above: the track curves to world -y (world y is to the left)
    assert right.final_position[1] != left.final_position[1]


def test_brakes_slow_the_glide(straight):
    braked = glide((0.5, 0.5), duration=60.0)[0]
    assert braked.horizontal_speed < straight.horizontal_speed
    assert braked.turn_radius is None


def test_wind_drifts_ground_track_not_airspeed(straight):
    windy = glide((0.0, 0.0), duration=60.0, wind=(-3.0, 0.0, 0.0))[0]
    assert windy.horizontal_airspeed == pytest.approx(straight.horizontal_airspeed, rel=1e-6)
    assert windy.horizontal_speed == pytest.approx(straight.horizontal_speed - 3.0, rel=1e-3)


def test_mjcf_defaults_match_params():
    """The MJCF stands alone as the default preset: its masses equal ParafoilParams()."""
    raw = mujoco.MjModel.from_xml_path(str(names.SCENE_XML))
    built = build_model(ParafoilParams(), FlightConfig())
    for field in ("body_mass", "body_inertia", "body_ipos", "site_pos", "actuator_dynprm",
                  "key_qpos", "key_qvel"):
        np.testing.assert_allclose(getattr(raw, field), getattr(built, field), atol=1e-9,
                                   err_msg=field)
    assert raw.opt.timestep == built.opt.timestep


def test_trim_keyframe_is_current():
    """The stored keyframe is the settled glide of the default parameters (`alhat trim --write`)."""
    qpos, qvel, _ = find_trim()
    m = mujoco.MjModel.from_xml_path(str(names.PARAFOIL_XML))
    key = m.key(names.TRIM_KEY)
    np.testing.assert_allclose(key.qvel, qvel, atol=1e-4)
    np.testing.assert_allclose(key.qpos, qpos, atol=1e-5)


def _random_state(sim, rng):
    d = sim.data
    q = rng.normal(size=4)
    d.qpos[3:7] = q / np.linalg.norm(q)
    q = rng.normal(size=4) * [1, 0.2, 0.2, 0.5]
    d.qpos[7:11] = q / np.linalg.norm(q)
    d.qvel[:] = rng.normal(size=9) * [4, 4, 2, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5] + [
        6,
        0,
        -3,
        0,
        0,
        0,
        0,
        0,
        0,
    ]
    d.act[:] = rng.uniform(size=2)


def test_implicit_apparent_mass_equals_jacobian_formula():
    """d.M after the callback = rigid M + J^T A J, J the 6 x nv Jacobian of the apparent-mass
    point in canopy axes (docs/physics.md section 4)."""
    rng = np.random.default_rng(1)
    sim = FlightModel()
    rigid = FlightModel(config=FlightConfig(apparent_mass=False))
    m = sim.model
    for _ in range(5):
        _random_state(sim, rng)
        rigid.data.qpos[:] = sim.data.qpos
        rigid.data.qvel[:] = sim.data.qvel
        sim._forward()
        rigid._forward()
        full_m = np.zeros((m.nv, m.nv))
        full_r = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, sim.data, full_m)
        mujoco.mj_fullM(m, rigid.data, full_r)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        site = m.site(names.CANOPY_AC_SITE).id
        mujoco.mj_jacSite(m, sim.data, jp, jr, site)
        rot = sim.canopy_rotation
        am = of_params(sim.params)
        jl = rot.T @ jp
        jw = rot.T @ jr
        expected = full_r + jl.T @ np.diag(am.mass) @ jl + jw.T @ np.diag(am.inertia) @ jw
        np.testing.assert_allclose(full_m, expected, atol=1e-12)
        # and the factorisation was redone: qacc solves the modified system
        rhs = sim.data.qfrc_smooth + sim.data.qfrc_constraint
        np.testing.assert_allclose(full_m @ sim.data.qacc, rhs, atol=1e-9)


def test_no_double_addition_when_passive_stage_reruns():
    sim = FlightModel()
    rng = np.random.default_rng(2)
    _random_state(sim, rng)
    sim._forward()
    m_once = sim.data.M.copy()
    qacc_once = sim.data.qacc.copy()
    with callbacks.installed():
        mujoco.mj_forwardSkip(sim.model, sim.data, mujoco.mjtStage.mjSTAGE_POS, 0)
    np.testing.assert_array_equal(sim.data.M, m_once)
    np.testing.assert_allclose(sim.data.qacc, qacc_once, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("wind", [
    (1.5, -2.0, 0.3),
    # sheared near the ground and turbulent: canopy and payload each see the wind at their own
    # height (turbulence at t = 0)
    WindField(speed=6.0, direction=120.0, shear="log", turbulence_w20=15.4, turbulence_seed=2)])
def test_generalised_forces_equal_mj_applyFT(wind):
    """Aerodynamic and payload forces mapped by hand equal MuJoCo's own mj_applyFT."""
    rng = np.random.default_rng(3)
    cfg = FlightConfig(apparent_mass=False, yaw_joint=False, gravity=False, wind=wind)
    sim = FlightModel(config=cfg)
    m, d = sim.model, sim.data
    for _ in range(5):
        _random_state(sim, rng)
        d.qpos[2] = rng.uniform(0.5, 12.0)          # strong shear between canopy and payload
        sim._forward()
        ours = d.qfrc_passive.copy()
        # the same forces, computed from site velocities and applied with mj_applyFT
        vel = np.zeros(6)
        expected = np.zeros(m.nv)
        ac, pl = m.site(names.CANOPY_AC_SITE).id, m.site(names.PAYLOAD_CM_SITE).id
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, ac, vel, 1)
        rp = sim.canopy_rotation
        wind = sim.wind_at(d.site_xpos[ac])
        v_air = vel[3:] - rp.T @ wind
        f, mom = canopy_force_moment(
            tuple(FLIP @ v_air), tuple(FLIP @ vel[:3]), d.act[0], d.act[1], sim.params
        )
        mujoco.mj_applyFT(
            m,
            d,
            rp @ FLIP @ np.array(f),
            rp @ FLIP @ np.array(mom),
            d.site_xpos[ac],
            m.body(names.CANOPY).id,
            expected,
        )
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, pl, vel, 1)
        rb = sim.payload_rotation
        wind = sim.wind_at(d.site_xpos[pl])
        fb = np.array(payload_drag(tuple(vel[3:] - rb.T @ wind), sim.params))
        mujoco.mj_applyFT(
            m, d, rb @ fb, np.zeros(3), d.site_xpos[pl], m.body(names.PAYLOAD).id, expected
        )
        np.testing.assert_allclose(ours, expected, atol=1e-10)


def test_energy_conserved_by_apparent_mass_scheme():
    """No gravity, aerodynamics or joint spring/damper, initial rates given: kinetic energy of
    bodies + apparent mass stays within 1e-5 over 10 s with RK4 (at dt = 5 ms; the error is
    integration error: it falls at least 4x when dt halves)."""
    from alhat_mj.validation import energy_drift  # the figure `alhat validate` reports

    d5 = energy_drift(0.005)
    assert d5 < 1e-5
    assert energy_drift(0.0025) < d5 / 4


def test_energy_not_conserved_without_transport_term():
    """The check above can fail: remove the transport term -A c and the energy drifts."""
    cfg = FlightConfig(
        scene=False, gravity=False, aerodynamics=False, yaw_joint=False, timestep=0.005
    )
    sim = FlightModel(config=cfg)
    dyn = sim._dynamics

    def without_transport(m, d):
        dyn(m, d)
        rot = d.xmat[dyn.canopy_id].reshape(3, 3)
        v_c = rot.T @ d.qvel[0:3]  # velocity of C, canopy axes
        t = np.array(dyn.am.mass) * np.cross(d.qvel[3:6], v_c)  # the transport force
        d.qfrc_passive[0:3] -= rot @ t
        d.qfrc_passive[3:6] -= np.cross([0.0, 0.0, dyn.h], t)

    callbacks.register(sim.data, without_transport)
    sim.data.qvel[:] = [3, -1, 2, 0.8, -0.5, 1.2, 0.6, 0.9, -0.7]
    sim._forward()
    e0 = sim.kinetic_energy()
    sim.step(2000)
    assert abs(sim.kinetic_energy() / e0 - 1) > 1e-3


@pytest.mark.parametrize("scale", [1.0, 2.0, 0.5])
def test_random_brakes_60s_stable(scale):
    dt = FlightConfig().timestep * scale
    sim = FlightModel(config=FlightConfig(timestep=dt))
    rng = np.random.default_rng(4)
    per_cmd = int(round(0.5 / dt))
    z0 = sim.confluence_position[2]
    for _ in range(120):
        sim.set_brakes(*rng.uniform(0, 1, size=2))
        sim.step(per_cmd)  # raises on any MuJoCo warning or non-finite state
        v = np.linalg.norm(sim.canopy_air_velocity())
        assert 3.0 < v < 15.0
    assert np.isfinite(sim.data.qpos).all() and np.isfinite(sim.data.qvel).all()
    assert all(sim.data.warning[i].number == 0 for i in range(mujoco.mjtWarning.mjNWARNING))
    assert z0 - sim.confluence_position[2] > 150.0


@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_brake_commands_clipped_and_lagged(integrator):
    sim = FlightModel(config=FlightConfig(integrator=integrator))
    sim.set_brakes(-3.0, 7.0)
    np.testing.assert_array_equal(sim.brake_command, [0.0, 1.0])
    tau = sim.params.brake_time_constant
    sim.step(int(round(tau / sim.config.timestep)))
    # first-order lag: 1 - e^-1 of the way after one time constant
    assert sim.brake_deflection[1] == pytest.approx(1 - math.exp(-1), abs=1e-4)
    assert sim.brake_deflection[0] == 0.0


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_brake_command_refused(bad):
    sim = FlightModel()
    with pytest.raises(ValueError, match="finite"):
        sim.set_brakes(0.0, bad)


def test_divergence_raises_with_time_and_quantity():
    sim = FlightModel()
    sim.step(20)
    t = f"{sim.time:.3f}".replace(".", r"\.")
    sim.data.qvel[4] = math.nan
    with pytest.raises(
        SimulationDivergedError, match=rf"BADQVEL.*qvel\[4\], canopy rate about its y.*t={t}"
    ):
        sim.step(1)
    sim.reset()
    sim.data.qpos[0] = math.nan
    with pytest.raises(
        SimulationDivergedError, match=r"BADQPOS.*qpos\[0\], position of C, world x.*t=0\.000"
    ):
        sim.step(1)


def test_divergence_in_a_long_step_names_the_step_and_stops_there(capfd, monkeypatch):
    """500 steps from t = 2 s whose state is broken at t = 3 s: the error names the step from
    3 s (not the batch's start), and MuJoCo warns once, not at every later step."""
    import mujoco

    sim = FlightModel()
    sim.step(100)
    t_bad = sim.time + 1.0
    real = mujoco.mj_step

    def breaking_step(m, d, nstep=1):
        for _ in range(nstep):
            if abs(d.time - t_bad) < 1e-9:
                d.qvel[4] = math.nan
            real(m, d)

    monkeypatch.setattr(mujoco, "mj_step", breaking_step)
    t = f"{t_bad:.3f}".replace(".", r"\.")
    with pytest.raises(SimulationDivergedError, match=rf"in the step from t={t} s"):
        sim.step(500)
    assert capfd.readouterr().out.count("WARNING") <= 1


def test_timestep_convergence():
    """The default RK4 step is accurate: a 40 s manoeuvring flight ends within 0.5 m of the
    same flight at an eighth of the step, and the steady turn figures agree to 1e-6."""
    from alhat_mj.physics.glide import DEMO_SCHEDULE, fly, make_engine, schedule_function

    dt = FlightConfig().timestep
    tracks = [
        fly(
            make_engine("mujoco", config=FlightConfig(scene=False, timestep=step)),
            40.0,
            schedule_function(DEMO_SCHEDULE),
        )
        for step in (dt, dt / 8)
    ]
    assert np.linalg.norm(tracks[0]["position"][-1] - tracks[1]["position"][-1]) < 0.5
    coarse, fine = (glide((0.0, 1.0), duration=30.0, timestep=step)[0] for step in (dt, dt / 8))
    assert coarse.turn_rate == pytest.approx(fine.turn_rate, rel=1e-6)
    assert coarse.sink_rate == pytest.approx(fine.sink_rate, rel=1e-6)


def test_the_physics_tests_run_with_the_implementation_they_name(flight_callback):
    """tests/conftest.py runs this module once per callback implementation."""
    assert FlightModel().callback == flight_callback


def test_euler_frd_is_the_3_2_1_angles_of_flip_r_flip():
    """``euler_frd`` reads T = FLIP R FLIP element-wise; against the matrix product, on random
    rotations, to the last bit."""
    from alhat_mj.physics.flight import euler_frd
    rng = np.random.default_rng(8)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, q)
        rot = rot.reshape(3, 3)
        t = FLIP @ rot @ FLIP
        expected = [math.atan2(t[2, 1], t[2, 2]), -math.asin(max(-1.0, min(1.0, t[2, 0]))),
                    math.atan2(t[1, 0], t[0, 0])]
        assert euler_frd(rot).tolist() == expected


def test_disabled_contact_and_constraint_stages_have_nothing_to_do():
    """The MJCF switches MuJoCo's collision and constraint stages off (they cost time and found
    nothing): with them switched back on, the landing task's model buried in the ground still
    has no contact and no constraint row, so the switch changes no trajectory."""
    from alhat_mj.task.config import TaskConfig
    from alhat_mj.task.scene import build_task_model
    model = build_task_model(ParafoilParams(), TaskConfig())
    off = int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    assert model.opt.disableflags & off == off
    model.opt.disableflags &= ~off
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.TRIM_KEY).id)
    data.qpos[2] = -0.5                      # C half a metre under the ground plane
    with callbacks.installed():
        mujoco.mj_forward(model, data)
    assert data.ncon == 0 and data.nefc == 0
    # the check can fail: a geom that may collide with the ground gives a contact
    payload = model.geom(names.PAYLOAD_GEOM)
    model.geom_contype[payload.id] = 1
    model.body_contype[payload.bodyid] = 1   # the broad phase's per-body filter
    with callbacks.installed():
        mujoco.mj_forward(model, data)
    assert data.ncon > 0
