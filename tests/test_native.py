"""The compiled passive callback against its Python specification: 60 s flights with brake
schedules in calm air, steady wind, sheared wind with Dryden turbulence and a gust, for every
integrator and several timesteps, agree within 1e-10 (relative); seeded episodes give the same
records; several models in one process; the choice of implementation and its errors."""

import numpy as np
import pytest

from alhat_mj.physics import FlightConfig, FlightModel
from alhat_mj.physics.model import INTEGRATORS
from alhat_mj.physics.native import available
from alhat_mj.physics.wind import WindField

pytestmark = pytest.mark.skipif(not available()[0], reason=f"no compiled callback: "
                                f"{available()[1]}")

WINDS = {
    "calm": WindField(),
    "steady": WindField(steady=(2.0, -1.0, 0.0)),
    "turbulent": WindField(speed=4.0, direction=30.0, shear="power", turbulence_w20=15.0,
                           turbulence_seed=3, gust_amplitude=(1.5, 0.0, 0.5), gust_start=10.0,
                           gust_duration=5.0),
    "log shear": WindField(speed=3.0, shear="log"),
}


def _flight(callback, wind, integrator="RK4", timestep=0.02, seconds=60.0):
    """(states every second, final state) of a flight under a brake schedule."""
    sim = FlightModel(config=FlightConfig(callback=callback, wind=wind, integrator=integrator,
                                          timestep=timestep, scene=False))
    assert sim.callback == callback
    per_second = int(round(1.0 / timestep))
    states = []
    for k in range(int(seconds)):
        sim.set_brakes(0.5 + 0.5 * np.sin(0.3 * k), 0.3 + 0.3 * np.cos(0.2 * k))
        sim.step(per_second)
        states.append(np.concatenate([sim.data.qpos, sim.data.qvel, sim.data.act]))
    sim.close()
    return np.array(states)


@pytest.mark.parametrize("wind", list(WINDS))
@pytest.mark.parametrize("integrator", sorted(INTEGRATORS))
def test_native_flies_as_the_python_callback(wind, integrator):
    a = _flight("python", WINDS[wind], integrator)
    b = _flight("native", WINDS[wind], integrator)
    assert np.isfinite(a).all()
    assert np.max(np.abs(a - b) / np.maximum(1.0, np.abs(a))) <= 1e-10


@pytest.mark.parametrize("timestep", [0.01, 0.005])
def test_native_agrees_at_other_timesteps(timestep):
    a = _flight("python", WINDS["turbulent"], timestep=timestep, seconds=20.0)
    b = _flight("native", WINDS["turbulent"], timestep=timestep, seconds=20.0)
    assert np.max(np.abs(a - b) / np.maximum(1.0, np.abs(a))) <= 1e-10


def test_wind_and_coefficients_changed_on_the_fly_reach_the_compiled_callback():
    from alhat_mj.physics.params import ParafoilParams
    from alhat_mj.task.scene import randomized_aero

    aero = randomized_aero(ParafoilParams().aero, 0.2, np.random.RandomState(4))
    sims = [FlightModel(config=FlightConfig(callback=c, scene=False)) for c in ("python",
                                                                                  "native")]
    for sim in sims:
        sim.set_aero(aero)
        sim.set_wind(WINDS["turbulent"])
        sim.set_brakes(0.2, 0.7)
        sim.step(500)
    np.testing.assert_allclose(sims[0].data.qpos, sims[1].data.qpos, rtol=1e-12, atol=1e-12)
    calm = FlightModel(config=FlightConfig(callback="native", scene=False))
    calm.set_brakes(0.2, 0.7)
    calm.step(500)
    assert np.abs(calm.data.qpos - sims[1].data.qpos).max() > 1e-3   # the changes mattered


def test_several_models_in_one_process_and_a_python_handler_beside_them():
    """Native models interleaved with a Python-callback model each fly as they would alone."""
    alone = [_flight(c, WINDS["steady"], seconds=5.0) for c in ("native", "python")]
    sims = [FlightModel(config=FlightConfig(callback=c, wind=WINDS["steady"], scene=False))
            for c in ("native", "python", "native")]
    for k in range(5):
        for sim in sims:
            sim.set_brakes(0.5 + 0.5 * np.sin(0.3 * k), 0.3 + 0.3 * np.cos(0.2 * k))
            sim.step(50)
    for sim, ref in zip(sims, (alone[0], alone[1], alone[0])):
        state = np.concatenate([sim.data.qpos, sim.data.qvel, sim.data.act])
        np.testing.assert_allclose(state, ref[-1], rtol=1e-12, atol=1e-12)
    for sim in sims:
        sim.close()
    import mujoco
    assert mujoco.get_mjcb_passive() is None                      # callbacks restored


@pytest.mark.parametrize("backend", ["analytic", "camera"])
def test_seeded_episodes_give_the_same_records(backend, monkeypatch):
    from alhat_mj.baselines import make_baseline
    from alhat_mj.evaluation import evaluate

    kwargs = dict(observation_backend=backend, condition="windy")
    records = {}
    for impl in ("native", "python"):
        monkeypatch.setenv("ALHAT_CALLBACK", impl)
        result = evaluate(make_baseline("image-heuristic"), episodes=20, seed=1000,
                          env_kwargs=kwargs, progress=False)
        records[impl] = result.to_dict()["records"]
    for a, b in zip(records["native"], records["python"]):
        assert a["outcome"] == b["outcome"] and a["length"] == b["length"]
        assert a["touchdown_position"] == pytest.approx(b["touchdown_position"], abs=1e-6)


def test_the_choice_of_implementation_and_its_errors(monkeypatch):
    with pytest.raises(ValueError, match="callback must be one of"):
        FlightConfig(callback="fortran")
    monkeypatch.setenv("ALHAT_CALLBACK", "python")
    assert FlightModel(config=FlightConfig(scene=False)).callback == "python"
    monkeypatch.setenv("ALHAT_CALLBACK", "native")
    assert FlightModel(config=FlightConfig(scene=False)).callback == "native"
    monkeypatch.setenv("ALHAT_CALLBACK", "cobol")
    with pytest.raises(ValueError, match="ALHAT_CALLBACK must be"):
        FlightModel(config=FlightConfig(scene=False))


def test_without_a_compiler_the_python_callback_runs_with_a_notice(tmp_path):
    import os
    import subprocess
    import sys

    env = dict(os.environ, CC=str(tmp_path / "no-such-compiler"),
               ALHAT_NATIVE_CACHE=str(tmp_path / "cache"), MUJOCO_GL="egl")
    env.pop("ALHAT_CALLBACK", None)
    code = ("from alhat_mj.physics import FlightModel, FlightConfig\n"
            "print(FlightModel().callback, FlightModel().callback)\n"
            "try:\n    FlightModel(config=FlightConfig(callback='native'))\n"
            "except RuntimeError as exc:\n    print('refused:', exc)\n")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout.splitlines()
    assert out[0] == "python python"
    assert out[1].startswith("refused: FlightConfig.callback 'native': the compiled callback "
                             "cannot be built here")
    notices = [ln for ln in proc.stderr.splitlines() if "runs its Python callback" in ln]
    assert len(notices) == 1                                   # one line, once per process
