"""The `alhat` command line: glide figures as JSON, clear errors on bad input."""

import json
import re

import pytest

from alhat_mj.cli import main


def test_glide_json(capsys):
    assert main(["glide", "--brakes", "0", "0.5", "--duration", "30", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["engine"] == "mujoco" and out["brakes"] == [0.0, 0.5]
    assert out["turn_rate"] > 0 and out["turn_radius"] > 0
    for key in ("horizontal_speed", "sink_rate", "glide_ratio", "angle_of_attack"):
        assert out[key] > 0


def test_glide_text_with_wind(capsys):
    assert main(["glide", "--duration", "20", "--wind", "2", "0", "0"]) == 0
    out = capsys.readouterr().out
    assert "glide ratio" in out and "turn radius" in out and "straight" in out
    # a 2 m/s tailwind stretches the glide over the ground, not over the air
    air, ground = re.search(r"glide ratio +([0-9.]+) +\(over the air; ([0-9.]+) over the ground",
                            out).groups()
    assert float(ground) > float(air) + 0.3


@pytest.mark.parametrize("argv, message", [
    (["glide", "--brakes", "0", "1.5"], "right brake must be in [0, 1], got 1.5"),
    (["glide", "--duration", "-3"], "duration must be finite and > 0"),
    (["glide", "--duration", "5"], "fewer than 10 samples"),
])
def test_glide_bad_input(capsys, argv, message):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_glide_non_finite_rejected_by_parser(capsys):
    with pytest.raises(SystemExit):
        main(["glide", "--brakes", "nan", "0"])
    assert "brake must be finite" in capsys.readouterr().err


def test_bench_quick_json(capsys):
    assert main(["bench", "--quick", "--json", "--sections", "physics"]) == 0
    out = json.loads(capsys.readouterr().out)["physics"]
    assert out["full_over_bare"] == pytest.approx(out["full_step_us"] / out["bare_step_us"])
    assert out["physics_seconds_per_wall_second"] > 0


@pytest.mark.slow
def test_demo_runs_shipped_policy(tmp_path, capsys):
    """On demand: the README's main job on 2 episodes (needs the committed shipped policy)."""
    assert main(["demo", "--episodes", "2", "--videos", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "safe" in out.lower()
    assert any(tmp_path.glob("*.mp4")) and (tmp_path / "demo_tracks.png").is_file()


def test_evaluate_baseline_json(tmp_path, capsys):
    path = tmp_path / "eval.json"
    assert main(["evaluate", "--policy", "straight", "--episodes", "2", "--seed", "3",
                 "--backend", "analytic", "--json", str(path), "--no-progress"]) == 0
    data = json.loads(path.read_text())
    assert data["episodes"] == 2 and len(data["records"]) == 2
    assert [r["seed"] for r in data["records"]] == [3, 4]
    assert "safe" in capsys.readouterr().out.lower()


def test_bad_output_paths_are_refused_before_any_episode(tmp_path, capsys, monkeypatch):
    import alhat_mj.evaluation as evaluation

    def no_episodes(*args, **kwargs):
        raise AssertionError("an episode ran before the output path was checked")

    monkeypatch.setattr(evaluation, "evaluate", no_episodes)
    assert main(["evaluate", "--policy", "straight", "--json", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    monkeypatch.setattr("alhat_mj.rendering.record_episode", no_episodes)
    assert main(["render", "--policy", "straight", "--out", str(tmp_path / "x.webm")]) == 2
    assert "suffix must be one of" in capsys.readouterr().err
    assert not (tmp_path / "x.webm").exists()


def test_evaluate_unknown_policy_one_line(capsys):
    assert main(["evaluate", "--policy", "autopilot", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "autopilot" in err and "\n" not in err


def test_training_bench_with_demonstrations_and_bc(tmp_path):
    from alhat_mj.bench import training_bench
    cfg = tmp_path / "tiny.toml"
    cfg.write_text('batch_size = 16\ntorch_threads = 1\ndemo_policy = "straight"\n'
                   'demo_episodes = 5\nbc_weight = 0.4\n'
                   '[env]\nobservation_backend = "analytic"\nimage_size = [32, 32]\n')
    r = training_bench(decisions=20, gradient_steps=4, config_path=str(cfg))
    assert r["config"] == "tiny.toml" and r["demo_episodes_per_s"] > 0
    assert r["gradient_steps_per_s"] > 0 and r["env_steps_per_s_training"] == pytest.approx(
        2 * r["decisions_per_s_training"])


def test_compare_pairs_two_evaluations_on_their_shared_seeds(tmp_path, capsys):
    a, b = tmp_path / "calm.json", tmp_path / "windy.json"
    for path, condition, seed in ((a, "calm", 3), (b, "windy", 4)):
        assert main(["evaluate", "--policy", "straight", "--episodes", "3", "--seed", str(seed),
                     "--backend", "analytic", "--condition", condition, "--json", str(path),
                     "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["compare", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    # seeds 3-5 and 4-6 share 4 and 5; both runs are "straight", so the files name them
    assert out.startswith("2 shared episodes: calm ") and "only windy:" in out
    assert "exact McNemar p = " in out
    either = int(out.split("either lands ")[1].split()[0])
    neither = int(out.split("neither ")[1].split()[0])
    assert either + neither == 2
    assert main(["compare", str(a), str(tmp_path / "missing.json")]) == 2
    assert "is not an `alhat evaluate --json` file" in capsys.readouterr().err
    # more pairs: each pair's lines, then the pooled counts (the same pair twice: doubled)
    assert main(["compare", str(a), str(b), str(a), str(b)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 6 and lines[0] == lines[2] == out.splitlines()[0]
    assert lines[4].startswith("pooled over 2 pairs, 4 episodes: calm ")
    assert f"either lands {2 * either} " in lines[5]
    assert main(["compare", str(a), str(b), str(a)]) == 2
    assert "files come in pairs (A B [A2 B2 ...]), got 3" in capsys.readouterr().err


@pytest.mark.parametrize("engine", ["processes", "ray"])
def test_evaluate_with_workers_gives_the_serial_records(tmp_path, engine):
    serial, split = tmp_path / "serial.json", tmp_path / "split.json"
    common = ["evaluate", "--policy", "image-heuristic", "--episodes", "6", "--seed", "21",
              "--backend", "analytic", "--condition", "windy", "--no-progress"]
    assert main([*common, "--json", str(serial)]) == 0
    assert main([*common, "--workers", "2", "--parallel", engine, "--json", str(split)]) == 0
    a, b = json.loads(serial.read_text()), json.loads(split.read_text())
    assert a["records"] == b["records"] and a["task"] == b["task"]
    assert [r["seed"] for r in b["records"]] == list(range(21, 27))
    assert main([*common, "--workers", "0"]) == 2


def test_evaluation_chunks_cover_the_seeds_once():
    from alhat_mj.parallel import chunks

    for episodes, workers in ((1, 2), (7, 2), (200, 2), (5, 8)):
        parts = chunks(episodes, 100, workers)
        seeds = [s for start, count in parts for s in range(start, start + count)]
        assert seeds == list(range(100, 100 + episodes)) and all(c >= 1 for _, c in parts)


def test_a_worker_killed_mid_evaluation_fails_it_with_a_clear_error(tmp_path):
    """No table with episodes missing: a worker killed by SIGKILL fails the evaluation."""
    import subprocess
    import sys

    script = tmp_path / "kill.py"
    script.write_text(
        "import os, signal, subprocess, threading, time\n"
        "from alhat_mj.parallel import evaluate_parallel\n"
        "def killer():\n"
        "    while True:\n"
        "        time.sleep(0.5)\n"
        "        rows = [r.split(None, 2) for r in subprocess.run(['ps', '-eo', 'pid,ppid,args'],\n"
        "                capture_output=True, text=True).stdout.splitlines()[1:]]\n"
        "        server = {int(p) for p, pp, a in rows if int(pp) == os.getpid()}\n"
        "        workers = [int(p) for p, pp, a in rows if int(pp) in server]\n"
        "        if workers:\n"
        "            time.sleep(2.0)\n"
        "            os.kill(workers[0], signal.SIGKILL)\n"
        "            return\n"
        "if __name__ == '__main__':\n"
        "    threading.Thread(target=killer, daemon=True).start()\n"
        "    try:\n"
        "        r = evaluate_parallel('image-heuristic', 60, 0,\n"
        "                              {'observation_backend': 'analytic'}, workers=2,\n"
        "                              progress=False)\n"
        "        print('finished', len(r.records))\n"
        "    except RuntimeError as exc:\n"
        "        print('error:', exc)\n")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=600)
    assert "error: evaluate: a worker process died;" in proc.stdout, proc.stdout + proc.stderr
    assert "no partial result is reported" in proc.stdout


def test_robustness_with_workers_gives_the_serial_cells(tmp_path):
    runs = {}
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}"
        assert main(["robustness", "--policies", "straight", "--episodes", "3", "--seed", "40",
                     "--backend", "analytic", "--out", str(out), "--workers", workers,
                     "--no-progress"]) == 0
        runs[workers] = json.loads((out / "robustness.json").read_text())["cells"]
    assert runs["1"].keys() == runs["2"].keys() and len(runs["1"]) == 4
    for key in runs["1"]:
        assert runs["1"][key]["records"] == runs["2"][key]["records"]


def test_every_help_prints(capsys):
    """`alhat --help` and each command's --help print and exit 0 (argparse %-formats every help
    string: a bare "%" in one broke the top-level help)."""
    import argparse

    from alhat_mj.cli import build_parser
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert {"train", "evaluate", "robustness", "results", "bench"} <= set(sub.choices)
    for argv in ([], *([name] for name in sub.choices)):
        with pytest.raises(SystemExit) as exit_:
            main([*argv, "--help"])
        assert exit_.value.code == 0, argv
        assert "usage: alhat" in capsys.readouterr().out


def _wind_result(policy, safe_by_seed, speed_by_seed):
    from alhat_mj.evaluation import EpisodeRecord, EvaluationResult
    return EvaluationResult(policy, 0, len(safe_by_seed), [
        EpisodeRecord(s, "safe_landing" if ok else "hazard_landing", None, None, 0.0, 1, 0,
                      wind_speed=speed_by_seed[s]) for s, ok in safe_by_seed.items()])


def test_paired_by_wind_splits_the_pairs_by_the_episodes_mean_wind():
    """Each bin holds the seeds whose mean wind lies in it (the last bin closed, a speed above
    it left out), and its counts are ``paired_comparison``'s on those seeds alone."""
    from alhat_mj.evaluation import paired_by_wind
    speed = {0: 0.2, 1: 0.9, 2: 1.0, 3: 2.5, 4: 5.0, 5: 6.0}
    a = _wind_result("a", {0: True, 1: True, 2: False, 3: True, 4: True, 5: True}, speed)
    b = _wind_result("b", {0: False, 1: True, 2: True, 3: True, 4: False, 5: False}, speed)
    rows = paired_by_wind(a, b, [0, 1, 3, 5])
    assert [r["wind_bin"] for r in rows] == [(0.0, 1.0), (1.0, 3.0), (3.0, 5.0)]
    assert [r["episodes"] for r in rows] == [2, 2, 1]
    assert [(r["only_first_safe"], r["only_second_safe"]) for r in rows] == [(1, 0), (0, 1),
                                                                            (1, 0)]
    assert paired_by_wind(a, b, [3, 4]) == []        # no seed in [3, 4]: no row
    for bad in ([1], [0, float("nan")], [2, 1], [-1, 1]):
        with pytest.raises(ValueError, match="wind bin edges must be"):
            paired_by_wind(a, b, bad)
    calm = _wind_result("c", {0: True}, {0: None})
    with pytest.raises(ValueError, match="carry no wind speed"):
        paired_by_wind(calm, calm, [0, 1])


def test_compare_prints_each_wind_bin_under_its_pair(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for path, policy in ((a, "straight"), (b, "random")):
        assert main(["evaluate", "--policy", policy, "--episodes", "3", "--seed", "3",
                     "--backend", "analytic", "--condition", "windy", "--json", str(path),
                     "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["compare", str(a), str(b), "--wind-bins", "0", "5"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and lines[2].startswith("  mean wind 0-5 m/s, 3 episodes: straight ")
    assert lines[2].split(": ", 1)[1] == lines[0].split(": ", 1)[1]   # every windy seed in 0-5
    assert main(["compare", str(a), str(b), "--wind-bins", "3"]) == 2
    assert "wind bin edges must be" in capsys.readouterr().err
