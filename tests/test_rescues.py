"""Rescue demonstrations (alhat_mj.learning.rescues): recorded flights flown again exactly."""

import json

import numpy as np
import pytest

from alhat_mj.baselines import make_baseline
from alhat_mj.learning import TrainConfig
from alhat_mj.learning.demonstrations import add_demonstrations
from alhat_mj.learning.rescues import (
    CONDITION_FIELDS,
    FLOWN,
    fly_rescues,
    read_rescues,
    record_flight,
    write_rescues,
)
from alhat_mj.task.config import TaskConfig

ENV = {"observation_backend": "analytic", "image_size": [32, 32]}
SEED = 700_000                  # no seed range of the project's: any episode will do


class Held:
    """The vector-field law deciding every ``action_repeat`` env steps (as a trained agent)."""

    action_repeat = 2

    def __init__(self):
        self.law, self.name = make_baseline("vector-field"), "held-vector-field"

    def reset(self, env=None):
        self.law.reset(env)
        self.count, self.command = 0, None

    def act(self, obs, env=None):
        if self.count % self.action_repeat == 0:
            self.command = np.asarray(self.law.act(obs, env), dtype=np.float32)
        self.count += 1
        return self.command


class _Scale:
    """What ``fly_rescues`` asks of a model: its policy's [0, 1] -> [-1, 1] action scaling."""

    class policy:
        @staticmethod
        def scale_action(a):
            return 2.0 * np.asarray(a) - 1.0


def _config(path, **changes) -> TrainConfig:
    return TrainConfig(**{**dict(env=ENV, history=(), demo_policy="straight", demo_episodes=1,
                                 demo_rescues=str(path), torch_threads=1), **changes})


@pytest.fixture(scope="module")
def rescue_file(tmp_path_factory):
    """A rescue file of one safe calm flight of the held vector-field law, and its record."""
    commands, record = record_flight(Held(), SEED, {**ENV, "condition": "calm"})
    assert record["outcome"] == "safe_landing"
    path = tmp_path_factory.mktemp("rescues") / "r.npz"
    flight = dict(condition="calm", seed=SEED, pilot="held", pilot_sha256="abc",
                  commands=commands, touchdown=record["touchdown_position"])
    write_rescues(path, [flight], TaskConfig(**ENV).to_dict(), 2, "f00", "a test")
    return path, commands, record


def test_a_recorded_flight_reads_back_and_flies_again_to_its_touchdown(rescue_file, tmp_path):
    path, commands, record = rescue_file
    meta, flights = read_rescues(path)
    assert meta["action_repeat"] == 2 and meta["failed_by"] == "f00"
    assert not set(meta["task"]) & set(CONDITION_FIELDS)
    assert len(flights) == 1 and flights[0]["seed"] == SEED
    np.testing.assert_array_equal(flights[0]["commands"], commands)
    block, summary = fly_rescues(_config(path), _Scale, tmp_path, progress=False)
    assert summary["kept"] == 1 and summary["not_reproduced"] == []
    # one transition per decision, the commands as SAC stores them, the episode's end last
    assert len(block["rewards"]) == len(commands) == summary["transitions"]
    assert len(commands) == (record["length"] + 1) // 2
    np.testing.assert_allclose(block["actions"], 2.0 * commands - 1.0)
    assert block["dones"][-1] and not block["dones"][:-1].any()
    from alhat_mj.learning.view import make_train_env
    env = make_train_env(_config(path))
    assert block["obs"].shape[1:] == env.observation_space.shape        # the agent's view
    env.close()
    assert (tmp_path / FLOWN).is_file()


def test_flown_rescues_are_taken_from_the_run_folder_again(rescue_file, tmp_path, monkeypatch):
    path, _, _ = rescue_file
    first, summary = fly_rescues(_config(path), _Scale, tmp_path, progress=False)
    import alhat_mj.learning.rescues as rescues

    def refuse(*a, **k):
        raise AssertionError("flown again")
    monkeypatch.setattr(rescues, "_replay", refuse)
    again, summary_again = fly_rescues(_config(path), _Scale, tmp_path, progress=False)
    assert summary_again == summary
    for key in first:
        np.testing.assert_array_equal(again[key], first[key])


def test_a_flight_that_lands_elsewhere_is_not_kept(rescue_file, tmp_path):
    path, commands, record = rescue_file
    _, flights = read_rescues(path)
    moved = dict(flights[0], touchdown=(record["touchdown_position"][0] + 1.0,
                                        record["touchdown_position"][1]))
    other = tmp_path / "moved.npz"
    write_rescues(other, [moved], TaskConfig(**ENV).to_dict(), 2, "f00", "a test")
    block, summary = fly_rescues(_config(other), _Scale, None, progress=False)
    assert summary["kept"] == 0 and summary["not_reproduced"] == [["calm", SEED]]
    assert len(block["rewards"]) == 0


def test_rescues_join_the_demonstrations(rescue_file, tmp_path):
    from alhat_mj.learning.agent import build_model
    from alhat_mj.learning.view import make_train_env
    path, commands, _ = rescue_file
    cfg = _config(path)
    env = make_train_env(cfg)
    model = build_model(cfg, env)
    without = add_demonstrations(cfg.replace(demo_rescues=""), model, progress=False,
                                 parts=tmp_path / "a")
    model = build_model(cfg, env)
    with_them = add_demonstrations(cfg, model, progress=False, parts=tmp_path / "b")
    env.close()
    assert "rescues" not in without and with_them["rescues"]["kept"] == 1
    assert with_them["transitions"] == without["transitions"] + len(commands)


def test_the_rescues_must_be_flown_in_their_own_env(rescue_file, tmp_path):
    path, _, _ = rescue_file
    with pytest.raises(ValueError, match="edge_visible"):
        fly_rescues(_config(path, env={**ENV, "edge_visible": True}), _Scale, None,
                    progress=False)
    with pytest.raises(ValueError, match="action_repeat is 3"):
        fly_rescues(_config(path, action_repeat=3), _Scale, None, progress=False)


def test_bad_rescue_files_and_parameters_are_refused(rescue_file, tmp_path):
    path, commands, record = rescue_file
    _, flights = read_rescues(path)
    task = TaskConfig(**ENV).to_dict()
    with pytest.raises(ValueError, match="no such file"):
        read_rescues(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a rescue file"):
        read_rescues(tmp_path / "junk.npz")
    with pytest.raises(ValueError, match="one of the test seeds"):
        write_rescues(tmp_path / "t.npz", [dict(flights[0], seed=1005)], task, 2, "f", "")
    with pytest.raises(ValueError, match="condition 'gusty'"):
        write_rescues(tmp_path / "t.npz", [dict(flights[0], condition="gusty")], task, 2, "f",
                      "")
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        write_rescues(tmp_path / "t.npz", [dict(flights[0], commands=commands + 2.0)], task, 2,
                      "f", "")
    assert not (tmp_path / "t.npz").exists()                  # nothing half-written
    with pytest.raises(ValueError, match="demo_rescues must be a rescue file.*'r.json'"):
        _config("r.json")
    with pytest.raises(ValueError, match="demo_rescues 'r.npz' needs demo_policy"):
        _config("r.npz", demo_policy="", bc_weight=0.0)
    assert json.loads(json.dumps(read_rescues(path)[0]))      # meta is plain JSON


def _rule_folder(folder, model, sha_against, outcomes):
    """A rule folder as ``alhat rule --out`` leaves it: windy flights of the shipped side and
    of a candidate (``model``), ``outcomes`` {seed: (against, candidate)} (True = safe)."""
    from alhat_mj.resources import policy_files_digest
    folder.mkdir()
    task = dict(TaskConfig(**ENV, condition="windy").to_dict())
    seeds = sorted(outcomes)
    names = {}
    for side, i in (("against", 0), ("candidate", 1)):
        name = f"{side}_windy_{seeds[0]}.json"
        records = [dict(seed=s, outcome="safe_landing" if outcomes[s][i] else "hazard_landing",
                        touchdown_position=[float(s), 0.0]) for s in seeds]
        (folder / name).write_text(json.dumps(dict(task=task, records=records)))
        names[name] = dict(policy="shipped" if i == 0 else "runs/x/model_1.zip",
                           sha256=sha_against if i == 0 else policy_files_digest(model))
    (folder / "flights.json").write_text(json.dumps(names))


def test_the_recorder_picks_the_seeds_the_shipped_side_failed_and_the_candidate_landed(
        tmp_path):
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location(
        "record_rescues", Path(__file__).resolve().parents[1] / "training" / "record_rescues.py")
    recorder = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recorder)
    model = tmp_path / "model_1.zip"
    model.write_bytes(b"weights")
    _rule_folder(tmp_path / "a", model, "f00", {1: (True, True), 2: (False, True),
                                                3: (False, False), 4: (True, False)})
    _rule_folder(tmp_path / "b", model, "f00", {2: (False, True), 5: (False, True)})
    jobs, failed_by, task = recorder.rescue_jobs([(tmp_path / "a", model), (tmp_path / "b", model)])
    assert [(j["condition"], j["seed"]) for j in jobs] == [("windy", 2), ("windy", 5)]
    assert failed_by == "f00" and "condition" not in task and "wind_speed" not in task
    assert jobs[0]["touchdown"] == [2.0, 0.0]
    other = tmp_path / "other.zip"
    other.write_bytes(b"other weights")
    with pytest.raises(ValueError, match="not the files"):
        recorder.rescue_jobs([(tmp_path / "a", other)])
    _rule_folder(tmp_path / "c", model, "beef", {7: (False, True)})
    with pytest.raises(ValueError, match="other policy files"):
        recorder.rescue_jobs([(tmp_path / "a", model), (tmp_path / "c", model)])


def test_rescues_as_reinforcement_learning_data_go_into_the_agents_own_buffer(rescue_file,
                                                                             tmp_path):
    from alhat_mj.learning.agent import build_model
    from alhat_mj.learning.view import make_train_env
    path, commands, _ = rescue_file
    cfg = _config(path, demo_rescues_bc=False)
    env = make_train_env(cfg)
    model = build_model(cfg, env)
    plain = add_demonstrations(cfg.replace(demo_rescues="", demo_rescues_bc=True), model,
                               progress=False,
                               parts=tmp_path / "a")
    model = build_model(cfg, env)
    d = add_demonstrations(cfg, model, progress=False, parts=tmp_path / "b")
    env.close()
    assert d["rescues"]["into"] == "replay buffer"
    assert d["transitions"] == plain["transitions"]           # not among the demonstrations
    buffer = model.replay_buffer
    assert buffer.size() == len(commands)                     # but the agent's own rows
    np.testing.assert_allclose(buffer.actions[:len(commands), 0], 2.0 * commands - 1.0,
                               rtol=1e-6)
    assert buffer.dones[len(commands) - 1, 0] and not buffer.dones[:len(commands) - 1].any()
    with pytest.raises(ValueError, match="demo_rescues_bc = false needs demo_rescues"):
        _config("", demo_rescues_bc=False)
    with pytest.raises(ValueError, match="n_envs 1"):
        _config(path, demo_rescues_bc=False, n_envs=2)
    small = build_model(cfg.replace(buffer_size=10), make_train_env(cfg))
    with pytest.raises(ValueError, match="buffer_size 10"):
        add_demonstrations(cfg.replace(buffer_size=10), small, progress=False,
                           parts=tmp_path / "b")


class _Deciding:
    """A baseline with a trained agent's observe / decide / fly protocol (every
    ``action_repeat`` env steps), keeping what it decided and what it was told was flown."""

    action_repeat = 2

    def __init__(self, name):
        from types import SimpleNamespace
        self.law, self.name = make_baseline(name), name
        self.view = SimpleNamespace(frame_space=SimpleNamespace(shape=(4, 32, 32)))

    def reset(self, env=None):
        self.law.reset(env)
        self.env, self.count, self.decided, self.flown = env, 0, [], []

    def observe(self, obs):
        self.count += 1
        return (self.count - 1) % self.action_repeat == 0

    def decide(self, obs):
        self.decided.append(np.asarray(self.law.act(obs, self.env), dtype=np.float32))
        return self.decided[-1]

    def fly(self, action):
        self.flown.append(np.asarray(action, dtype=np.float32))


def test_a_takeover_flies_the_first_agent_then_the_second_and_tells_both(tmp_path):
    from alhat_mj.learning.ensemble import TakeoverAgent
    first, second = _Deciding("straight"), _Deciding("vector-field")
    commands, record = record_flight(TakeoverAgent(first, second, 5), SEED,
                                     {**ENV, "condition": "calm"})
    assert len(commands) == len(first.decided) == len(second.decided) > 5
    np.testing.assert_array_equal(commands[:5], np.stack(first.decided[:5]))
    np.testing.assert_array_equal(commands[5:], np.stack(second.decided[5:]))
    assert not np.array_equal(commands[5:], np.stack(first.decided[5:]))   # it did change
    for agent in (first, second):
        np.testing.assert_array_equal(np.stack(agent.flown), commands)
    with pytest.raises(ValueError, match="at must be an integer >= 0"):
        TakeoverAgent(first, second, -1)
    with pytest.raises(ValueError, match="member 1 must be a trained SAC policy"):
        TakeoverAgent(first, make_baseline("straight"), 3)
    other = _Deciding("straight")
    other.action_repeat = 3
    with pytest.raises(ValueError, match="action_repeat must match"):
        TakeoverAgent(first, other, 3)


def test_a_flight_with_a_start_keeps_its_transitions_from_there(rescue_file, tmp_path):
    path, commands, record = rescue_file
    _, flights = read_rescues(path)
    assert flights[0]["start"] == 0                         # written without one: all kept
    task = TaskConfig(**ENV).to_dict()
    late = tmp_path / "late.npz"
    write_rescues(late, [dict(flights[0], start=7)], task, 2, "f00", "a test")
    assert read_rescues(late)[1][0]["start"] == 7
    whole, _ = fly_rescues(_config(path), _Scale, None, progress=False)
    tail, summary = fly_rescues(_config(late), _Scale, None, progress=False)
    assert summary["kept"] == 1 and summary["transitions"] == len(commands) - 7
    for field, rows in whole.items():
        np.testing.assert_array_equal(tail[field], rows[7:])
    for bad in (-1, len(commands)):
        with pytest.raises(ValueError, match="0 <= start < decisions"):
            write_rescues(tmp_path / "b.npz", [dict(flights[0], start=bad)], task, 2, "f", "")


def _takeover_recorder():
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location(
        "record_takeovers",
        Path(__file__).resolve().parents[1] / "training" / "record_takeovers.py")
    recorder = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recorder)
    return recorder


def test_takeover_points_count_back_from_the_last_decision():
    recorder = _takeover_recorder()
    # 100 decisions of 0.2 s: the last is decision 99; 5 s back is 25 decisions earlier
    assert recorder.takeover_points(100, [10, 5], 0.2) == [(74, 5), (49, 10)]
    # points before decision 1 dropped, repeats kept once (the latest-first order)
    assert recorder.takeover_points(30, [1, 1.01, 5, 6, 20], 0.2) == [(24, 1), (4, 5)]


def test_the_takeover_recorder_finds_each_flights_rescuer_by_its_files(rescue_file, tmp_path):
    from alhat_mj.resources import policy_files_digest
    recorder = _takeover_recorder()
    path, _, _ = rescue_file
    _, flights = read_rescues(path)
    shipped, model, other = (tmp_path / n for n in ("shipped.zip", "model.zip", "other.zip"))
    for f, data in ((shipped, b"failing"), (model, b"rescuer"), (other, b"other")):
        f.write_bytes(data)
    rescues = tmp_path / "r.npz"
    write_rescues(rescues, [dict(flights[0], pilot_sha256=policy_files_digest(model))],
                  TaskConfig(**ENV).to_dict(), 2, policy_files_digest(shipped), "a test")
    jobs, meta = recorder.jobs_of(rescues, shipped, [other, model], [5.0])
    assert len(jobs) == 1 and jobs[0]["model"] == str(model) and jobs[0]["seed"] == SEED
    assert jobs[0]["task"]["condition"] == "calm" and jobs[0]["decision_s"] == pytest.approx(
        meta["task"]["control_timestep"] * 2)
    with pytest.raises(ValueError, match="--shipped .*not the policy files"):
        recorder.jobs_of(rescues, other, [model], [5.0])
    with pytest.raises(ValueError, match="--models: no model with the files of the pilots"):
        recorder.jobs_of(rescues, shipped, [other], [5.0])
