"""The task's wind conditions: presets and their validation, the registered ids and suite
tasks, per-episode wind fields that leave calm episodes as they were, and the records."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import alhat_mj
from alhat_mj import suite
from alhat_mj.cli import main
from alhat_mj.physics.wind import TURBULENCE_W20
from alhat_mj.task import CONDITIONS, TaskConfig

FAST = dict(observation_backend="analytic", image_size=(32, 32))


def test_conditions_fill_the_fields_left_at_none_and_explicit_values_win():
    assert TaskConfig().condition == "calm" and not TaskConfig().has_wind_field
    windy = TaskConfig(condition="windy")
    assert (windy.wind_speed, windy.turbulence_w20, windy.aero_randomization) == (
        (0.0, 5.0), TURBULENCE_W20["moderate"], 0.2)
    mixed = TaskConfig(condition="windy", aero_randomization=0.0, turbulence_w20="light")
    assert mixed.aero_randomization == 0.0 and mixed.turbulence_w20 == TURBULENCE_W20["light"]
    assert set(CONDITIONS) == {"calm", "breezy", "windy"}


@pytest.mark.parametrize("kwargs, name", [
    (dict(condition="stormy"), "condition.*calm"), (dict(wind_speed=(-1.0, 2.0)), "wind_speed"),
    (dict(wind_speed=(3.0, 2.0)), "wind_speed"), (dict(wind_speed=(0.0, math.inf)), "wind_speed"),
    (dict(turbulence_w20=-1.0), "turbulence_w20"), (dict(turbulence_w20="heavy"), "turbulence"),
    (dict(wind_shear="cubic"), "wind_shear"), (dict(wind_shear_exponent=2.0), "exponent"),
    (dict(wind_reference_height=0.0), "wind_reference_height"),
    (dict(wind_direction=(0.0, "north")), "wind_direction"),
    (dict(calm_fraction=1.5), "calm_fraction"), (dict(calm_fraction=math.nan), "calm_fraction"),
    (dict(turbulence_w20=("severe", "light")), "turbulence_w20.*min <= max"),
    (dict(turbulence_w20=(1.0, 2.0, 3.0)), "turbulence_w20.*pair"),
    (dict(turbulence_w20=(-1.0, 2.0)), "turbulence_w20.*>= 0"),
    (dict(turbulence_w20=("light", "gale")), "turbulence_w20.*moderate"),
    (dict(turbulence_w20=(0.0, math.nan)), "turbulence_w20.*finite"),
])
def test_bad_wind_parameters_name_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TaskConfig(**kwargs)


def _first_steps(env, seed, steps=20):
    obs, info = env.reset(seed=seed)
    frames, positions = [obs], [env.unwrapped.physics.confluence_position()]
    for _ in range(steps):
        obs, *_ = env.step([0.2, 0.0])
        frames.append(obs)
        positions.append(env.unwrapped.physics.confluence_position())
    return info, np.array(frames), np.array(positions)


def test_windy_episodes_share_the_calm_hazards_and_start_and_calm_is_unchanged():
    """Same seed: the windy episode has the calm episode's hazard field and initial state (the
    wind is drawn after them), then drifts with the wind; the calm env with explicit zero
    wind parameters flies exactly the default env's episode."""
    calm = gym.make(alhat_mj.ENV_ID, **FAST)
    windy = gym.make("alhat_mj/ParafoilALHATWindy-v0", **FAST)
    explicit = gym.make(alhat_mj.ENV_ID, wind_speed=(0.0, 0.0), turbulence_w20=0.0, **FAST)
    a, b, c = (_first_steps(e, 11) for e in (calm, windy, explicit))
    np.testing.assert_array_equal(a[1], c[1])
    np.testing.assert_array_equal(a[2], c[2])
    np.testing.assert_array_equal(calm.unwrapped.task.hazards.centers,
                                  windy.unwrapped.task.hazards.centers)
    np.testing.assert_array_equal(a[2][0], b[2][0])
    assert a[0]["wind_speed"] == 0.0 and 0.0 < b[0]["wind_speed"] <= 5.0
    assert np.abs(a[2][-1] - b[2][-1]).max() > 0.05          # the wind moved it
    assert windy.unwrapped.task.config.condition == "windy"
    # the same seed draws the same wind field, another seed another one
    assert _first_steps(windy, 11)[0]["wind_speed"] == b[0]["wind_speed"]
    assert _first_steps(windy, 12)[0]["wind_speed"] != b[0]["wind_speed"]
    for e in (calm, windy, explicit):
        e.close()


def _flown(steps=30, **kwargs):
    """(times, confluence positions, canopy air velocities) of seed 11 under a fixed brake."""
    env = gym.make(alhat_mj.ENV_ID, **FAST, **kwargs)
    env.reset(seed=11)
    flight = env.unwrapped.physics.flight
    t, x, v = [], [], []
    for _ in range(steps):
        t.append(flight.data.time)
        x.append(flight.confluence_position)
        v.append(flight.canopy_air_velocity())
        env.step([0.3, 0.0])
    env.close()
    return np.array(t), np.array(x), np.array(v)


def test_the_start_is_trimmed_relative_to_the_air():
    """initial_velocity="trim-air" (the default): in a steady uniform wind the episode is the
    calm one seen from the moving air from its first step (air velocities equal, the track the
    calm one plus W t); "trim" (the old start) begins at the calm *ground* velocity, off trim
    by the wind."""
    wind = np.array([3.0, -2.0, 0.0])
    t, calm_x, calm_v = _flown()
    _, x, v = _flown(wind=tuple(wind))
    np.testing.assert_allclose(v, calm_v, atol=1e-8)
    np.testing.assert_allclose(x - calm_x, t[:, None] * wind, atol=1e-8)
    _, old_x, old_v = _flown(wind=tuple(wind), initial_velocity="trim")
    np.testing.assert_allclose(old_x[0], calm_x[0])
    assert np.abs(old_v[0] - calm_v[0]).max() > 1.0
    assert TaskConfig().initial_velocity == "trim-air"
    # calm air: the two trim starts are the same episode, bit for bit
    np.testing.assert_array_equal(_flown(initial_velocity="trim")[1], calm_x)


def test_calm_fraction_mixes_calm_episodes_into_a_windy_condition():
    """calm_fraction 0.5: about half the windy episodes are calm (no mean wind, no
    turbulence), the others drawn as before; 0 and 1 are the two pure cases."""
    from alhat_mj.task.scene import sample_wind

    def winds(fraction, n=400):
        config = TaskConfig(condition="windy", calm_fraction=fraction)
        rng = np.random.RandomState(3)
        return [sample_wind(config, rng, 120.0) for _ in range(n)]

    mixed = winds(0.5)
    is_calm = [w.speed == 0.0 and w.turbulence_w20 == 0.0 for w in mixed]
    assert 160 <= sum(is_calm) <= 240                    # binomial(400, 0.5): +-4 sigma
    assert all(0.0 < w.speed <= 5.0 and w.turbulence_w20 > 0
               for w, c in zip(mixed, is_calm) if not c)
    assert all(w.speed == 0.0 and w.turbulence_w20 == 0.0 for w in winds(1.0, 50))
    assert all(w.turbulence_w20 > 0 for w in winds(0.0, 50))
    # the env: a calm-drawn episode has the calm wind; the hazards are the seed's
    env = gym.make("alhat_mj/ParafoilALHATWindy-v0", calm_fraction=1.0, **FAST)
    _, info = env.reset(seed=11)
    assert info["wind_speed"] == 0.0 and env.unwrapped.task.wind.turbulence_w20 == 0.0
    env.close()


def test_a_turbulence_range_draws_each_episode_its_intensity_and_keeps_the_rest():
    """turbulence_w20 = (min, max): each episode's W20 is uniform in the range (levels named),
    and the episode's mean wind and gust seed are those of a single W20 (the draw comes
    after them)."""
    from alhat_mj.task.scene import sample_wind

    ranged = TaskConfig(condition="windy", turbulence_w20=["light", "severe"])
    low, high = TURBULENCE_W20["light"], TURBULENCE_W20["severe"]
    assert ranged.turbulence_w20 == (low, high) and ranged.has_wind_field
    assert ranged.to_dict()["turbulence_w20"] == [low, high]
    rng, fixed_rng = np.random.RandomState(5), np.random.RandomState(5)
    fixed = TaskConfig(condition="windy")
    draws = []
    for _ in range(200):
        wind, single = sample_wind(ranged, rng, 120.0), sample_wind(fixed, fixed_rng, 120.0)
        assert (wind.speed, wind.direction, wind.turbulence_seed) == (
            single.speed, single.direction, single.turbulence_seed)
        fixed_rng.uniform()                          # keep the two streams in step
        draws.append(wind.turbulence_w20)
    assert low <= min(draws) < low + 1.0 and high - 1.0 < max(draws) <= high
    assert abs(np.mean(draws) - 0.5 * (low + high)) < 1.0   # U(7.7, 23.2): sd of mean 0.3
    # a range with nothing in it still draws no wind field; a zero-width one is allowed
    assert not TaskConfig(turbulence_w20=(0.0, 0.0)).has_wind_field
    assert TaskConfig(turbulence_w20=(2.0, 2.0)).turbulence_w20 == (2.0, 2.0)


def test_registered_ids_and_suite_tasks():
    assert set(alhat_mj.ENV_IDS.values()) == {"calm", "breezy", "windy"}
    for env_id, condition in alhat_mj.ENV_IDS.items():
        env = gym.make(env_id, **FAST)
        assert env.unwrapped.task.config.condition == condition
        env.close()
    for task, condition in (("alhat_breezy", "breezy"), ("alhat_windy", "windy")):
        env = suite.load("parafoil", task, task_kwargs=dict(random=0, **FAST))
        env.reset()
        assert env.task.config.condition == condition
        assert env.task.wind.speed <= CONDITIONS[condition]["wind_speed"][1]
        assert env.physics.flight.wind is env.task.wind


def test_evaluate_takes_the_condition_and_records_it(tmp_path, capsys):
    out = tmp_path / "windy.json"
    assert main(["evaluate", "--policy", "straight", "--episodes", "2", "--condition", "windy",
                 "--set", "wind_speed=[4,4]", "--backend", "analytic", "--json", str(out),
                 "--no-progress"]) == 0
    data = json.loads(out.read_text())
    assert data["task"]["condition"] == "windy" and data["task"]["wind_speed"] == [4.0, 4.0]
    assert [r["wind_speed"] for r in data["records"]] == [4.0, 4.0]
    capsys.readouterr()
    assert main(["evaluate", "--policy", "straight", "--set", "gale=1"]) == 2
    assert "gale" in capsys.readouterr().err
    assert main(["evaluate", "--policy", "straight", "--set", "turbulence_w20"]) == 2
    assert "NAME=VALUE" in capsys.readouterr().err


def test_robustness_table_resumes_from_its_json(tmp_path):
    from alhat_mj.robustness import CONDITIONS as COLUMNS
    from alhat_mj.robustness import run_robustness
    text = run_robustness(None, episodes=1, seed=3, out=tmp_path, backend="analytic",
                          policies=["straight"], progress=False)
    cells = json.loads((tmp_path / "robustness.json").read_text())["cells"]
    assert len(cells) == len(COLUMNS) and "| straight |" in text
    assert cells["windy | straight"]["task"]["condition"] == "windy"
    cells["windy | straight"]["records"][0]["outcome"] = "flipped"      # a marker
    (tmp_path / "robustness.json").write_text(json.dumps(dict(
        episodes=1, seed=3, backend="analytic", cells=cells)))
    again = run_robustness(None, episodes=1, seed=3, out=tmp_path, backend="analytic",
                           policies=["straight"], progress=False)
    assert "0.0 [0.0, 79.3] · 0.0 / 0.0 |" in again.splitlines()[-1]    # the kept cell
    assert (tmp_path / "robustness_wind.png").stat().st_size > 10_000   # the wind-bin plot


def test_a_robustness_table_is_flown_in_one_world(tmp_path):
    """``task`` (``--set``) gives every cell the world's parameters and names them in the
    heading; a store of another world is refused rather than mixed into the table, and the
    policy folder's calm cells of another world are not taken."""
    from alhat_mj.robustness import run_robustness
    edge = {"edge_visible": True}
    kw = dict(episodes=1, seed=3, backend="analytic", policies=["straight"], progress=False)
    text = run_robustness(None, out=tmp_path / "edge", task=edge, **kw)
    cells = json.loads((tmp_path / "edge" / "robustness.json").read_text())["cells"]
    assert all(c["task"]["edge_visible"] is True for c in cells.values()) and len(cells) == 4
    assert "task parameters edge_visible=true" in text and "--set edge_visible=true" in text
    assert "the paper's world" in run_robustness(None, out=tmp_path / "paper", **kw)
    with pytest.raises(ValueError, match="another world"):
        run_robustness(None, out=tmp_path / "edge", **kw)        # the paper's world, edge store
    with pytest.raises(ValueError, match="conditions are the table's columns"):
        run_robustness(None, out=tmp_path / "x", task={"condition": "windy"}, **kw)
    with pytest.raises(ValueError, match="edge_visible"):
        run_robustness(None, out=tmp_path / "x", task={"edge_visible": "yes"}, **kw)
    from alhat_mj.robustness import _load_cells
    folder = tmp_path / "policy"
    folder.mkdir()
    calm = dict(cells["calm | straight"], policy="straight")
    (folder / "results.json").write_text(json.dumps([calm]))
    assert list(_load_cells(tmp_path / "none.json", 1, 3, "camera", folder, edge)) == [
        "calm | straight"]
    assert _load_cells(tmp_path / "none.json", 1, 3, "camera", folder, {}) == {}
    # the command line: --set gives the world, its heading's command gives it back
    args = ["robustness", "--policies", "straight", "--episodes", "1", "--seed", "3",
            "--backend", "analytic", "--no-progress", "--out", str(tmp_path / "cli")]
    assert main([*args, "--set", "edge_visible=true"]) == 0
    saved = json.loads((tmp_path / "cli" / "robustness.json").read_text())
    assert saved["world"] == edge and (tmp_path / "cli" / "robustness.md").read_text().count(
        "--set edge_visible=true`") == 1


def test_a_stored_result_is_reused_only_with_the_start_it_was_flown_with(tmp_path):
    """A cell or results entry recorded with the old ground-relative start ("trim") is the
    same result as the air-relative one in still air, another one in wind: robustness keeps
    its calm cells and re-flies its windy ones, or takes them all with
    ``--set initial_velocity=trim``; ``alhat results`` reuses its calm baselines."""
    from alhat_mj.results import _cached_baselines
    from alhat_mj.robustness import _same_world
    from alhat_mj.task.config import as_flown
    old = {name: dict(task=TaskConfig(condition=name, initial_velocity="trim").to_dict())
           for name in ("calm", "windy")}
    old["steady"] = dict(task=TaskConfig(wind=(2.0, 0.0, 0.0), initial_velocity="trim").to_dict())
    assert _same_world(old["calm"], {}) and not _same_world(old["windy"], {})
    assert not _same_world(old["steady"], {})
    assert all(_same_world(cell, {"initial_velocity": "trim"}) for cell in old.values())
    assert not _same_world(old["calm"], {"initial_velocity": "table1"})
    assert as_flown({"initial_velocity": "trim-air"}) == as_flown({"initial_velocity": "trim"})
    assert as_flown({}) == as_flown(TaskConfig().to_dict())
    camera = TaskConfig(observation_backend="camera")
    stored = [dict(old["calm"], policy="straight", seed=3, episodes=1,
                   task=dict(camera.to_dict(), initial_velocity="trim"))]
    path = tmp_path / "results.json"
    path.write_text(json.dumps(stored))
    assert list(_cached_baselines(path, 1, 3, camera.to_dict())) == ["straight"]
    windy = TaskConfig(observation_backend="camera", condition="windy").to_dict()
    path.write_text(json.dumps([dict(stored[0], task=dict(windy, initial_velocity="trim"))]))
    assert _cached_baselines(path, 1, 3, windy) == {}


def test_tables_say_which_rows_fly_another_camera():
    from alhat_mj.parallel import evaluate_named
    from alhat_mj.results import camera_note
    from alhat_mj.robustness import format_robustness
    env = dict(observation_backend="analytic", image_size=(32, 32), n_hazards=5)
    narrow = evaluate_named("straight", 1, 3, env, progress=False)
    wide = evaluate_named("straight", 1, 3, dict(env, fovy=120.0), progress=False)
    assert camera_note({"straight": 60.0, "other": None}) == ""
    text = format_robustness({"calm | straight": narrow, "calm | wide": wide},
                             ["straight", "wide"], 1, 3, "analytic")
    note = text.strip().splitlines()[-1]
    assert note.startswith("Cameras: `wide` a 120° angle of view") and "`straight`" not in note
    assert "Cameras" not in format_robustness({"calm | straight": narrow}, ["straight"], 1, 3,
                                              "analytic")


def test_wind_bins_count_rates_and_intervals_per_mean_wind():
    """``plots.wind_bins``: records binned by mean wind (the last bin closed at the top), the
    rate and Wilson interval of each bin, bins without episodes left out, records without a
    wind speed ignored; a bad width is named."""
    from alhat_mj.evaluation import wilson_interval
    from alhat_mj.plots import wind_bins
    safe, bad = "safe_landing", "hazard_landing"
    records = [dict(outcome=safe, wind_speed=0.2), dict(outcome=bad, wind_speed=0.9),
               dict(outcome=safe, wind_speed=1.0), dict(outcome=safe, wind_speed=3.0),
               dict(outcome=bad, wind_speed=2.5), dict(outcome=safe)]
    rows = wind_bins(records, top=3.0)
    assert [(r["centre"], r["episodes"]) for r in rows] == [(0.5, 2), (1.5, 1), (2.5, 2)]
    assert [r["safe"] for r in rows] == [0.5, 1.0, 0.5]
    assert (rows[0]["low"], rows[0]["high"]) == pytest.approx(wilson_interval(1, 2))
    assert [r["centre"] for r in wind_bins(records[:3], top=3.0)] == [0.5, 1.5]
    with pytest.raises(ValueError, match="width"):
        wind_bins(records, top=3.0, width=0.0)


def test_results_record_the_task_and_reuse_only_matching_baselines(tmp_path):
    from alhat_mj.results import BASELINE_ORDER, _cached_baselines, run_results
    task = dict(condition="breezy", image_size=(32, 32), n_hazards=10)
    run_results(None, episodes=1, seed=5, out=tmp_path, progress=False, task=task)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert {e["task"]["condition"] for e in saved} == {"breezy"}
    assert [e["policy"] for e in saved] == list(BASELINE_ORDER)
    saved[0]["records"][0]["outcome"] = "flipped"                     # a marker
    cached = tmp_path / "cached.json"
    cached.write_text(json.dumps(saved))
    again = run_results(None, episodes=1, seed=5, out=tmp_path / "b", progress=False,
                        task=task, baselines_from=cached)[0]
    assert "| straight | 1 | 0.0 [0.0, 79.3] | 0.0 | 100.0 |" in again      # reused
    breezy = TaskConfig.from_kwargs(observation_backend="camera", **task).to_dict()
    windy = TaskConfig.from_kwargs(observation_backend="camera", **dict(task, condition="windy"))
    assert len(_cached_baselines(cached, 1, 5, breezy)) == len(BASELINE_ORDER)
    assert _cached_baselines(cached, 1, 5, windy.to_dict()) == {}          # another task
    assert _cached_baselines(cached, 2, 5, breezy) == {}                   # other episodes
    # an entry written before a task parameter existed holds it at its default
    for entry in saved:
        del entry["task"]["calm_fraction"]
    cached.write_text(json.dumps(saved))
    assert len(_cached_baselines(cached, 1, 5, breezy)) == len(BASELINE_ORDER)
    mixed = TaskConfig.from_kwargs(observation_backend="camera", calm_fraction=0.5, **task)
    assert _cached_baselines(cached, 1, 5, mixed.to_dict()) == {}
