"""Cross-check: the MuJoCo model against the independent paper-eq.-4 reference engine."""

import numpy as np
import pytest

from alhat_mj.physics import FlightConfig
from alhat_mj.physics.glide import DEMO_SCHEDULE, fly, glide, make_engine, schedule_function

FIGURES = ("horizontal_speed", "sink_rate", "glide_ratio", "angle_of_attack")


@pytest.mark.parametrize("brakes", [(0.0, 0.0), (0.0, 0.5), (0.5, 0.5), (1.0, 0.0)])
def test_steady_state_figures_agree(brakes):
    mj = glide(brakes, duration=30.0, engine="mujoco")[0]
    ref = glide(brakes, duration=30.0, engine="reference")[0]
    for name in FIGURES:
        assert getattr(mj, name) == pytest.approx(getattr(ref, name), rel=0.03), name
    assert mj.turn_rate == pytest.approx(ref.turn_rate, rel=0.03, abs=0.05)
    if ref.turn_radius is None:
        assert mj.turn_radius is None
    else:
        assert mj.turn_radius == pytest.approx(ref.turn_radius, rel=0.03)


def test_positions_agree_after_brake_schedule():
    """Confluence-point positions within 2 m after 20 s under the demo brake schedule."""
    tracks = {e: fly(make_engine(e), 20.0, schedule_function(DEMO_SCHEDULE))
              for e in ("mujoco", "reference")}
    gap = np.linalg.norm(tracks["mujoco"]["position"] - tracks["reference"]["position"], axis=1)
    assert gap[-1] < 2.0
    # the schedule really manoeuvred: the heading changed by more than 90 degrees
    yaw = np.unwrap(tracks["reference"]["euler"][:, 2])
    assert np.ptp(yaw) > np.pi / 2


def test_reference_conserves_energy():
    """Same conservation check as for the MuJoCo model (its RK4 on Euler angles needs 2.5 ms
    for 1e-5 at these rates: 3e-5 at 5 ms, 3e-8 at 2.5 ms)."""
    cfg = FlightConfig(
        scene=False, gravity=False, aerodynamics=False, yaw_joint=False, timestep=0.0025
    )
    ref = make_engine("reference", config=cfg)
    sim = make_engine("mujoco", config=cfg)
    sim.data.qvel[:] = [3, -1, 2, 0.8, -0.5, 1.2, 0.6, 0.9, -0.7]
    sim._forward()
    ref.set_state_from_mujoco(sim.data.qpos, sim.data.qvel, sim.data.act)
    e0 = ref.kinetic_energy()
    assert e0 == pytest.approx(sim.kinetic_energy(), rel=1e-12)
    ref.step(4000)
    assert abs(ref.kinetic_energy() / e0 - 1) < 1e-5


@pytest.mark.slow
def test_long_random_schedule_agrees():
    """On demand (`make test-slow`): 60 s of random brake commands every 2 s, both engines."""
    rng = np.random.default_rng(7)
    table = tuple((2.0 * k, *rng.uniform(0, 1, size=2)) for k in range(30))
    tracks = {
        e: fly(make_engine(e), 60.0, schedule_function(table)) for e in ("mujoco", "reference")
    }
    gap = np.linalg.norm(tracks["mujoco"]["position"] - tracks["reference"]["position"], axis=1)
    assert gap.max() < 2.0
