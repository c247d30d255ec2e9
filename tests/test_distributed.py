"""Ray for real (issue 17): a local Ray instance with two CPUs, no mocks — evaluations as Ray
tasks give the serial records, a worker killed mid-evaluation is retried (or, without retries,
fails the evaluation with a clear error), an unreachable cluster is a clear error, and
``alhat sweep`` trains its trials as Ray Tune trials, aggregates them and resumes."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import ray

from alhat_mj import distributed
from alhat_mj.evaluation import evaluate
from alhat_mj.parallel import evaluate_named
from alhat_mj.results import policy_named, policy_task
from alhat_mj.sweep import Sweep, parse_grid, parse_seeds, run_sweep

ENV = {"observation_backend": "analytic", "condition": "windy"}
TINY = dict(total_steps=40, learning_starts=20, buffer_size=200, batch_size=16, eval_every=20,
            eval_episodes=1, checkpoint_every=40, torch_threads=1, demo_policy="",
            bc_weight=0.0, history=(),
            env={"observation_backend": "analytic", "image_size": [32, 32]})


@pytest.fixture(scope="module")
def local_ray():
    resources = distributed.connect(cpus=2)
    assert resources["CPU"] == 2
    yield
    ray.shutdown()


def _records(result):
    return [r.__dict__ for r in result.records]


def _serial(name, episodes, seed):
    task = policy_task(name, ENV)                  # a saved policy flies its own camera
    return evaluate(policy_named(name, task), episodes=episodes, seed=seed, env_kwargs=task)


def test_ray_evaluation_gives_the_serial_records(local_ray):
    for name, episodes in (("image-heuristic", 7), (None, 2)):      # None: the shipped SAC
        split = evaluate_named(name, episodes, 300, ENV, workers=2, progress=False,
                               engine="ray")
        assert _records(split) == _records(_serial(name, episodes, 300))
        assert [r.seed for r in split.records] == list(range(300, 300 + episodes))


def _parent(pid: int) -> int:
    """The parent of process ``pid`` (0 where it is gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return 0
    return int(stat.rsplit(")", 1)[1].split()[1])      # the field after the state


def _descends_from_this_process(pid: int) -> bool:
    """Whether ``pid`` was started, through any chain of parents, by this test process (the
    local Ray instance's raylet and its workers are), not by another run on the machine."""
    me = os.getpid()
    while pid > 1:
        pid = _parent(pid)
        if pid == me:
            return True
    return False


def _kill_first_chunk_worker(stop: threading.Event, killed: list) -> None:
    """SIGKILL the first worker of this test's own Ray instance seen running an evaluation
    chunk (never another run's on the same machine: a sweep or rule flying beside the tests)."""
    while not stop.is_set():
        for pid in os.listdir("/proc"):
            if not pid.isdigit():
                continue
            try:
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if b"alhat_evaluate_chunk" in cmdline and _descends_from_this_process(int(pid)):
                os.kill(int(pid), signal.SIGKILL)
                killed.append(int(pid))
                return
        time.sleep(0.02)


def _evaluate_while_killing(**kwargs):
    stop, killed = threading.Event(), []
    thread = threading.Thread(target=_kill_first_chunk_worker, args=(stop, killed), daemon=True)
    thread.start()
    try:
        return distributed.evaluate_ray("image-heuristic", 12, 400, ENV, workers=2,
                                        progress=False, **kwargs), killed
    finally:
        stop.set()
        thread.join()


def test_a_killed_ray_worker_is_retried_and_the_records_are_complete(local_ray):
    result, killed = _evaluate_while_killing(retries=2)
    assert killed, "no Ray worker was seen running a chunk (the test killed nothing)"
    assert _records(result) == _records(_serial("image-heuristic", 12, 400))


def test_a_killed_ray_worker_without_retries_fails_the_evaluation(local_ray):
    with pytest.raises(RuntimeError, match=r"episodes were not run \(no partial result"):
        _evaluate_while_killing(retries=0)


def test_an_unreachable_cluster_is_a_clear_error_within_seconds(tmp_path):
    t0 = time.time()
    proc = subprocess.run([sys.executable, "-m", "alhat_mj", "evaluate", "--policy", "straight",
                           "--episodes", "1", "--backend", "analytic", "--address",
                           "127.0.0.1:9", "--no-progress"], capture_output=True, text=True,
                          timeout=120, env={k: v for k, v in os.environ.items()
                                            if k != "RAY_ADDRESS"})
    assert proc.returncode == 2
    assert "cannot reach the Ray cluster at --address '127.0.0.1:9'" in proc.stderr
    assert time.time() - t0 < 60
    with pytest.raises(ValueError, match="--address must be HOST:PORT"):
        distributed._check_reachable("nohost")


def test_sweep_arguments_are_validated():
    assert parse_seeds("0-2") == (0, 1, 2) and parse_seeds("4,1") == (4, 1)
    for bad in ("x", "2,2", "-1", ""):
        with pytest.raises(ValueError, match="--seeds"):
            parse_seeds(bad)
    assert parse_grid(["history=[],[10,30]", "demo_policy=straight,image-heuristic"]) == {
        "history": ((), (10, 30)), "demo_policy": ("straight", "image-heuristic")}
    with pytest.raises(ValueError, match="KEY=V1,V2"):
        parse_grid(["shift"])
    with pytest.raises(ValueError, match="--seeds"):
        parse_grid(["seed=1,2"])
    with pytest.raises(ValueError, match="training parameter shift must be an integer >= 0"):
        Sweep(config=TINY, recipe="tiny", seeds=(0,), grid={"shift": (2, -1)})
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['shfit'\]"):
        Sweep(config=TINY, recipe="tiny", seeds=(0,), grid={"shfit": (2,)})


def test_sweep_trains_its_trials_on_tune_aggregates_and_resumes(local_ray, tmp_path):
    sweep = Sweep(config=TINY, recipe="tiny", seeds=(0, 1), grid={"shift": (0, 2)},
                  test_episodes=2, test_seed=9000)
    summary = run_sweep(sweep, tmp_path, progress=False)
    assert not summary["missing"]
    assert sorted(summary["groups"]) == ["shift=0", "shift=2"]
    trials = sorted(p.name for p in (tmp_path / "trials").iterdir())
    assert trials == ["shift=0,seed=0", "shift=0,seed=1", "shift=2,seed=0", "shift=2,seed=1"]
    for name in trials:          # each trial is a complete run of its own config
        folder = tmp_path / "trials" / name
        config = json.loads((folder / "config.json").read_text())
        assert (config["shift"], config["seed"]) == (int(name[6]), int(name[-1]))
        assert json.loads((folder / "test.json").read_text())["episodes"] == 2
        assert not (folder / "checkpoints").exists()          # dropped once tested
    group = summary["groups"]["shift=2"]
    tests = [json.loads((tmp_path / "trials" / f"shift=2,seed={s}" / "test.json").read_text())
             ["safe_landing"] for s in (0, 1)]
    assert group["test_safe"]["per_seed"] == tests
    assert group["test_safe"]["mean"] == pytest.approx(sum(tests) / 2)
    assert summary["comparison"]["first"] == "shift=0"
    assert (tmp_path / "curves.png").stat().st_size > 0
    assert "| shift=2 | 2/2 |" in (tmp_path / "summary.md").read_text()

    # resumed: a finished trial is not run again, an unfinished one is finished
    done = tmp_path / "trials" / "shift=0,seed=0" / "state.json"
    stamp = done.stat().st_mtime_ns
    (tmp_path / "trials" / "shift=2,seed=1" / "test.json").unlink()
    again = run_sweep(sweep, tmp_path, progress=False)
    assert done.stat().st_mtime_ns == stamp
    assert again["groups"]["shift=2"]["test_safe"]["per_seed"] == tests
    with pytest.raises(ValueError, match="holds another sweep"):
        run_sweep(Sweep(config=TINY, recipe="tiny", seeds=(0, 1, 2)), tmp_path, progress=False)


def test_without_ray_the_evaluation_runs_on_local_processes_and_says_so_once(monkeypatch,
                                                                            capsys):
    from alhat_mj import parallel
    monkeypatch.setattr(distributed, "available", lambda: False)
    monkeypatch.setattr(parallel, "_NOTICE_SHOWN", False)
    for _ in range(2):
        split = evaluate_named("straight", 3, 50, ENV, workers=2, progress=False)
        assert _records(split) == _records(_serial("straight", 3, 50))
    assert capsys.readouterr().err.count("Ray is not installed") == 1
    with pytest.raises(ValueError, match="Ray is not installed"):
        evaluate_named("straight", 3, 50, ENV, workers=2, progress=False, engine="ray")
    with pytest.raises(ValueError, match="needs the Ray engine"):
        evaluate_named("straight", 3, 50, ENV, progress=False, address="127.0.0.1:9",
                       engine="processes")


def test_the_scale_out_bench_reports_each_section():
    from alhat_mj.bench_scale import collection_bench, format_scale
    c = collection_bench(steps=5, backends=("analytic",))
    rates = c["transitions_per_s"]["analytic"]
    assert set(rates) == {"1", "2"} and c["speedup"]["analytic"]["1"] == 1.0
    assert all(rate > 0 for rate in rates.values())
    assert format_scale({"collection": c})[1].startswith("  analytic n_envs 1")


def test_without_ray_a_sweep_runs_its_trials_one_after_another(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(distributed, "available", lambda: False)
    sweep = Sweep(config=TINY, recipe="tiny", seeds=(3,), test_episodes=1, test_seed=9000)
    summary = run_sweep(sweep, tmp_path, progress=False)
    assert "the trials run one after another" in capsys.readouterr().out
    assert list(summary["groups"]) == ["tiny"] and not summary["missing"]
    assert summary["groups"]["tiny"]["best_validation"]["per_seed"][0] in (0.0, 1.0)
    with pytest.raises(ValueError, match="--address"):
        run_sweep(Sweep(config=TINY, recipe="tiny", seeds=(4,)), tmp_path / "b",
                  address="127.0.0.1:9", progress=False)


def test_a_sweep_flies_the_demonstrations_of_trials_that_differ_in_learning_once(monkeypatch,
                                                                                 tmp_path):
    monkeypatch.setattr(distributed, "available", lambda: False)
    config = dict(TINY, demo_policy="straight", demo_episodes=2, bc_weight=0.4)
    sweep = Sweep(config=config, recipe="tiny", seeds=(3,), grid={"shift": (0, 2)},
                  test_episodes=0)
    run_sweep(sweep, tmp_path / "sweep", progress=False, demo_cache=tmp_path / "cache")
    assert len([p for p in (tmp_path / "cache").iterdir() if p.is_dir()]) == 1
    taken = [json.loads((tmp_path / "sweep" / "trials" / f"shift={s},seed=3" / "state.json")
                        .read_text())["demonstrations"].get("from_cache") for s in (0, 2)]
    assert taken[0] is None and taken[1] is not None       # the second trial took the first's
