"""The dm_control conventions: hazards drawn by default (the agent camera's culling leaves the
model as it was), ``physics.copy()`` flies on by itself, ``flat_observation`` and
``pixels.Wrapper`` work."""

import numpy as np

from alhat_mj import suite
from alhat_mj.physics import names

ANALYTIC = {"random": 0, "observation_backend": "analytic"}


def test_hazards_are_drawn_by_default_and_the_agent_camera_restores_the_groups():
    import mujoco

    env = suite.load("parafoil", "alhat", task_kwargs={"random": 0, "n_hazards": 40})
    env.reset()
    m = env.physics.model.ptr
    hazards = [i for i in range(m.ngeom) if (m.geom(i).name or "").startswith(
        names.HAZARD_PREFIX)]
    assert len(hazards) == 40
    visible = mujoco.MjvOption().geomgroup              # what viewers draw by default
    before = m.geom_group.copy()
    assert all(visible[m.geom_group[i]] for i in hazards)
    for _ in range(5):                                  # camera frames are rendered each step
        env.step([0.0, 0.5])
    np.testing.assert_array_equal(m.geom_group, before)


def test_physics_copy_flies_on_by_itself_like_the_original():
    env = suite.load("parafoil", "alhat", task_kwargs=dict(ANALYTIC, condition="windy"))
    env.reset()
    for _ in range(10):
        env.step([0.2, 0.6])
    original = env.physics
    copy = original.copy()
    copy.step(50)
    np.testing.assert_array_equal(original.data.qpos, env.physics.data.qpos)
    assert copy.data.time > original.data.time          # the copy moved, the original did not
    original.step(50)
    np.testing.assert_allclose(copy.data.qpos, original.data.qpos, rtol=0, atol=1e-12)
    assert copy.flight.wind is original.flight.wind


def test_flat_observation_spec_matches_the_observations():
    env = suite.load("parafoil", "alhat", task_kwargs=ANALYTIC,
                     environment_kwargs={"flat_observation": True})
    spec = env.observation_spec()
    ts = env.reset()
    assert list(spec) == list(ts.observation) == ["observations"]
    spec["observations"].validate(ts.observation["observations"])
    assert spec["observations"].shape == (4 * 64 * 64,)


def test_pixels_wrapper_adds_its_render_beside_the_frames():
    from dm_control.suite.wrappers import pixels

    env = pixels.Wrapper(suite.load("parafoil", "alhat", task_kwargs=ANALYTIC),
                         pixels_only=False, render_kwargs=dict(height=48, width=64))
    ts = env.reset()
    assert set(ts.observation) == {"frames", "pixels"}
    assert ts.observation["pixels"].shape == (48, 64, 3)
    assert ts.observation["frames"].shape == (4, 64, 64)
