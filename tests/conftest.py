import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

#: the physics tests run once with each implementation of the passive callback (the compiled
#: one where it builds, and the Python specification): tests/test_native.py compares them
PHYSICS_MODULES = {"test_flight", "test_reference", "test_callbacks", "test_wind",
                   "test_aerodynamics", "test_params"}


def _implementations():
    from alhat_mj.physics.native import available
    return ["native", "python"] if available()[0] else ["python"]


def pytest_generate_tests(metafunc):
    if metafunc.module.__name__.rsplit(".", 1)[-1] in PHYSICS_MODULES:
        metafunc.fixturenames.append("flight_callback")
        metafunc.parametrize("flight_callback", _implementations(), indirect=True)


@pytest.fixture
def flight_callback(request, monkeypatch):
    """The implementation every flight model of the test uses (``ALHAT_CALLBACK``)."""
    monkeypatch.setenv("ALHAT_CALLBACK", request.param)
    return request.param


@pytest.fixture
def hazard_scene():
    """``hazard_scene(seed, config=None)`` -> (config, model, data, hazards, rng): the task
    model of ``config`` (default ``TaskConfig()``) with 75 seeded hazards placed and its
    kinematics computed, and the random stream that drew them (for the poses)."""
    import mujoco
    import numpy as np

    from alhat_mj.physics.params import ParafoilParams
    from alhat_mj.task.config import TaskConfig
    from alhat_mj.task.hazards import HazardField
    from alhat_mj.task.scene import build_task_model, place_hazards

    def build(seed: int, config: TaskConfig | None = None):
        config = TaskConfig() if config is None else config
        model = build_task_model(ParafoilParams(), config)
        data = mujoco.MjData(model)
        rng = np.random.default_rng(seed)
        hazards = HazardField.sample(rng, 75, 250.0, (10.0, 40.0))
        place_hazards(model, config, hazards)
        mujoco.mj_forward(model, data)
        return config, model, data, hazards, rng

    return build
