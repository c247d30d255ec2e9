"""Process-global callbacks: per-data dispatch, isolation of models, compile guard."""

import mujoco
import numpy as np
import pytest

from alhat_mj.physics import FlightConfig, FlightModel, callbacks
from alhat_mj.physics.params import ParafoilParams

PLAIN_XML = """<mujoco><worldbody><body pos="0 0 1"><freejoint/>
<geom type="sphere" size="0.1" mass="1"/></body></worldbody></mujoco>"""


def _run(sim, steps=150):
    sim.set_brakes(0.2, 0.7)
    out = []
    for _ in range(steps // 50):
        sim.step(50)
        out.append(sim.data.qpos.copy())
    return np.array(out)


def test_two_models_interleaved_equal_each_alone():
    heavy = ParafoilParams(payload_mass=4.0, yaw_stiffness=0.5)
    cfg_b = FlightConfig(wind=(2.0, -1.0, 0.0), integrator="Euler", timestep=0.005)
    alone_a = _run(FlightModel())
    alone_b = _run(FlightModel(heavy, cfg_b))
    a, b = FlightModel(), FlightModel(heavy, cfg_b)
    a.set_brakes(0.2, 0.7)
    b.set_brakes(0.2, 0.7)
    inter_a, inter_b = [], []
    for _ in range(3):
        a.step(50)
        b.step(50)
        inter_a.append(a.data.qpos.copy())
        inter_b.append(b.data.qpos.copy())
    np.testing.assert_array_equal(np.array(inter_a), alone_a)
    np.testing.assert_array_equal(np.array(inter_b), alone_b)
    assert not np.allclose(alone_a, alone_b)   # the two really are different models


def test_unregistered_model_passes_through():
    m = mujoco.MjModel.from_xml_string(PLAIN_XML)
    d1, d2 = mujoco.MjData(m), mujoco.MjData(m)
    for _ in range(100):
        mujoco.mj_step(m, d1)
    sim = FlightModel()          # a registered model exists in the process
    with callbacks.installed():
        for _ in range(100):
            mujoco.mj_step(m, d2)
    np.testing.assert_array_equal(d1.qpos, d2.qpos)
    sim.close()


def test_compile_while_installed():
    """mujoco#1376: compiling with a Python callback installed fails unless suspended."""
    with callbacks.installed():
        assert mujoco.get_mjcb_passive() is not None
        m = callbacks.model_from_xml(PLAIN_XML)
        sim = FlightModel()                     # builds through MjSpec.compile
        sim.step(10)
        assert mujoco.get_mjcb_passive() is not None
    assert m.nv == 6 and sim.time > 0


def test_compile_bug_still_present_without_guard():
    """Documents why the guard exists; if MuJoCo fixes #1376 this test says so."""
    def cb(m, d):
        pass
    mujoco.set_mjcb_passive(cb)
    try:
        try:
            mujoco.MjModel.from_xml_string(PLAIN_XML)
            fixed = True
        except Exception:
            fixed = False
    finally:
        mujoco.set_mjcb_passive(None)
    if fixed:
        pytest.skip("mujoco#1376 fixed in this MuJoCo version; the guard is harmless")


def test_previous_callback_restored_even_on_error():
    calls = []

    def mine(m, d):
        calls.append(1)

    mujoco.set_mjcb_passive(mine)
    try:
        with pytest.raises(RuntimeError):
            with callbacks.installed():
                assert mujoco.get_mjcb_passive() is not mine
                raise RuntimeError("boom")
        assert mujoco.get_mjcb_passive() is mine
        # and an unregistered model still reaches the user's callback while ours is installed
        m = callbacks.model_from_xml(PLAIN_XML)
        d = mujoco.MjData(m)
        with callbacks.installed():
            mujoco.mj_step(m, d)
        assert calls
    finally:
        mujoco.set_mjcb_passive(None)
