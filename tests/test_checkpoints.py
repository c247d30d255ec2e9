"""Checkpoints as one unit: a training process killed at several points (inside the checkpoint
write included) resumes from the newest complete checkpoint without losing what it held; the
run folder's lock; the resumed env's random stream and the interrupted episode."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from alhat_mj.learning import TrainConfig, train
from alhat_mj.learning.checkpoints import RunLock, latest_checkpoint

ENV = {"observation_backend": "analytic", "image_size": [32, 32]}
CONFIG = dict(total_steps=180, learning_starts=30, buffer_size=500, batch_size=16,
              eval_every=60, eval_episodes=1, checkpoint_every=60, env=ENV, torch_threads=1,
              demo_policy="", bc_weight=0.0, history=())

# run in a child process: train, and die (os._exit, no clean-up) at ``point`` of the work
# at 120 decisions
CHILD = textwrap.dedent("""
    import os, sys, json
    from pathlib import Path
    from alhat_mj.learning import TrainConfig, train, checkpoints, monitors
    out, point = Path(sys.argv[1]), sys.argv[2]
    cfg = TrainConfig(**json.loads(sys.argv[3]))

    def die():
        os._exit(9)

    if point == "after-validation":            # model_120, best, curve written; no checkpoint
        write = monitors.write_curve
        def write_then_die(rows, path):
            write(rows, path)
            if rows and rows[-1]["decisions"] == 120:
                die()
        monitors.write_curve = write_then_die
    if point == "inside-buffer-write":          # half a replay buffer on disk
        from stable_baselines3 import SAC
        save = SAC.save_replay_buffer
        def save_half(self, path):
            if self.num_timesteps == 120:
                Path(path).write_bytes(b"half a buffer")
                die()
            save(self, path)
        SAC.save_replay_buffer = save_half
    if point == "before-pointer":               # step_120 complete, pointer still at step_60
        write_text = checkpoints.atomic_write_text
        def write_or_die(path, text):
            if path.name == checkpoints.POINTER and "step_120" in text:
                die()
            write_text(path, text)
        checkpoints.atomic_write_text = write_or_die
    train(cfg, out, progress=False)
""")


def _killed_run(tmp_path, point):
    out = tmp_path / point
    proc = subprocess.run([sys.executable, "-c", CHILD, str(out), point, json.dumps(CONFIG)],
                          capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, MUJOCO_GL="egl"))
    assert proc.returncode == 9, proc.stderr[-2000:]
    return out


@pytest.mark.parametrize("point, resumes_at", [("after-validation", 60),
                                                ("inside-buffer-write", 60),
                                                ("before-pointer", 120)])
def test_a_killed_run_resumes_from_its_newest_complete_checkpoint(tmp_path, point, resumes_at):
    out = _killed_run(tmp_path, point)
    _, _, state = latest_checkpoint(out, report=lambda line: None)
    assert state["num_timesteps"] == resumes_at
    model = train(TrainConfig(**CONFIG), out, resume=True, progress=False)
    assert model.num_timesteps == 180
    assert model.replay_buffer.size() == 180          # every transition once, none lost
    final = json.loads((out / "state.json").read_text())
    assert [r["decisions"] for r in final["curve"]] == [60, 120, 180]
    assert final["resumed"][0]["at_decisions"] == resumes_at
    rows = (out / "curve.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["60", "120", "180"]
    best = out / f"model_{final['best']['decisions']}.zip"
    assert (out / "best_model.zip").read_bytes() == best.read_bytes()
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["step_120", "step_180"]
    assert not list(out.rglob("*.tmp*"))


def test_a_damaged_checkpoint_falls_back_to_the_previous(tmp_path):
    out = tmp_path / "run"
    train(TrainConfig(**dict(CONFIG, total_steps=120)), out, progress=False)
    (out / "checkpoints" / "step_120" / "replay_buffer.pkl").write_bytes(b"truncated")
    lines = []
    model_file, _, state = latest_checkpoint(out, report=lines.append)
    assert state["num_timesteps"] == 60 and model_file.parent.name == "step_60"
    assert lines == ["--resume: skipping the checkpoint step_120 (replay_buffer.pkl does not "
                     "match its sha256)"]


def test_a_second_run_on_the_same_folder_is_refused(tmp_path):
    out = tmp_path / "run"
    with RunLock(out):
        with pytest.raises(ValueError, match=rf"in use by another training process \(pid "
                                             rf"{os.getpid()}\)"):
            train(TrainConfig(**CONFIG), out, progress=False)
    assert not (out / "config.json").exists()          # nothing of the refused run written


def test_resume_continues_the_random_stream_and_ends_the_interrupted_episode(tmp_path):
    from alhat_mj.learning.train import _resume
    from alhat_mj.learning.view import make_train_env

    cfg = TrainConfig(**dict(CONFIG, total_steps=70, checkpoint_every=70, eval_every=70))
    out = tmp_path / "run"
    train(cfg, out, progress=False)
    _, _, state = latest_checkpoint(out)
    fresh = make_train_env(cfg)
    fresh.reset(seed=cfg.seed)
    first_hazards = fresh.unwrapped.task.hazards.centers.copy()
    env = make_train_env(cfg)
    env.reset(seed=cfg.seed)
    model, _ = _resume(cfg.replace(total_steps=100), out, env)
    task = model.get_env().envs[0].unwrapped.task
    assert task.random.get_state()[1].tolist() == state["env_random_states"][0][1]
    model.get_env().reset()                 # what learn() does first: the next episode, drawn
    assert not np.array_equal(task.hazards.centers, first_hazards)
    buffer = model.replay_buffer
    last = (buffer.pos - 1) % buffer.buffer_size
    assert buffer.timeouts[last].all() or buffer.dones[last].all()
    with pytest.raises(ValueError, match="total_steps 50 is below the 70 decisions"):
        train(cfg.replace(total_steps=50), out, resume=True, progress=False)
    # the resume to 100 above extended the run's config; the refused one left it alone
    assert json.loads((out / "config.json").read_text())["total_steps"] == 100


def test_a_full_disk_costs_the_checkpoint_not_the_run(tmp_path, monkeypatch, capsys):
    import errno

    from stable_baselines3 import SAC

    save = SAC.save_replay_buffer

    def full_at_120(self, path):
        if self.num_timesteps == 120:
            with open(path, "wb") as f:
                f.write(b"part of a buffer")
            raise OSError(errno.ENOSPC, "No space left on device")
        save(self, path)

    monkeypatch.setattr(SAC, "save_replay_buffer", full_at_120)
    out = tmp_path / "run"
    train(TrainConfig(**CONFIG), out, progress=False)
    state = json.loads((out / "state.json").read_text())
    assert state["num_timesteps"] == 180                        # the run went on to its end
    assert [f["decisions"] for f in state["checkpoint_failures"]] == [120]
    assert "checkpoint at 120 decisions was not written" in capsys.readouterr().err
    names = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert names == ["step_180", "step_60"]                     # nothing half-written left
    assert (out / "final_model.zip").is_file() and (out / "model_120.zip").is_file()
    assert latest_checkpoint(out, report=lambda line: None)[0].parent.name == "step_180"


def test_a_run_killed_after_its_demonstrations_resumes_without_collecting_them_again(
        tmp_path, monkeypatch):
    from stable_baselines3 import SAC

    train_module = sys.modules["alhat_mj.learning.train"]     # the module, not the function
    cfg = TrainConfig(**dict(CONFIG, total_steps=60, demo_policy="image-heuristic",
                             demo_episodes=1))

    def killed(self, *args, **kwargs):
        raise KeyboardInterrupt            # stopped before the first checkpoint_every

    monkeypatch.setattr(SAC, "learn", killed)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        train(cfg, out, progress=False)
    _, _, state = latest_checkpoint(out)
    assert state["num_timesteps"] == 0
    collected = state["demonstrations"]["transitions"]
    assert collected > 20
    monkeypatch.undo()

    def not_again(*args, **kwargs):
        raise AssertionError("demonstrations collected a second time")

    monkeypatch.setattr(train_module, "add_demonstrations", not_again)
    model = train(cfg, out, resume=True, progress=False)
    assert model.num_timesteps == 60 and model.replay_buffer.size() == 60
    assert model.replay_buffer.demos.size() == collected
    final = json.loads((out / "state.json").read_text())
    assert final["demonstrations"]["transitions"] == collected
    assert final["resumed"][0]["at_decisions"] == 0
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["step_0", "step_60"]


def test_a_run_stopped_during_its_demonstrations_takes_them_up_where_they_stopped(
        tmp_path, monkeypatch):
    from alhat_mj.learning.demonstrations import collect_demonstrations, parts_summary

    demonstrations = sys.modules["alhat_mj.learning.demonstrations"]
    monkeypatch.setattr(demonstrations, "PART_EPISODES", 4)
    cfg = TrainConfig(**dict(CONFIG, total_steps=60, demo_policy="image-heuristic",
                             demo_episodes=12))
    save = demonstrations._save_part

    def save_then_stop(parts, index, *args):
        save(parts, index, *args)
        if index == 1:
            raise KeyboardInterrupt         # stopped after 8 of the 12 episodes

    monkeypatch.setattr(demonstrations, "_save_part", save_then_stop)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        train(cfg, out, progress=False)
    assert parts_summary(out / "demonstrations")[0] == 8
    with pytest.raises(ValueError, match=r"stopped during its demonstrations \(8 episodes"):
        train(cfg, out, progress=False)                  # not started afresh over them
    monkeypatch.setattr(demonstrations, "_save_part", save)
    seeds, make = [], demonstrations.make_train_env

    def recording(config):
        env = make(config)
        reset = env.reset

        def reset_recorded(*, seed=None, **kwargs):
            seeds.append(seed)
            return reset(seed=seed, **kwargs)
        env.reset = reset_recorded
        return env

    monkeypatch.setattr(demonstrations, "make_train_env", recording)
    model = train(cfg, out, resume=True, progress=False)
    assert seeds == [cfg.demo_seed + i for i in range(8, 12)]     # only the 4 not flown
    state = json.loads((out / "state.json").read_text())
    assert state["demonstrations"]["episodes"] == 12 and state["demonstrations"]["taken_up"] == 8
    assert state["resumed"][0]["demonstration_episodes"] == 8
    assert model.num_timesteps == 60 and not (out / "demonstrations").exists()
    # exactly the transitions of a collection that ran through
    through, _, _ = collect_demonstrations(cfg, model, progress=False)
    demos, n = model.replay_buffer.demos, through.size()
    assert demos.size() == n > 0
    for field in ("observations", "next_observations", "actions", "rewards", "dones"):
        assert np.array_equal(getattr(demos, field)[:n], getattr(through, field)[:n]), field


def test_resume_of_a_run_stopped_before_it_saved_anything_starts_it(tmp_path, monkeypatch,
                                                                      capsys):
    demonstrations = sys.modules["alhat_mj.learning.demonstrations"]
    cfg = TrainConfig(**dict(CONFIG, total_steps=60, demo_policy="image-heuristic",
                             demo_episodes=2))

    def stop(*args):
        raise KeyboardInterrupt              # in the first demonstration part, nothing saved

    monkeypatch.setattr(demonstrations, "_save_part", stop)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        train(cfg, out, progress=False)
    monkeypatch.undo()
    with pytest.raises(ValueError, match="only total_steps, device may change"):
        train(cfg.replace(seed=1), out, resume=True, progress=False)
    model = train(cfg, out, resume=True, progress=True)
    assert "stopped before it saved anything; it starts from its beginning" in \
        capsys.readouterr().out
    assert model.num_timesteps == 60
    state = json.loads((out / "state.json").read_text())
    assert state["demonstrations"]["episodes"] == 2 and "taken_up" not in state["demonstrations"]


def test_saved_demonstration_parts_must_run_without_a_gap(tmp_path):
    from alhat_mj.learning.demonstrations import saved_parts

    for name in ("part_0000.npz", "part_0002.npz", ".part_0001.123.tmp.npz"):
        (tmp_path / name).write_bytes(b"")
    with pytest.raises(ValueError, match=r"not part_0000 \.\.\. part_0001 .*part_0002"):
        saved_parts(tmp_path)
    assert not (tmp_path / ".part_0001.123.tmp.npz").exists()   # a half write, removed
    (tmp_path / "part_0002.npz").rename(tmp_path / "part_0001.npz")
    assert [p.name for p in saved_parts(tmp_path)] == ["part_0000.npz", "part_0001.npz"]
    assert saved_parts(tmp_path / "none") == [] and saved_parts(None) == []
