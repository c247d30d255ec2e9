"""The fresh-seed ledger (``alhat pool``): a rule folder's flights read back as one letter per
episode, pooled per condition, written and read again, and what would miscount refused."""

import json

import pytest

from alhat_mj.cli import main
from alhat_mj.evaluation import wilson_interval
from alhat_mj.ledger import CODES, load_ledger, merge, pool, read_sources, write_ledger
from alhat_mj.rules import fly_against, load_rule
from alhat_mj.task.config import OUTCOMES

RULE = """
against = "straight"
task = { observation_backend = "analytic", image_size = [32, 32] }
wind = [{ condition = "windy", seed = 7, episodes = 4 }]
calm = [{ condition = "calm", seed = 7, episodes = 3 }]
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A rule folder in which ``straight`` flew windy 7-10 and calm 7-9."""
    root = tmp_path_factory.mktemp("rule")
    (root / "rule.toml").write_text(RULE)
    fly_against(load_rule(root / "rule.toml"), root / "out", progress=False)
    return root / "out"


def _block(condition="windy", seed=7, outcomes="sshh", task=None, rule="r"):
    return dict(condition=condition, seed=seed, episodes=len(outcomes), task=task or {},
                rule=rule, outcomes=outcomes)


def test_every_outcome_has_its_own_letter():
    assert sorted(CODES.values()) == sorted(OUTCOMES) and len(set(CODES)) == len(OUTCOMES)


def test_a_rule_folder_pools_to_its_flights_counts_and_round_trips(folder, tmp_path, capsys):
    ledger = read_sources([folder], "straight")
    assert [(b["condition"], b["seed"], b["episodes"]) for b in ledger["blocks"]] == [
        ("calm", 7, 3), ("windy", 7, 4)]
    assert ledger["blocks"][0]["task"] == {"observation_backend": "analytic",
                                           "image_size": [32, 32]}
    for condition, row in pool(ledger).items():
        flown = json.loads((folder / f"against_{condition}_7.json").read_text())["records"]
        assert row["episodes"] == len(flown)
        for outcome in OUTCOMES:
            assert row[outcome] == sum(r["outcome"] == outcome for r in flown)
        assert row["safe_ci95"] == wilson_interval(row["safe_landing"], row["episodes"])
    path = write_ledger(ledger, tmp_path / "ledger.json")
    assert load_ledger(path) == json.loads(json.dumps(ledger))
    again = read_sources([path, folder], "straight")      # the same blocks twice: counted once
    assert pool(again) == pool(ledger)
    assert main(["pool", str(folder), "--policy", "straight", "--write",
                 str(tmp_path / "w.json")]) == 0
    out = capsys.readouterr().out
    windy = pool(ledger)["windy"]
    assert f"| windy | 1 | 4 | {windy['safe_landing']} |" in out
    assert "ledger of 2 blocks written to" in out
    assert load_ledger(tmp_path / "w.json")["blocks"] == load_ledger(path)["blocks"]
    from alhat_mj.ledger import pool_text
    assert "NOT the files there now" not in pool_text(ledger, now=ledger["sha256"])
    moved = dict(ledger, sha256="a" * 64)                # the policy's files changed since
    assert "(NOT the files there now: bbbbbbbbbbbb)" in pool_text(moved, now="b" * 64)


def test_pooling_refuses_what_would_miscount(folder, tmp_path):
    with pytest.raises(ValueError, match="overlap: the same episodes would count twice"):
        merge("p", [([_block(seed=7), _block(seed=9, outcomes="ss")], "a")])
    with pytest.raises(ValueError, match="flown twice .* with different outcomes"):
        merge("p", [([_block()], "a"), ([_block(outcomes="ssss")], "a")])
    with pytest.raises(ValueError, match="different policy files"):
        merge("p", [([_block()], "a"), ([_block(seed=20)], "b")])
    with pytest.raises(ValueError, match=r"different policy files \(fingerprints \['None', 'a'\]"):
        merge("p", [([_block()], None), ([_block(seed=20)], "a")])
    with pytest.raises(ValueError, match="different tasks"):
        merge("p", [([_block(), _block(seed=20, task={"fovy": 90.0})], "a")])
    assert pool(merge("p", [([_block(), _block(condition="calm")], "a")]))["calm"][
        "episodes"] == 4                                   # other conditions may share seeds
    with pytest.raises(ValueError, match="holds no flights of policy 'vector-field'"):
        read_sources([folder], "vector-field")
    with pytest.raises(ValueError, match="not a rule folder"):
        read_sources([tmp_path], "straight")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(dict(policy="p", sha256="a", blocks=[_block(outcomes="sx")])))
    with pytest.raises(ValueError, match=r"blocks\[0\]: outcomes must be 2 letters of shfot"):
        load_ledger(bad)
    write_ledger(merge("p", [([_block()], "a")]), bad)
    with pytest.raises(ValueError, match="is of policy 'p', not 'straight'"):
        read_sources([bad], "straight")
    assert main(["pool", str(tmp_path / "missing.json")]) == 2
    with pytest.raises(ValueError, match=r"pool --write .*: is a folder, not a ledger file"):
        write_ledger(merge("p", [([_block()], "a")]), tmp_path)


def test_a_block_names_its_rule_as_the_repository_does(folder, tmp_path, monkeypatch):
    import shutil

    copy = tmp_path / "flown"
    shutil.copytree(folder, copy)
    (copy / "verdict.json").write_text(json.dumps({"rule": str(tmp_path / "rules" / "r.toml")}))
    monkeypatch.chdir(tmp_path)                  # the rule given by an absolute path here
    assert {b["rule"] for b in read_sources([copy], "straight")["blocks"]} == {"rules/r.toml"}
    (copy / "verdict.json").unlink()             # an --against-only folder: by its rule.json
    assert json.loads((copy / "rule.json").read_text()) == {"rule": str(folder.parent /
                                                                         "rule.toml")}
    assert {b["rule"] for b in read_sources([copy], "straight")["blocks"]} == {
        str(folder.parent / "rule.toml")}
    (copy / "rule.json").unlink()                # a folder of neither: named by itself
    assert {b["rule"] for b in read_sources([copy], "straight")["blocks"]} == {str(copy)}


def test_window_rates_run_across_blocks_in_seed_order_and_refuse_what_is_not_a_window():
    from alhat_mj.ledger import window_rates

    ledger = merge("p", [([_block(seed=10, outcomes="hhhh"), _block(seed=0, outcomes="sssh"),
                           _block(condition="calm", seed=0, outcomes="hhhh")], "a")])
    assert window_rates(ledger, "windy", 3) == [1.0, 0.0]       # sss|hhh, the last hh left out
    assert window_rates(ledger, "windy", 4) == [0.75, 0.0]      # sssh|hhhh
    assert window_rates(ledger, "windy", 1) == [1.0, 1.0, 1.0] + [0.0] * 5
    with pytest.raises(ValueError, match="window"):
        window_rates(ledger, "windy", 0)
    with pytest.raises(ValueError, match="window 9 is more than the 8 episodes of condition "
                                         "'windy'"):
        window_rates(ledger, "windy", 9)


def test_pool_plots_the_windows_and_marks_a_test_table_of_its_own_world(folder, tmp_path,
                                                                        capsys):
    ledger = read_sources([folder], "straight")
    shipped = tmp_path / "shipped.json"           # the straight glide's flights, as if shipped
    write_ledger(dict(ledger, policy="shipped"), shipped)
    table = tmp_path / "robustness.json"
    table.write_text(json.dumps(dict(world=ledger["blocks"][0]["task"], cells={
        "windy | sac": dict(safe_landing=0.5, seed=1000, episodes=200)})))
    png = tmp_path / "pool.png"
    assert main(["pool", str(shipped), "--plot", str(png), "--window", "2", "--test",
                 str(table)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    out = capsys.readouterr().out
    assert f"windows of 2 episodes plotted in {png}" in out
    assert "windy: 2 windows of 2, variance" in out and "chi-square homogeneity p = " in out
    assert main(["pool", str(folder), "--policy", "straight", "--plot", str(png), "--window",
                 "2", "--test", str(table)]) == 2     # the cells are the shipped policy's
    assert "the flights pooled are of 'straight'" in capsys.readouterr().err
    table.write_text(json.dumps(dict(world={"edge_visible": True}, cells={})))
    assert main(["pool", str(shipped), "--plot", str(png), "--test", str(table), "--window",
                 "2"]) == 2
    assert "is not the task of the flights pooled" in capsys.readouterr().err
    assert main(["pool", str(shipped), "--window", "2"]) == 2
    assert "--window and --test shape --plot" in capsys.readouterr().err
    assert main(["pool", str(folder), "--policy", "straight", "--plot", str(png),
                 "--window", "4"]) == 2          # calm holds 3 episodes: no window of 4
    assert "window 4 is more than the 3 episodes of condition 'calm'" in capsys.readouterr().err


def test_window_dispersion_tells_binomial_windows_from_blocks_that_differ():
    import numpy as np

    from alhat_mj.ledger import window_dispersion

    draws = np.random.default_rng(0).binomial(200, 0.9, size=400) / 200
    ratio, p = window_dispersion(list(draws), 0.9, 200)
    assert 0.8 < ratio < 1.2 and p > 0.01                 # a binomial's own spread
    ratio, p = window_dispersion([0.8, 1.0] * 20, 0.9, 200)
    assert ratio > 10 and p < 1e-6                         # blocks that differ
    assert np.isnan(window_dispersion([0.9], 0.9, 200)).all()
    assert np.isnan(window_dispersion([1.0, 1.0], 1.0, 200)).all()
