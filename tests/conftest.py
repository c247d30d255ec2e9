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
