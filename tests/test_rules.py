"""Selection rules (``alhat rule``): the file's validation, the decision, and a rule applied
end to end with two baselines (its flights kept and reused)."""

import json

import pytest

from alhat_mj.cli import main
from alhat_mj.rules import apply_rule, load_rule, verdict

RULE = """
against = "straight"
alpha = 0.05
calm_slack = 1
task = { observation_backend = "analytic", image_size = [32, 32] }
wind = [{ condition = "windy", seed = 7, episodes = 3 }]
calm = [{ condition = "calm", seed = 7, episodes = 2 }]
"""


def _rule(tmp_path, text=RULE):
    path = tmp_path / "rule.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("change, match", [
    ('colour = "red"\n', r"unknown field\(s\) \['colour'\]"),
    ("alpha = 1.5\n", r"alpha must be in \(0, 1\), got 1.5"),
    ("calm_slack = -1\n", r"calm_slack must be an integer >= 0, got -1"),
    ('against = ""\n', "against must be a policy name or folder"),
])
def test_a_rule_file_is_checked_field_by_field(tmp_path, change, match):
    key = change.split(" ")[0]
    text = "\n".join(line for line in RULE.splitlines() if not line.startswith(key + " "))
    with pytest.raises(ValueError, match=match):
        load_rule(_rule(tmp_path, change + text))


@pytest.mark.parametrize("blocks, match", [
    ('wind = []', "wind must be a non-empty list of blocks"),
    ('wind = [{ condition = "gale", seed = 1, episodes = 2 }]',
     r"wind\[0\] condition must be one of \['breezy', 'calm', 'windy'\], got 'gale'"),
    ('wind = [{ condition = "windy", seed = -1, episodes = 2 }]', "seed must be an integer >= 0"),
    ('wind = [{ condition = "windy", seed = 1, episodes = 0 }]',
     "episodes must be an integer >= 1"),
    ('wind = [{ condition = "windy", seed = 1 }]', "must be a table with condition, seed and "),
    ('wind = [{ condition = "calm", seed = 7, episodes = 2 }]', "same condition and seed"),
])
def test_a_rule_s_blocks_are_checked(tmp_path, blocks, match):
    text = "\n".join(blocks if line.startswith("wind =") else line for line in RULE.splitlines())
    with pytest.raises(ValueError, match=match):
        load_rule(_rule(tmp_path, text))


def test_a_rule_s_task_parameters_are_checked_before_anything_flies(tmp_path):
    text = RULE.replace('image_size = [32, 32]', 'image_size = [32, 32], fovy = -5.0')
    with pytest.raises(ValueError, match="fovy"):
        load_rule(_rule(tmp_path, text))


def _pair(first, second, only_first, only_second, episodes=100):
    return dict(first="c", second="s", episodes=episodes, first_safe=first, second_safe=second,
                only_first_safe=only_first, only_second_safe=only_second,
                either_safe=first + only_second, neither_safe=episodes - first - only_second)


def test_the_verdict_needs_a_significant_wind_gain_and_calm_air_kept():
    strong = [_pair(90, 80, 12, 2), _pair(95, 88, 8, 1)]          # 20 against 3: p < 0.001
    weak = [_pair(90, 87, 6, 3)]                                 # more, but p = 0.51
    calm_kept, calm_lost = [_pair(95, 97, 1, 3)], [_pair(90, 97, 1, 8)]
    v = verdict(strong, calm_kept, alpha=0.05, calm_slack=4)
    assert v["wind_gain"] and v["calm_kept"] and v["passes"]
    assert (v["wind"]["first_safe"], v["wind"]["second_safe"]) == (185, 168)
    assert not verdict(weak, calm_kept, 0.05, 4)["passes"]
    v = verdict(strong, calm_lost, 0.05, 4)
    assert v["wind_gain"] and not v["calm_kept"] and not v["passes"]
    assert verdict(strong, calm_lost, 0.05, 7)["passes"]          # 90 >= 97 - 7
    fewer = [_pair(80, 90, 2, 12)]                               # significant, the wrong way
    assert not verdict(fewer, calm_kept, 0.05, 4)["wind_gain"]


def test_a_rule_applied_flies_both_policies_decides_and_reuses_its_flights(tmp_path,
                                                                            monkeypatch):
    rule = load_rule(_rule(tmp_path))
    out, lines = tmp_path / "out", []
    record = apply_rule(rule, "vector-field", out, progress=False, report=lines.append)
    names = sorted(p.name for p in out.iterdir())
    assert names == ["against_calm_7.json", "against_windy_7.json", "candidate_calm_7.json",
                     "candidate_windy_7.json", "flights.json", "rule.json", "verdict.json"]
    saved = json.loads((out / "verdict.json").read_text())
    assert saved["passes"] == record["passes"] and saved["candidate"] == "vector-field"
    windy = json.loads((out / "candidate_windy_7.json").read_text())
    assert windy["seed"] == 7 and windy["episodes"] == 3
    assert windy["task"]["condition"] == "windy" and windy["task"]["image_size"] == [32, 32]
    assert record["wind"]["episodes"] == 3 and record["calm"]["episodes"] == 2
    assert lines[-1].startswith("verdict: vector-field ")
    assert record["passes"] == (record["wind_gain"] and record["calm_kept"])

    import alhat_mj.parallel

    def not_again(*args, **kwargs):
        raise AssertionError("a kept flight was flown again")

    monkeypatch.setattr(alhat_mj.parallel, "evaluate_named", not_again)
    assert apply_rule(rule, "vector-field", out, progress=False,
                      report=lambda line: None)["wind"] == record["wind"]
    with pytest.raises(AssertionError, match="flown again"):     # another candidate: flown
        apply_rule(rule, "circle-heuristic", out, progress=False, report=lambda line: None)


def test_alhat_rule_exits_by_the_verdict_and_reports_a_bad_file(tmp_path, capsys):
    path = _rule(tmp_path)
    code = main(["rule", str(path), "--candidate", "straight", "--out", str(tmp_path / "o"),
                 "--no-progress"])
    assert code == 1                          # the same policy cannot beat itself
    assert "does not pass the rule" in capsys.readouterr().out
    assert main(["rule", str(_rule(tmp_path, "alpha = 2\n" + RULE.replace("alpha = 0.05", ""))),
                 "--candidate", "straight"]) == 2
    assert "alpha must be in (0, 1), got 2" in capsys.readouterr().err


def test_the_policy_to_beat_can_be_flown_first_and_is_then_reused(tmp_path, monkeypatch):
    path, out = _rule(tmp_path), tmp_path / "o"
    assert main(["rule", str(path), "--against-only", "--out", str(out), "--no-progress"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["against_calm_7.json",
                                                     "against_windy_7.json", "flights.json",
                                                     "rule.json"]
    assert json.loads((out / "rule.json").read_text()) == {"rule": str(path)}
    import alhat_mj.parallel
    flown = []
    real = alhat_mj.parallel.evaluate_named

    def recording(name, *args, **kwargs):
        flown.append(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(alhat_mj.parallel, "evaluate_named", recording)
    main(["rule", str(path), "--candidate", "vector-field", "--out", str(out), "--no-progress"])
    assert flown == ["vector-field", "vector-field"]          # the candidate's blocks only
    assert main(["rule", str(path), "--out", str(out)]) == 2    # neither side named


def test_a_flight_keeps_what_another_run_recorded_while_it_flew(tmp_path, monkeypatch):
    """Two runs on one folder (the --against-only side still flying when the candidate's
    starts): an entry that the other run adds to flights.json during a flight survives it."""
    import alhat_mj.parallel
    path, out = _rule(tmp_path), tmp_path / "o"
    real, flights = alhat_mj.parallel.evaluate_named, []

    def beside(name, *args, **kwargs):
        manifest = out / "flights.json"
        seen = json.loads(manifest.read_text()) if manifest.is_file() else {}
        manifest.write_text(json.dumps({**seen, f"other_{len(flights)}.json": {"policy": "x"}}))
        flights.append(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(alhat_mj.parallel, "evaluate_named", beside)
    assert main(["rule", str(path), "--against-only", "--out", str(out), "--no-progress"]) == 0
    assert sorted(json.loads((out / "flights.json").read_text())) == [
        "against_calm_7.json", "against_windy_7.json", "other_0.json", "other_1.json"]


def test_a_policy_s_fingerprint_follows_its_files_not_its_tables_or_run_state(tmp_path):
    from alhat_mj.rules import policy_fingerprint

    shipped = tmp_path / "shipped"
    shipped.mkdir()
    (shipped / "policy.safetensors").write_bytes(b"weights")
    (shipped / "metadata.json").write_text("{}")
    (shipped / "results.json").write_text("[1]")
    first = policy_fingerprint(str(shipped))
    (shipped / "results.json").write_text("[2]")            # a table regenerated: same policy
    assert policy_fingerprint(str(shipped)) == first
    (shipped / "policy.safetensors").write_bytes(b"retrained")
    assert policy_fingerprint(str(shipped)) != first
    run = tmp_path / "run"
    run.mkdir()
    (run / "best_model.zip").write_bytes(b"m")
    (run / "state.json").write_text("{}")
    before = policy_fingerprint(str(run))
    (run / "state.json").write_text('{"num_timesteps": 6}')  # the run goes on: same model
    assert policy_fingerprint(str(run)) == before
    (run / "model_6000.zip").write_bytes(b"n")               # a new model in the run
    assert policy_fingerprint(str(run)) != before
    assert policy_fingerprint(str(run / "best_model.zip")) != policy_fingerprint(
        str(run / "model_6000.zip"))
    assert policy_fingerprint("straight") is None
    assert policy_fingerprint(str(tmp_path / "x")) is None


def test_a_policy_changed_under_the_same_name_is_flown_again(tmp_path, monkeypatch, capsys):
    import alhat_mj.parallel
    import alhat_mj.rules

    rule, out = load_rule(_rule(tmp_path)), tmp_path / "o"
    files = {"now": "a"}
    monkeypatch.setattr(alhat_mj.rules, "policy_fingerprint",
                        lambda policy: files["now"] if policy == "vector-field" else None)
    apply_rule(rule, "vector-field", out, progress=False, report=lambda line: None)
    flown, real = [], alhat_mj.parallel.evaluate_named

    def recording(name, *args, **kwargs):
        flown.append(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(alhat_mj.parallel, "evaluate_named", recording)
    apply_rule(rule, "vector-field", out, progress=False, report=lambda line: None)
    assert flown == []                                       # the same files: kept
    files["now"] = "b"                                        # retrained in place
    apply_rule(rule, "vector-field", out, progress=False, report=lambda line: None)
    assert flown == ["vector-field", "vector-field"]          # both its blocks, again
    manifest = json.loads((out / "flights.json").read_text())
    assert manifest["candidate_windy_7.json"]["sha256"] == "b"
    # a manifest written before fingerprints were recorded: taken as it is, with a notice
    for entry in manifest.values():
        entry.pop("sha256")
    (out / "flights.json").write_text(json.dumps(manifest))
    flown.clear()
    apply_rule(rule, "vector-field", out, progress=False, report=lambda line: None)
    assert flown == [] and "before policy fingerprints were recorded" in capsys.readouterr().err
