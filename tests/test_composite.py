"""Policies made of trained policies: the gated policy (``learning.gated``: the calm agent
until the frames-only wind estimate reaches the threshold, then the windy agent) and the
ensemble (``learning.ensemble``: the mean of its members' commands), the critic-guided policy
(``learning.guided``) and the brake-limited one (``learning.limited``: the symmetric brake
capped); loading their folders (``gated.json``, ``ensemble.json``, ``guided.json``,
``limited.json``) and their errors."""

import json

import numpy as np
import pytest

from alhat_mj.cli import main
from alhat_mj.evaluation import evaluate
from alhat_mj.learning import TrainConfig, train
from alhat_mj.learning.ensemble import EnsembleAgent
from alhat_mj.learning.gated import GatedAgent
from alhat_mj.learning.guided import CriticGuidedAgent
from alhat_mj.learning.policies import PolicyLoadError, load_policy, ship_policy

ENV = {"observation_backend": "analytic", "image_size": [32, 32]}
WINDY = {**ENV, "wind": [0.0, 3.0, 0.0]}


@pytest.fixture(scope="module")
def agents(tmp_path_factory):
    """Two tiny shipped policies on 32 x 32 frames: a plain one and one that sees its own wind
    estimate (the gated policy's usual pair; the ensemble's members)."""
    root = tmp_path_factory.mktemp("gated")
    folders = {}
    for name, extra in (("calm", {}), ("windy", {"wind_estimate": True})):
        cfg = TrainConfig(total_steps=40, learning_starts=20, buffer_size=200, batch_size=16,
                          eval_every=40, eval_episodes=1, checkpoint_every=40, env=ENV,
                          torch_threads=1, demo_policy="", bc_weight=0.0, history=(),
                          seed=len(folders), **extra)
        train(cfg, root / f"run_{name}", progress=False)
        folders[name] = ship_policy(root / f"run_{name}", root / name)
    return root, folders


def _gate(root, threshold, **extra):
    folder = root / f"gate_{threshold}"
    folder.mkdir(exist_ok=True)
    spec = {"calm": "../calm", "windy": "../windy", "threshold": threshold, **extra}
    (folder / "gated.json").write_text(json.dumps(spec))
    return folder


def _records(policy, seed=7, env_kwargs=WINDY):
    return [(r.outcome, r.length, r.episode_return, r.touchdown_position)
            for r in evaluate(policy, episodes=1, seed=seed, env_kwargs=env_kwargs,
                              progress=False).records]


def test_a_composite_teacher_must_decide_at_the_runs_period(agents):
    """A saved SAC policy teaches at the run's decision period (``PolicyTeacher``), but a
    composite one has no single view to set: at another period it is refused, naming the field
    and both periods; at its own it is taken."""
    from alhat_mj.learning.demonstrations import PolicyTeacher
    root, _ = agents
    gate = str(_gate(root, 1.0))
    cfg = TrainConfig(env=WINDY, demo_policy=gate, torch_threads=1)
    assert PolicyTeacher(gate, cfg).agent.action_repeat == 2
    with pytest.raises(ValueError, match=r"demo_policy .* decides every 2 env steps, the run "
                                         r"every 1 \(action_repeat\), and a composite"):
        PolicyTeacher(gate, cfg.replace(action_repeat=1))


def test_a_gate_never_reached_is_the_calm_agent_and_zero_is_the_windy_one(agents):
    """Threshold above any estimate: the calm agent's own episode; threshold 0: the windy
    agent's own episode from the first decision (its view saw the same frames and commands)."""
    root, folders = agents
    calm, windy = load_policy(folders["calm"], WINDY), load_policy(folders["windy"], WINDY)
    high = load_policy(_gate(root, 1e6), WINDY)
    assert isinstance(high, GatedAgent) and high.name == "gate_1000000.0"
    assert _records(high) == _records(calm)
    assert high.switched_at is None
    zero = load_policy(_gate(root, 0.0), WINDY)
    assert _records(zero) == _records(windy)
    assert zero.switched_at == 0
    # the evaluation records say when a gated policy switched
    info = [r.policy_info for r in evaluate(zero, 2, seed=7, env_kwargs=WINDY).records]
    assert [i["switched_at"] for i in info] == [0, 0] and all(i["peak_estimate"] > 0 for i in info)
    assert evaluate(high, 1, seed=7, env_kwargs=WINDY).records[0].policy_info["switched_at"] is None
    assert evaluate(calm, 1, seed=7, env_kwargs=WINDY).records[0].policy_info is None


def _commands(policy, seed=7, env_kwargs=WINDY):
    """The commands ``policy`` flies at its decisions in one episode of the plain env."""
    import gymnasium as gym

    from alhat_mj import ENV_ID
    env = gym.make(ENV_ID, **env_kwargs)
    obs, _ = env.reset(seed=seed)
    policy.reset(env.unwrapped)
    commands, done, k = [], False, 0
    while not done:
        action = policy.act(obs)
        if k % policy.action_repeat == 0:
            commands.append(np.array(action))
        obs, _, terminated, truncated, _ = env.step(action)
        done, k = terminated or truncated, k + 1
    env.close()
    return np.asarray(commands)


def test_the_gate_switches_once_on_the_frames_only_estimate(agents):
    """In a steady 3 m/s wind the estimate rises from zero and the gate switches once, after
    the first decision: until then the commands are the calm agent's own, from then on the
    windy agent's; the switch reads the same estimate as the windy agent's planes (both fed
    only the frames and the commands flown)."""
    root, folders = agents
    gate = load_policy(_gate(root, 0.5), WINDY)
    flown = _commands(gate)
    k = gate.switched_at
    assert k is not None and 0 < k < len(flown)
    assert gate.estimate.speed >= 0.5
    np.testing.assert_array_equal(gate.estimate.wind, gate.windy.view.wind.estimate.wind)
    calm = _commands(load_policy(folders["calm"], WINDY))
    np.testing.assert_array_equal(flown[:k], calm[:k])
    assert not np.array_equal(flown[k:k + 5], calm[k:k + 5])


@pytest.mark.parametrize("spec, match", [
    ({"threshold": -1.0}, "threshold must be a finite wind speed >= 0 m/s, got -1.0"),
    ({"threshold": "fast"}, "threshold must be a finite wind speed >= 0 m/s, got 'fast'"),
    ({"threshold": float("nan")}, "threshold must be a finite"),
    ({"speed": 1.0}, r"unknown field\(s\) \['speed'\]"),
    ({"threshold": None, "windy": "../nowhere"}, "nowhere"),
])
def test_bad_gates_are_refused_naming_the_field(agents, spec, match):
    root, _ = agents
    folder = root / "bad"
    folder.mkdir(exist_ok=True)
    full = {"calm": "../calm", "windy": "../windy", "threshold": 1.0, **spec}
    if full["threshold"] is None:
        full["threshold"] = 1.0
    (folder / "gated.json").write_text(json.dumps(full))
    with pytest.raises(PolicyLoadError, match=match):
        load_policy(folder, ENV)


def test_a_gate_must_pair_two_agents_of_one_kind(agents, tmp_path):
    root, folders = agents
    (tmp_path / "gated.json").write_text(json.dumps(
        {"calm": str(_gate(root, 1.0)), "windy": str(folders["windy"]), "threshold": 1.0}))
    with pytest.raises(PolicyLoadError, match="calm .* is itself gated"):
        load_policy(tmp_path, ENV)
    calm, windy = load_policy(folders["calm"], ENV), load_policy(folders["windy"], ENV)
    with pytest.raises(ValueError, match="windy must be a trained SAC policy"):
        GatedAgent(calm, load_policy("straight"), 1.0)
    windy.view.action_repeat = 4
    with pytest.raises(ValueError, match="action_repeat must match"):
        GatedAgent(calm, windy, 1.0)


def test_alhat_evaluate_takes_a_gated_folder(agents, tmp_path, capsys):
    root, _ = agents
    out = tmp_path / "gate.json"
    assert main(["evaluate", "--policy", str(_gate(root, 1.0)), "--episodes", "1", "--seed", "3",
                 "--backend", "analytic", "--set", "image_size=[32,32]", "--condition", "windy",
                 "--json", str(out), "--no-progress"]) == 0
    saved = json.loads(out.read_text())
    assert saved["episodes"] == 1 and saved["policy"] == "gate_1.0"


def _composite(root, file, spec, folder_name):
    """The folder ``root / folder_name`` holding ``spec`` as its ``file`` (ensemble.json,
    guided.json)."""
    folder = root / folder_name
    folder.mkdir(exist_ok=True)
    (folder / file).write_text(json.dumps(spec))
    return folder


def _ensemble(root, members, folder_name="ensemble", **extra):
    return _composite(root, "ensemble.json", {"members": members, **extra}, folder_name)


def test_an_ensemble_of_one_policy_twice_is_that_policy(agents):
    """The mean of two identical commands is the command: the member's own episode."""
    root, folders = agents
    twice = load_policy(_ensemble(root, ["../calm", "../calm"], "twice"), WINDY)
    assert isinstance(twice, EnsembleAgent) and twice.name == "twice"
    assert _records(twice) == _records(load_policy(folders["calm"], WINDY))


def test_an_ensemble_flies_the_mean_of_its_members_commands(agents, monkeypatch):
    """Each decision's command is the mean of what the members decide on the same frames, and
    every member's view records that command (not its own); the first decision, before any
    history differs, is the mean of the members' first commands flown alone; the episode is
    neither member's."""
    root, folders = agents
    both = load_policy(_ensemble(root, ["../calm", "../windy"], "both"), WINDY)
    decided, recorded = [], ([], [])
    for agent, seen in zip(both.members, recorded):
        def decide(obs, own=agent.decide):
            decided.append(own(obs))
            return decided[-1]
        def record(action, own=agent.view.record, seen=seen):
            seen.append(np.array(action))
            own(action)
        monkeypatch.setattr(agent, "decide", decide)
        monkeypatch.setattr(agent.view, "record", record)
    flown = _commands(both)
    decided = np.asarray(decided).reshape(len(flown), 2, 2)
    np.testing.assert_allclose(flown, decided.mean(axis=1), rtol=0, atol=1e-7)
    for seen in recorded:
        np.testing.assert_array_equal(np.asarray(seen), flown)
    alone = [_commands(load_policy(folders[k], WINDY)) for k in ("calm", "windy")]
    np.testing.assert_allclose(flown[0], (alone[0][0] + alone[1][0]) / 2, atol=1e-6)
    assert not any(np.array_equal(flown[:10], a[:10]) for a in alone)


@pytest.mark.parametrize("members, extra, match", [
    (["../calm"], {}, "members must be a list of two or more policy paths, got"),
    ("../calm", {}, "members must be a list of two or more"),
    (["../calm", 3], {}, "members must be a list of two or more"),
    (["../calm", "../windy"], {"weights": [1, 2]}, r"unknown field\(s\) \['weights'\]"),
    (["../calm", "../nowhere"], {}, "nowhere"),
])
def test_bad_ensembles_are_refused_naming_the_field(agents, members, extra, match):
    root, _ = agents
    with pytest.raises(PolicyLoadError, match=match):
        load_policy(_ensemble(root, members, "bad_ensemble", **extra), ENV)


def test_an_ensemble_must_hold_agents_of_one_kind(agents):
    root, folders = agents
    with pytest.raises(PolicyLoadError, match="member '../gate_1.0' is itself an ensemble or "
                                              "gated policy"):
        load_policy(_ensemble(root, ["../calm", f"../{_gate(root, 1.0).name}"], "nested"), ENV)
    calm, windy = load_policy(folders["calm"], ENV), load_policy(folders["windy"], ENV)
    with pytest.raises(ValueError, match="member 1 must be a trained SAC policy"):
        EnsembleAgent([calm, load_policy("straight")])
    with pytest.raises(ValueError, match="at least two policies, got 1"):
        EnsembleAgent([calm])
    windy.view.action_repeat = 4
    with pytest.raises(ValueError, match="action_repeat must match"):
        EnsembleAgent([calm, windy])


def test_alhat_evaluate_takes_an_ensemble_folder_with_its_members_camera(agents, tmp_path):
    from alhat_mj.learning.policies import SHIPPED_POLICY, policy_camera
    root, _ = agents
    shipped = _ensemble(tmp_path, [str(SHIPPED_POLICY)] * 2, "shipped_twice")
    assert policy_camera(shipped) == policy_camera(SHIPPED_POLICY) == {"fovy": 120.0,
                                                                        "edge_visible": True}
    folder = _ensemble(root, ["../calm", "../windy"], "cli_ensemble", name="pair")
    out = tmp_path / "ensemble.json"
    assert main(["evaluate", "--policy", str(folder), "--episodes", "1", "--seed", "3",
                 "--backend", "analytic", "--set", "image_size=[32,32]", "--condition", "windy",
                 "--json", str(out), "--no-progress"]) == 0
    assert json.loads(out.read_text())["policy"] == "pair"


def _guided(root, spec, folder_name="guided"):
    return _composite(root, "guided.json", spec, folder_name)


def test_a_guided_policy_without_samples_is_its_policy_and_is_seeded(agents):
    """Zero draws: the actor's mean is the only proposal, the plain agent's episode; with draws
    the episode is another, and the same every time it is flown (draws reseeded per episode)."""
    root, folders = agents
    plain = _records(load_policy(folders["windy"], WINDY))
    zero = load_policy(_guided(root, {"policy": "../windy", "samples": 0}, "g0"), WINDY)
    assert isinstance(zero, CriticGuidedAgent) and zero.name == "g0"
    assert _records(zero) == plain
    many = load_policy(_guided(root, {"policy": "../windy", "samples": 8, "seed": 3}, "g8"), WINDY)
    first = _records(many)
    assert first != plain and _records(many) == first


def test_a_guided_policy_flies_the_proposal_its_critics_rate_highest(agents, monkeypatch):
    """At every decision the command flown is rated by min(Q1, Q2) at least as high as the
    actor's mean on the same observation, and above it where it differs from the mean."""
    import torch as th
    root, _ = agents
    agent = load_policy(_guided(root, {"policy": "../calm", "samples": 8}, "g_check"), WINDY)
    seen = []
    def observation(obs, own=agent.view.observation):
        seen.append(own(obs))
        return seen[-1]
    monkeypatch.setattr(agent.view, "observation", observation)
    flown = _commands(agent)
    policy = agent.model
    with th.no_grad():
        obs = th.as_tensor(np.stack(seen)).float()
        mean = policy.actor(obs, deterministic=True)
        chosen = policy.scale_action(flown).astype(np.float32)
        rate = [th.min(th.cat(policy.critic(obs, th.as_tensor(a)), 1), 1).values.numpy()
                for a in (chosen, mean)]
    assert len(seen) == len(flown)
    assert np.all(rate[0] >= rate[1] - 1e-5)
    moved = np.abs(chosen - mean.numpy()).max(axis=1) > 1e-6
    assert moved.any() and np.all(rate[0][moved] > rate[1][moved] - 1e-5)


@pytest.mark.parametrize("spec, match", [
    ({"samples": -1}, "samples must be an integer >= 0, got -1"),
    ({"samples": 2.5}, "samples must be an integer >= 0, got 2.5"),
    ({"samples": True}, "samples must be an integer >= 0, got True"),
    ({"seed": -2}, "seed must be an integer >= 0, got -2"),
    ({"draws": 4}, r"unknown field\(s\) \['draws'\]"),
    ({"policy": "../nowhere"}, "nowhere"),
    ({"policy": "../gate_1.0"}, "is itself a composite policy"),
])
def test_bad_guided_policies_are_refused_naming_the_field(agents, spec, match):
    root, _ = agents
    _gate(root, 1.0)
    folder = _guided(root, {"policy": "../calm", "samples": 4, **spec}, "bad_guided")
    with pytest.raises(PolicyLoadError, match=match):
        load_policy(folder, ENV)


def test_a_guided_policy_is_flown_with_its_policys_camera(tmp_path):
    from alhat_mj.learning.policies import SHIPPED_POLICY, policy_camera
    folder = _guided(tmp_path, {"policy": str(SHIPPED_POLICY), "samples": 4})
    assert policy_camera(folder) == policy_camera(SHIPPED_POLICY) == {"fovy": 120.0,
                                                                       "edge_visible": True}


def test_limit_symmetric_cuts_only_the_deep_symmetric_brake():
    """delta_s = min(left, right) capped, both lowered by the excess: delta_a unchanged."""
    from alhat_mj.learning.limited import limit_symmetric
    np.testing.assert_allclose(limit_symmetric([0.9, 0.8], 0.7), [0.8, 0.7], atol=1e-6)
    np.testing.assert_allclose(limit_symmetric([1.0, 0.1], 0.7), [1.0, 0.1])   # a turn
    np.testing.assert_allclose(limit_symmetric([0.7, 0.7], 0.7), [0.7, 0.7])
    np.testing.assert_allclose(limit_symmetric([0.95, 0.95], 1.0), [0.95, 0.95])


def test_limit_differential_lowers_the_deeper_brake():
    from alhat_mj.learning.limited import limit_differential
    np.testing.assert_allclose(limit_differential([1.0, 0.1], 0.75), [0.85, 0.1], atol=1e-6)
    np.testing.assert_allclose(limit_differential([0.0, 0.9], 0.5), [0.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(limit_differential([0.6, 0.3], 0.5), [0.6, 0.3])


def _limited(root, spec, folder_name="limited"):
    return _composite(root, "limited.json", spec, folder_name)


def test_a_brake_limited_policy_at_one_is_its_policy(agents):
    from alhat_mj.learning.limited import BrakeLimitAgent
    root, folders = agents
    one = load_policy(_limited(root, {"policy": "../windy", "symmetric_max": 1.0}, "l1"), WINDY)
    assert isinstance(one, BrakeLimitAgent) and one.name == "l1"
    assert _records(one) == _records(load_policy(folders["windy"], WINDY))


def test_a_brake_limited_policy_flies_its_agents_turn_with_the_symmetric_brake_capped(
        agents, monkeypatch):
    """Every command flown is the agent's own decision on the same frames with min(left,
    right) capped and right - left kept; the view records the command flown; the cap binds in
    this episode, so the episode is not the agent's."""
    root, folders = agents
    cap = 0.05
    limited = load_policy(_limited(root, {"policy": "../calm", "symmetric_max": cap}, "l05"),
                          WINDY)
    decided, recorded = [], []
    def decide(obs, own=limited.agent.decide):
        decided.append(own(obs))
        return decided[-1]
    def record(action, own=limited.view.record):
        recorded.append(np.array(action))
        own(action)
    monkeypatch.setattr(limited.agent, "decide", decide)
    monkeypatch.setattr(limited.view, "record", record)
    flown = _commands(limited)
    own = np.asarray(decided)
    assert len(flown) == len(own) == len(recorded)
    np.testing.assert_array_equal(np.asarray(recorded), flown)
    assert np.all(flown.min(axis=1) <= cap + 1e-6)
    np.testing.assert_allclose(flown[:, 1] - flown[:, 0], own[:, 1] - own[:, 0], atol=1e-6)
    low = own.min(axis=1) <= cap
    np.testing.assert_array_equal(flown[low], own[low])
    assert (~low).any()
    monkeypatch.undo()
    assert _records(limited) != _records(load_policy(folders["calm"], WINDY))


@pytest.mark.parametrize("spec, match", [
    ({"symmetric_max": 0}, "symmetric_max must be finite and > 0, got 0.0"),
    ({"symmetric_max": -0.2}, "symmetric_max must be finite and > 0, got -0.2"),
    ({"symmetric_max": float("nan")}, "symmetric_max must be finite and > 0, got nan"),
    ({"symmetric_max": 1.5}, r"symmetric_max must be in \(0, 1\], got 1.5"),
    ({"symmetric_max": "deep"}, "could not convert string to float: 'deep'"),
    ({"differential_max": 0}, "differential_max must be finite and > 0, got 0.0"),
    ({"differential_max": 2}, r"differential_max must be in \(0, 1\], got 2"),
    ({"cap": 0.7}, r"unknown field\(s\) \['cap'\]"),
    ({"policy": "../nowhere"}, "nowhere"),
    ({"policy": "../gate_1.0"}, "is itself a composite policy"),
    ({"policy": 3}, "limited.json policy must be a policy path, got 3"),
])
def test_bad_brake_limited_policies_are_refused_naming_the_field(agents, spec, match):
    root, _ = agents
    _gate(root, 1.0)
    folder = _limited(root, {"policy": "../calm", "symmetric_max": 0.7, **spec}, "bad_limited")
    with pytest.raises(PolicyLoadError, match=match):
        load_policy(folder, ENV)


def test_a_brake_limited_policy_is_flown_with_its_policys_camera(tmp_path):
    from alhat_mj.learning.policies import SHIPPED_POLICY, policy_camera
    folder = _limited(tmp_path, {"policy": str(SHIPPED_POLICY), "symmetric_max": 0.7})
    assert policy_camera(folder) == policy_camera(SHIPPED_POLICY) == {"fovy": 120.0,
                                                                       "edge_visible": True}
