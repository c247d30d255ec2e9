"""Training smoke test (save, resume, ship, reload, evaluate) and policy-loading errors."""

import json

import gymnasium as gym
import numpy as np
import pytest

from alhat_mj import ENV_ID
from alhat_mj.cli import main
from alhat_mj.evaluation import evaluate
from alhat_mj.learning import TrainConfig, train
from alhat_mj.learning.policies import PolicyLoadError, load_policy, ship_policy
from alhat_mj.learning.view import pool_frames

ENV = {"observation_backend": "analytic", "image_size": [32, 32]}
BC_TEST_WEIGHT = 50.0
#: plain SAC from the 4-frame stack: the base recipe without demonstrations and memory
PLAIN = dict(demo_policy="", bc_weight=0.0, history=())


def _tiny(**changes) -> TrainConfig:
    """A 40-decision run of the base recipe on 32 x 32 frames, validated once."""
    return TrainConfig(**{**dict(total_steps=40, learning_starts=20, buffer_size=200,
                                 batch_size=16, eval_every=40, eval_episodes=1,
                                 checkpoint_every=40, env=ENV, torch_threads=1), **changes})


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cfg = TrainConfig(total_steps=120, learning_starts=60, buffer_size=500, batch_size=32,
                      eval_every=60, eval_episodes=1, checkpoint_every=60, env=ENV,
                      torch_threads=1, **PLAIN)
    train(cfg, out, progress=False)
    return cfg, out


def test_run_folder_contents(run):
    cfg, out = run
    for name in ("config.json", "checkpoint.json", "state.json", "checkpoints/step_120/model.zip",
                 "checkpoints/step_120/replay_buffer.pkl", "checkpoints/step_120/state.json",
                 "best_model.zip", "curve.csv", "final_model.zip", "model_60.zip", "model_120.zip"):
        assert (out / name).is_file(), name
    assert json.loads((out / "checkpoint.json").read_text()) == {"latest": "step_120"}
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["step_120", "step_60"]
    assert not list(out.rglob("*.tmp*"))
    assert any((out / "tensorboard").rglob("events.out.tfevents.*"))
    state = json.loads((out / "state.json").read_text())
    assert state["num_timesteps"] == 120 and len(state["curve"]) == 2
    best = out / f"model_{state['best']['decisions']}.zip"
    assert (out / "best_model.zip").read_bytes() == best.read_bytes()
    assert state["provenance"]["env_id"] == "alhat_mj/ParafoilALHAT-v0"
    assert state["peak_rss_mb"] > 0


def test_resume_continues_with_buffer(run):
    cfg, out = run
    model = train(cfg.replace(total_steps=150), out, resume=True, progress=False)
    assert model.num_timesteps == 150 and model.replay_buffer.size() == 150
    with pytest.raises(ValueError, match=r"batch_size"):
        train(cfg.replace(total_steps=160, batch_size=64), out, resume=True, progress=False)


def test_a_resumed_run_keeps_the_task_it_began_with(run, capsys):
    """A run records every task parameter, defaults included; resuming it with a task that
    differs (here: a default changed since, simulated on the record) is refused, naming the
    parameter; a run that recorded none resumes with a warning."""
    from alhat_mj.learning.train import check_task
    cfg, out = run
    state = json.loads((out / "state.json").read_text())
    assert state["task"]["initial_velocity"] == "trim-air"
    check_task(state, cfg, out)                                   # the same task: silent
    old = dict(state, task=dict(state["task"], initial_velocity="table1"))
    with pytest.raises(ValueError, match="initial_velocity 'table1' -> 'trim-air'"):
        check_task(old, cfg, out)
    # the two trim starts are the same task in still air (this run's is calm)
    check_task(dict(state, task=dict(state["task"], initial_velocity="trim")), cfg, out)
    check_task({k: v for k, v in state.items() if k != "task"}, cfg, out)
    assert "recorded no task defaults" in capsys.readouterr().err


def test_ship_reload_evaluate_deterministic(run, tmp_path):
    cfg, out = run
    dest = ship_policy(out, tmp_path / "policy")
    meta = json.loads((dest / "metadata.json").read_text())
    assert meta["env_observation_shape"] == [4, 32, 32] and meta["pool"] == 2
    assert meta["recipe"] == "training/configs/default.toml" and meta["demonstrations"] is None
    assert meta["provenance"]["commit"] is None or len(meta["provenance"]["commit"]) == 40
    assert meta["validation"] == meta["best_validation"] and meta["source"] == "best_model.zip"
    # a model validated part-way is shipped with its own validation row
    early = json.loads(
        (ship_policy(out, tmp_path / "early", which="model_60.zip") / "metadata.json").read_text()
    )
    assert early["validation"]["decisions"] == 60 and early["source"] == "model_60.zip"
    agent = load_policy(dest, ENV)
    a = evaluate(agent, episodes=1, seed=7, env_kwargs=ENV)
    b = evaluate(load_policy(dest, ENV), episodes=1, seed=7, env_kwargs=ENV)
    assert a.to_dict()["records"] == b.to_dict()["records"]
    assert a.records[0].outcome in (
        "safe_landing",
        "hazard_landing",
        "flipped",
        "out_of_bounds",
        "time_limit",
    )


def test_a_run_and_its_models_load_without_shipping(run, tmp_path):
    """``--policy RUN`` loads the run's best model and ``--policy RUN/model_N.zip`` that model,
    acting exactly as the shipped copy; a folder that is neither a run nor shipped is refused."""
    cfg, out = run
    shipped = evaluate(
        load_policy(ship_policy(out, tmp_path / "p60", which="model_60.zip"), ENV),
        episodes=1,
        seed=7,
        env_kwargs=ENV,
    )
    direct = evaluate(load_policy(out / "model_60.zip", ENV), episodes=1, seed=7, env_kwargs=ENV)
    assert direct.to_dict()["records"] == shipped.to_dict()["records"]
    best = evaluate(load_policy(out, ENV), episodes=1, seed=7, env_kwargs=ENV)
    shipped_best = evaluate(
        load_policy(ship_policy(out, tmp_path / "pb"), ENV), episodes=1, seed=7, env_kwargs=ENV
    )
    assert best.to_dict()["records"] == shipped_best.to_dict()["records"]
    loose = tmp_path / "loose"
    loose.mkdir()
    (loose / "model.zip").write_bytes((out / "model_60.zip").read_bytes())
    with pytest.raises(PolicyLoadError, match="metadata.json is missing.*not a training run"):
        load_policy(loose, ENV)


def test_wrong_observation_shape_refused(run, tmp_path):
    dest = ship_policy(run[1], tmp_path / "policy")
    with pytest.raises(PolicyLoadError, match=r"trained for observations of shape \(4, 32, 32\)"):
        load_policy(dest, {})  # the default env gives (4, 64, 64)


def test_other_camera_angle_refused(run, tmp_path):
    dest = ship_policy(run[1], tmp_path / "policy")
    wide = {**ENV, "fovy": 120.0}
    with pytest.raises(PolicyLoadError, match=r"trained with a 60 deg camera, the env has "
                                              r"fovy=120 \(pass the task parameter fovy=60\)"):
        load_policy(dest, wide)
    with pytest.raises(PolicyLoadError, match="fovy=120"):
        load_policy(run[1] / "model_60.zip", wide)       # a run's model: the same check
    assert load_policy(dest, wide, any_camera=True).act is not None   # a teacher, on purpose
    assert load_policy(dest, {**ENV, "fovy": 60.0}).act is not None


def test_policy_flies_its_own_camera_by_default(run, tmp_path):
    from alhat_mj.learning.policies import policy_camera
    from alhat_mj.parallel import evaluate_named
    from alhat_mj.results import policy_task

    dest = ship_policy(run[1], tmp_path / "policy")
    assert policy_camera(dest) == {} and policy_task("straight", ENV) == ENV
    meta = json.loads((dest / "metadata.json").read_text())
    meta["env_kwargs"] = {**meta["env_kwargs"], "fovy": 90.0}     # as if trained at 90 deg
    (dest / "metadata.json").write_text(json.dumps(meta))
    assert policy_camera(dest) == {"fovy": 90.0}
    assert policy_task(dest, ENV) == {**ENV, "fovy": 90.0}
    assert policy_task(dest, {**ENV, "fovy": 60.0})["fovy"] == 60.0    # the caller's wins
    result = evaluate_named(dest, 1, 7, ENV, progress=False)
    assert result.task["fovy"] == 90.0
    with pytest.raises(PolicyLoadError, match="trained with a 90 deg camera"):
        load_policy(dest, ENV)
    meta["env_kwargs"]["edge_visible"] = True                      # and with the edge drawn
    (dest / "metadata.json").write_text(json.dumps(meta))
    assert policy_camera(dest) == {"fovy": 90.0, "edge_visible": True}
    with pytest.raises(PolicyLoadError, match="edge_visible=true, the env has "
                                              "edge_visible=false"):
        load_policy(dest, {**ENV, "fovy": 90.0})


def test_loading_errors_are_one_line(run, tmp_path, capsys):
    with pytest.raises(PolicyLoadError, match="neither a baseline"):
        load_policy(tmp_path / "nothing")
    dest = ship_policy(run[1], tmp_path / "policy")
    (dest / "policy.safetensors").write_bytes(b"not weights at all")
    with pytest.raises(PolicyLoadError, match="does not match the sha256"):
        load_policy(dest, ENV)
    (dest / "policy.safetensors").unlink()        # a folder of the SB3 format (trusted input)
    (dest / "model.zip").write_bytes(b"not a zip at all")
    with pytest.raises(PolicyLoadError, match="not a valid zip"):
        load_policy(dest, ENV)
    assert main(["evaluate", "--policy", str(dest), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "error" in err


def test_pool_frames_block_mean():
    obs = np.arange(16, dtype=np.uint8).reshape(1, 4, 4)
    assert pool_frames(obs, 2).tolist() == [[[2, 4], [10, 12]]]  # rint of 2.5, 4.5, ...
    assert pool_frames(obs, 2).dtype == np.uint8


def test_config_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("total_steps = 10\nwarp = 3\n")
    with pytest.raises(ValueError, match="warp"):
        TrainConfig.from_file(bad)
    with pytest.raises(ValueError, match="batch_size"):
        TrainConfig(batch_size=0)
    with pytest.raises(ValueError, match="overlaps the test seeds"):
        TrainConfig(eval_seed=1100)
    assert TrainConfig.from_file("training/configs/default.toml").total_steps > 0


def test_demonstration_batches_mix_at_the_configured_fraction():
    import gymnasium as gym
    from stable_baselines3.common.buffers import NStepReplayBuffer

    from alhat_mj.learning.replay import ShiftAugmentedReplayBuffer

    obs_space = gym.spaces.Box(0, 255, (2, 8, 8), np.uint8)
    act_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    main_buf = ShiftAugmentedReplayBuffer(50, obs_space, act_space, shift=1, n_steps=3)
    demos = NStepReplayBuffer(20, obs_space, act_space, n_steps=3)
    for buf, value in ((main_buf, 0), (demos, 255)):
        o = np.full((1, 2, 8, 8), value, np.uint8)
        for k in range(20):
            buf.add(
                o, o, np.zeros((1, 2), np.float32), np.array([1.0]), np.array([k % 10 == 9]), [{}]
            )
    main_buf.attach_demonstrations(demos, 0.25)
    batch = main_buf.sample(32)
    from_demo = (batch.observations.reshape(32, -1) == 255).all(1)
    assert int(from_demo.sum()) == 8
    assert ((batch.observations.reshape(32, -1) == 0).all(1) | from_demo).all()
    with pytest.raises(ValueError, match="demo_fraction"):
        main_buf.attach_demonstrations(demos, 1.0)


def test_demonstrations_collected_and_kept_apart(tmp_path):
    cfg = _tiny(history=(), demo_policy="image-heuristic", demo_episodes=1)
    model = train(cfg, tmp_path, progress=False)
    state = json.loads((tmp_path / "state.json").read_text())
    demo = state["demonstrations"]
    buf = model.replay_buffer
    assert demo["episodes"] == 1 and demo["transitions"] == buf.demos.size() > 20
    assert buf.size() == 40  # the agent's own transitions, separately
    assert buf.demos.dones[buf.demos.size() - 1, 0]  # the episode ends in the buffer
    assert np.abs(buf.demos.actions[: buf.demos.size()]).max() <= 1.0
    # resuming keeps the demonstrations (they travel in the pickled replay buffer)
    resumed = train(cfg.replace(total_steps=60), tmp_path, resume=True, progress=False)
    assert resumed.replay_buffer.demos.size() == demo["transitions"]
    assert resumed.replay_buffer.size() == 60
    (record,) = json.loads((tmp_path / "state.json").read_text())["resumed"]
    assert record["at_decisions"] == 40 and "commit" in record["provenance"]
    meta = json.loads(
        (ship_policy(tmp_path, tmp_path / "policy", recipe="x.toml") / "metadata.json").read_text()
    )
    assert meta["recipe"] == "x.toml" and meta["demonstrations"] == demo
    from alhat_mj.results import _shipped_text
    assert demo["wall_s"] > 0     # timed apart from the learning's wall_s, and reported
    assert "min of demonstration episodes" in _shipped_text(meta, tmp_path / "metadata.json")


def test_safe_only_demonstrations_keep_exactly_the_safe_episodes():
    from alhat_mj.learning.agent import build_model
    from alhat_mj.learning.demonstrations import collect_demonstrations
    from alhat_mj.learning.view import make_train_env

    cfg = _tiny(history=(), demo_policy="straight", demo_episodes=6)
    env = make_train_env(cfg)
    model = build_model(cfg, env)
    every, outcomes, pilots = collect_demonstrations(cfg, model, progress=False)
    kept, outcomes_kept, _ = collect_demonstrations(cfg.replace(demo_safe_only=True), model,
                                                    progress=False)
    assert pilots == ["straight"] * 6
    assert outcomes_kept == outcomes                      # every episode's outcome, as flown
    safe = [o == "safe_landing" for o in outcomes]
    assert 0 < sum(safe) < len(safe), outcomes            # a mixed teacher, or nothing is shown
    ends = np.flatnonzero(every.dones[: every.size(), 0]) + 1
    starts = np.concatenate([[0], ends[:-1]])
    assert len(ends) == len(outcomes)
    rows = np.concatenate([np.arange(a, b) for a, b, s in zip(starts, ends, safe) if s])
    assert kept.size() == len(rows)
    np.testing.assert_array_equal(kept.observations[: kept.size()], every.observations[rows])
    np.testing.assert_array_equal(kept.actions[: kept.size()], every.actions[rows])
    none_safe = cfg.replace(demo_safe_only=True, demo_episodes=1,
                            demo_seed=cfg.demo_seed + int(np.argmin(safe)))
    with pytest.raises(ValueError, match="none of the 1 demonstration episodes of straight"):
        collect_demonstrations(none_safe, model, progress=False)
    env.close()


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(demo_policy="autopilot", demo_episodes=5), "demo_policy"),
        (dict(demo_policy="straight", demo_episodes=0), "demo_episodes"),
        (dict(demo_policy="straight", demo_episodes=10, demo_seed=995), "test seeds"),
        (dict(demo_policy="straight", demo_episodes=10, demo_seed=5010), "validation seeds"),
        (dict(demo_fraction=1.0), "demo_fraction"),
    ],
)
def test_demonstration_parameters_validated(changes, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**changes)


def test_behaviour_cloning_term_pulls_the_actor_to_the_teacher():
    import torch as th
    from stable_baselines3.common.buffers import NStepReplayBuffer

    from alhat_mj.learning import build_model, make_train_env
    from alhat_mj.learning.replay import BehaviourCloning

    cfg = TrainConfig(
        buffer_size=300,
        batch_size=32,
        env=ENV,
        torch_threads=1,
        demo_policy="straight",
        demo_episodes=1,
        bc_weight=1.0,
    )
    model = build_model(cfg, make_train_env(cfg))
    model.learn(80)  # own transitions, no updates yet
    rng = np.random.default_rng(0)
    demos = NStepReplayBuffer(100, model.observation_space, model.action_space, n_steps=3)
    teacher = np.array([[0.8, -0.6]], np.float32)  # in the [-1, 1] box
    for k in range(100):
        o = rng.integers(0, 255, (1, *model.observation_space.shape), dtype=np.uint8)
        demos.add(o, o, teacher, np.array([0.0]), np.array([k % 20 == 19]), [{}])
    model.replay_buffer.attach_demonstrations(demos, 0.5)
    obs = th.as_tensor(demos.observations[:100, 0]).float() / 255.0

    def gap():
        with th.no_grad():
            return float(
                th.mean(th.abs(model.actor(obs, deterministic=True) - th.as_tensor(teacher)))
            )

    before = gap()
    bc = BehaviourCloning(model, BC_TEST_WEIGHT)
    model.train(gradient_steps=150, batch_size=32)
    assert np.isfinite(bc.last_loss) and bc.last_loss > 0
    assert gap() < 0.05 * before  # without the term: ~0.57 x before


def test_bc_weight_needs_demonstrations():
    with pytest.raises(ValueError, match="bc_weight"):
        TrainConfig(bc_weight=0.4, demo_policy="")
    with pytest.raises(ValueError, match="bc_weight"):
        TrainConfig(bc_weight=-1.0, demo_policy="straight", demo_episodes=1)


# -- frame history (the agent's memory of its own frames) -----------------------------------------
def test_frame_history_puts_the_lagged_frames_in_front():
    from alhat_mj.learning.view import FrameHistory

    hist = FrameHistory((3, 1))
    frames = [np.full((4, 2, 2), k, np.uint8) for k in range(6)]
    hist.reset(frames[0])
    np.testing.assert_array_equal(hist.observation(frames[0])[:, 0, 0], [0, 0, 0, 0, 0, 0])
    for k in range(1, 6):
        hist.push(frames[k])
    out = hist.observation(frames[5])
    assert out.shape == (6, 2, 2)
    np.testing.assert_array_equal(out[:2, 0, 0], [2, 4])  # 3 and 1 steps before frame 5
    np.testing.assert_array_equal(out[2:], frames[5])  # the stack itself, latest last
    assert FrameHistory(()).observation(frames[5]) is frames[5]


@pytest.mark.parametrize("history", [[0], [3, 2], [2, 2], "10", [1.5]])
def test_history_validated(history):
    with pytest.raises(ValueError, match="history"):
        TrainConfig(history=history)


def _decisions_beside_training(cfg, commands, seed):
    """Fly ``SACAgent`` (its model a spy answering ``commands`` in turn) in the plain env
    beside the training env of ``cfg``, both given the agent's actions; yield, per decision,
    (what the model was shown, the training env's observation then, the agent's action, the
    training env's next observation)."""
    from alhat_mj.learning import agent_for, make_train_env

    train_env = make_train_env(cfg)
    plain = gym.make(ENV_ID, **cfg.env)
    obs_t, _ = train_env.reset(seed=seed)
    obs, _ = plain.reset(seed=seed)
    seen = []

    class Spy:
        def predict(self, o, deterministic):
            seen.append(o)
            return commands[len(seen) - 1], None

    agent = agent_for(Spy(), cfg)
    agent.reset(plain.unwrapped)
    try:
        for _ in commands:
            action = agent.act(obs)  # a decision: the model is asked
            shown = seen[-1]
            obs, *_ = plain.step(action)
            agent.act(obs)  # held (action repeat 2)
            obs, *_ = plain.step(action)
            next_t, *_ = train_env.step(action)
            yield shown, obs_t, action, next_t
            obs_t = next_t
        assert len(seen) == len(commands)
    finally:
        train_env.close()
        plain.close()


def test_history_run_trains_ships_and_acts_like_in_training(tmp_path):
    """A run with a frame memory: the training env and the shipped agent build the same
    observation (the agent's memory is rebuilt from the frames it is shown every env step)."""
    cfg = _tiny(**{**PLAIN, "history": (2, 6)})
    model = train(cfg, tmp_path / "run", progress=False)
    assert model.observation_space.shape[0] == 4 + 2
    policy = load_policy(ship_policy(tmp_path / "run", tmp_path / "policy"), ENV)
    assert policy.view.history.lags == (6, 2)
    # the agent's input equals the training env's observation at every decision
    commands = [np.array([0.3, 0.0], np.float32)] * 12
    for shown, obs_t, _, _ in _decisions_beside_training(cfg, commands, seed=3):
        np.testing.assert_array_equal(shown, obs_t)


def test_wind_estimate_run_trains_ships_and_acts_like_in_training(tmp_path):
    """A run that sees its own wind estimate: two planes in front of the frames; the shipped
    agent builds the same observation as the training env at every decision (the estimate is
    told each decision's command in both), and in a steady 3 m/s wind the planes leave their
    zero value (128) — the check would fail if the estimate never updated."""
    cfg = _tiny(**{**PLAIN, "wind_estimate": True, "env": {**ENV, "wind": [0.0, 3.0, 0.0]}})
    model = train(cfg, tmp_path / "run", progress=False)
    assert model.observation_space.shape[0] == 2 + 4
    policy = load_policy(ship_policy(tmp_path / "run", tmp_path / "policy"), cfg.env)
    assert policy.view.wind is not None
    meta = json.loads((tmp_path / "policy" / "metadata.json").read_text())
    assert meta["config"]["wind_estimate"] is True
    commands = [np.array([0.3 * (k % 3 == 0), 0.2], np.float32) for k in range(30)]
    planes = []
    for shown, obs_t, _, _ in _decisions_beside_training(cfg, commands, seed=3):
        np.testing.assert_array_equal(shown, obs_t)
        assert (shown[:2] == shown[:2, :1, :1]).all()          # constant planes
        planes.append(shown[:2, 0, 0])
    assert np.any(np.asarray(planes) != 128)
    # a policy with the planes cannot start a run without them (the reverse is widened)
    from alhat_mj.learning import build_model
    from alhat_mj.learning.policies import init_from_policy
    from alhat_mj.learning.view import make_train_env
    plain = _tiny(**{**PLAIN, "init_policy": str(tmp_path / "policy"), "env": cfg.env})
    with pytest.raises(ValueError, match="init_policy.*wind_estimate True"):
        init_from_policy(build_model(plain, make_train_env(plain)), plain)


def test_init_policy_widens_the_calm_air_network_for_the_wind_planes():
    """``init_policy = "sac_calm"`` (no planes) with ``wind_estimate``: the first convolutions
    gain zero weights for the two planes, so the new network's actions are that policy's whatever
    the planes hold; a tensor of another shape is refused."""
    import torch as th

    from alhat_mj.learning import build_model
    from alhat_mj.learning.policies import _widen_for_planes, init_from_policy
    from alhat_mj.learning.view import make_train_env
    cfg = TrainConfig(env={"observation_backend": "analytic"}, torch_threads=1,
                      wind_estimate=True, init_policy="sac_calm")
    model = build_model(cfg, make_train_env(cfg))
    assert init_from_policy(model, cfg)["widened"]
    shipped = load_policy("sac_calm").model
    rng = np.random.default_rng(0)
    for _ in range(5):
        frames = rng.integers(0, 256, (8, 32, 32), dtype=np.uint8)
        planes = np.broadcast_to(rng.integers(0, 256, (2, 1, 1), dtype=np.uint8), (2, 32, 32))
        new, _ = model.predict(np.concatenate([planes, frames]), deterministic=True)
        old, _ = shipped.predict(frames, deterministic=True)
        np.testing.assert_allclose(new, old, atol=1e-6)
    first = model.policy.actor.features_extractor.convs[0].weight
    assert first.shape[1] == 10 and th.count_nonzero(first[:, :2]) == 0 and first.requires_grad
    with pytest.raises(ValueError, match="init_policy: w has shape"):
        _widen_for_planes({"w": th.zeros(4, 8, 3, 3)}, {"w": th.zeros(4, 11, 3, 3)}, 2)


def test_wind_estimate_reads_only_frames_and_commands():
    """The planes are a function of the env's frames and the commands flown: a bare
    ``AgentView`` (no env, no simulator) given the frames and commands of a windy episode
    builds the training env's observations exactly; asking twice at one decision changes
    nothing."""
    from alhat_mj.learning import make_train_env
    from alhat_mj.learning.view import AgentView

    cfg = _tiny(**{**PLAIN, "wind_estimate": True, "env": {**ENV, "wind": [2.0, 2.0, 0.0]}})
    train_env, plain = make_train_env(cfg), gym.make(ENV_ID, **cfg.env)
    theirs, _ = train_env.reset(seed=5)
    raw, _ = plain.reset(seed=5)
    view = AgentView(plain.observation_space, (), cfg.pool, cfg.action_repeat, True)
    view.reset(raw)
    mine = view.observation(raw)
    np.testing.assert_array_equal(mine, view.observation(raw))
    moved = False
    try:
        for k in range(40):
            np.testing.assert_array_equal(mine, theirs)
            moved |= bool((mine[:2] != 128).any())
            action = np.array([0.5 * (k % 4 == 1), 0.1], np.float32)
            view.record(action)
            for _ in range(cfg.action_repeat):
                raw, *_ = plain.step(action)
                view.push(raw)
            mine = view.observation(raw)
            theirs, *_ = train_env.step(action)
    finally:
        train_env.close()
        plain.close()
    assert moved


# -- the configuration: defaults are the base recipe, recipes are overrides -------------------
def test_defaults_are_the_base_recipe_and_every_recipe_loads():
    """The base recipe (the defaults) is the calm-air policy's; the shipped policy's config is
    its recipe file's, the "shipped" it started from then being ``sac_windy`` now (the policy
    shipped before it; the same weights: the SHA-256 its run recorded)."""
    import pathlib

    from alhat_mj.learning.policy_file import sha256
    calm = json.loads(pathlib.Path("policies/sac_calm/metadata.json").read_text())
    # fields added since the policy was trained are absent from its metadata: their defaults
    # must be "off", which from_dict fills in
    assert TrainConfig.from_dict(calm["config"]) == TrainConfig()
    assert set(calm["config"]) <= set(TrainConfig().to_dict())
    assert TrainConfig.from_file("training/configs/default.toml") == TrainConfig()
    shipped = json.loads(pathlib.Path("policies/sac_default/metadata.json").read_text())
    then = {k: ("sac_windy" if v == "shipped" else v) for k, v in shipped["config"].items()}
    assert TrainConfig.from_dict(then) == TrainConfig.from_file(shipped["recipe"])
    assert shipped["init_policy"]["sha256"] == sha256(
        pathlib.Path("policies/sac_windy/policy.safetensors"))
    recipes = sorted(pathlib.Path("training/configs").glob("*.toml"))
    assert len(recipes) >= 5
    for path in recipes:
        cfg = TrainConfig.from_file(path)
        changed = {k for k, v in cfg.to_dict().items() if v != TrainConfig().to_dict()[k]}
        assert path.stem == "default" or changed, path  # an override changes something


@pytest.mark.parametrize(
    "field, value",
    [("critic_state", True), ("last_action", True), ("residual", "circle-heuristic")],
)
def test_removed_experiments_are_refused_by_name_and_off_values_load(field, value):
    with pytest.raises(ValueError, match=f"{field}.*commit 2c5a766: git show 2c5a766:PATH"):
        TrainConfig.from_dict({field: value})
    off = dict(critic_state=False, last_action=False, residual="", residual_scale=0.5)
    assert TrainConfig.from_dict(off) == TrainConfig()


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(total_steps=0), "total_steps must be an integer >= 1, got 0"),
        (dict(shift=-1), "shift must be an integer >= 0"),
        (dict(gamma=1.5), "gamma must be in"),
        (dict(learning_rate=float("nan")), "learning_rate must be > 0"),
        (dict(channels=(16, 32)), "channels must be a list of 3 integers"),
        (dict(net_arch=()), "net_arch"),
        (dict(drq="yes"), "drq must be true or false"),
        (dict(demo_safe_only=1), "demo_safe_only must be true or false, got 1"),
        (dict(wind_estimate="yes"), "wind_estimate must be true or false, got 'yes'"),
        (dict(ent_coef="warm"), "ent_coef"),
        (dict(env=[1]), "env must be a table"),
    ],
)
def test_each_field_rule_names_the_field_and_value(changes, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**changes)


def test_the_shipped_policy_loads_through_the_agent_view():
    """The loaded agent's view is the one ``agent_view`` builds from the shipped config, and
    its space is the model's."""
    from alhat_mj.learning import SHIPPED_POLICY, agent_view
    from alhat_mj.learning.policies import policy_camera
    agent = load_policy(None, policy_camera())
    meta = json.loads((SHIPPED_POLICY / "metadata.json").read_text())
    want = agent_view(TrainConfig.from_dict(meta["config"])).observation_space
    assert agent.view.observation_space == want == agent.model.observation_space
    assert want.shape == (10, 32, 32) and agent.view.wind is not None   # + its wind estimate
    calm = load_policy("sac_calm")
    assert calm.view.observation_space == agent_view(TrainConfig()).observation_space
    assert calm.view.observation_space.shape == (8, 32, 32) and calm.view.wind is None


def test_n_envs_collects_from_parallel_env_processes_and_resumes(tmp_path):
    """n_envs = 2: a SubprocVecEnv of two training envs; every vector step stores both envs'
    transitions and counts two decisions; the checkpoint holds both envs' random streams; a
    resume (here also moving the run to another device value) continues."""
    cfg = _tiny(n_envs=2, **PLAIN)
    out = tmp_path / "run"
    model = train(cfg, out, progress=False)
    assert model.num_timesteps == 40 and model.get_env().num_envs == 2
    assert model.replay_buffer.n_envs == 2 and model.replay_buffer.size() * 2 == 40
    assert model.gradient_steps == 2 * cfg.gradient_steps
    states = json.loads((out / "state.json").read_text())["env_random_states"]
    assert len(states) == 2 and states[0][1] != states[1][1]
    model = train(cfg.replace(total_steps=80, device="cpu"), out, resume=True, progress=False)
    assert model.num_timesteps == 80
    assert [r["decisions"] for r in json.loads((out / "state.json").read_text())["curve"]] == [
        40, 80]


def test_vector_env_i_flies_the_episodes_of_seed_plus_i():
    """Equal in distribution to n_envs = 1: env i of the vector env seeded s starts the episode
    that a single training env starts with seed s + i."""
    from alhat_mj.learning.view import make_train_env, make_train_vec_env

    cfg = _tiny(n_envs=2, **PLAIN)
    vec = make_train_vec_env(cfg)
    try:
        vec.seed(7)
        first = vec.reset()
    finally:
        vec.close()
    for i in range(2):
        obs, _ = make_train_env(cfg).reset(seed=7 + i)
        assert np.array_equal(first[i], obs)
    assert not np.array_equal(first[0], first[1])


def test_device_and_n_envs_are_validated():
    import torch as th

    from alhat_mj.learning.agent import resolve_device
    with pytest.raises(ValueError, match='device must be "auto", "cpu", "cuda" or "cuda:N", '
                                         "got 'gpu'"):
        TrainConfig(device="gpu")
    with pytest.raises(ValueError, match="eval_every 3 must be a multiple of n_envs 2"):
        TrainConfig(n_envs=2, eval_every=3)
    with pytest.raises(ValueError, match="n_envs must be an integer >= 1, got 0"):
        TrainConfig(n_envs=0)
    assert resolve_device("auto") == ("cuda" if th.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == "cpu"
    if not th.cuda.is_available():
        with pytest.raises(ValueError, match="sees no CUDA GPU"):
            resolve_device("cuda")


def _calm_tensors():
    from safetensors.torch import load_file

    from alhat_mj.resources import POLICIES
    return load_file(str(POLICIES / "sac_calm" / "policy.safetensors"))


@pytest.mark.parametrize("repeat", [2, 1])
def test_init_policy_starts_from_a_committed_policys_weights(repeat, tmp_path):
    """A run with init_policy = "sac_calm" (a committed policy, by name) starts from every
    tensor of that policy (no
    gradient step is taken before learning_starts, so its final model still holds them) and
    records where they came from, also when it decides at another period than the policy was
    trained at (``repeat`` 1; sac_calm decides every 2 env steps)."""
    cfg = TrainConfig(total_steps=30, learning_starts=50, buffer_size=100, batch_size=16,
                      eval_every=30, eval_episodes=1, checkpoint_every=30, torch_threads=1,
                      env={"observation_backend": "analytic"}, demo_policy="", bc_weight=0.0,
                      init_policy="sac_calm", action_repeat=repeat)
    model = train(cfg, tmp_path, progress=False)
    shipped = _calm_tensors()
    trained = model.policy.state_dict()
    assert set(trained) == set(shipped)
    for key, value in shipped.items():
        assert np.array_equal(trained[key].cpu().numpy(), value.numpy()), key
    from alhat_mj.resources import POLICIES
    state = json.loads((tmp_path / "state.json").read_text())
    assert json.loads((tmp_path / "config.json").read_text())["init_policy"] == "sac_calm"
    shipped_meta = json.loads((POLICIES / "sac_calm" / "metadata.json").read_text())
    assert state["init_policy"]["sha256"] == shipped_meta["weights"]["sha256"]
    assert state["init_policy"]["trained_action_repeat"] == shipped_meta["action_repeat"] == 2


def test_fresh_run_differs_from_the_committed_weights():
    """The check above can fail: fresh networks do not hold the shipped weights."""
    from alhat_mj.learning import build_model
    from alhat_mj.learning.view import make_train_env
    cfg = TrainConfig(env={"observation_backend": "analytic"}, torch_threads=1)
    model = build_model(cfg, make_train_env(cfg))
    shipped = _calm_tensors()
    key = next(k for k in shipped if k.startswith("actor.mu"))
    assert not np.array_equal(model.policy.state_dict()[key].cpu().numpy(), shipped[key].numpy())


@pytest.mark.parametrize("changes, match", [
    (dict(init_policy="no/such/folder"), "init_policy 'no/such/folder'.*not a policy folder"),
    (dict(init_policy="sac_calm", channels=(8, 16, 16)), "init_policy 'sac_calm'.*channels"),
    (dict(init_policy="sac_calm", history=()), "init_policy 'sac_calm'.*history"),
    (dict(init_policy="sac_calm", env={"observation_backend": "analytic",
                                       "image_size": [32, 32]}), "init_policy 'sac_calm'.*layout"),
    # the shipped policy sees its wind estimate: a run without the planes cannot start from it
    (dict(init_policy="shipped"), "init_policy 'shipped'.*wind_estimate"),
])
def test_init_policy_refuses_what_does_not_fit(changes, match, tmp_path):
    from alhat_mj.learning import build_model
    from alhat_mj.learning.policies import init_from_policy
    from alhat_mj.learning.view import make_train_env
    cfg = TrainConfig(**{"env": {"observation_backend": "analytic"}, "torch_threads": 1,
                         **changes})
    model = build_model(cfg, make_train_env(cfg))
    with pytest.raises(ValueError, match=match):
        init_from_policy(model, cfg)


def test_init_policy_must_be_a_string():
    with pytest.raises(ValueError, match="init_policy"):
        TrainConfig(init_policy=3)


def test_calm_episodes_of_a_mixture_are_flown_by_demo_policy_calm():
    """With demo_policy_calm, the episodes a windy mixture draws calm are flown by that baseline
    and the windy ones by demo_policy; the run's record counts them."""
    from alhat_mj.learning import build_model
    from alhat_mj.learning.demonstrations import add_demonstrations, collect_demonstrations
    from alhat_mj.learning.view import make_train_env

    env_kwargs = dict(ENV, condition="windy", calm_fraction=0.5)
    cfg = _tiny(history=(), demo_policy="straight", demo_policy_calm="circle-heuristic",
                demo_episodes=8).replace(env=env_kwargs)
    env = make_train_env(cfg)
    model = build_model(cfg, env)
    _, _, pilots = collect_demonstrations(cfg, model, progress=False)
    calm = []
    for i in range(cfg.demo_episodes):
        env.reset(seed=cfg.demo_seed + i)
        calm.append(env.unwrapped.task.wind.is_calm)
    assert 0 < sum(calm) < len(calm)                     # both airs among the 8
    assert pilots == ["circle-heuristic" if c else "straight" for c in calm]
    record = add_demonstrations(cfg, model, progress=False)
    assert record["by_policy"]["circle-heuristic"]["episodes"] == sum(calm)
    assert record["by_policy"]["straight"]["episodes"] == len(calm) - sum(calm)
    env.close()


@pytest.mark.parametrize("repeat", [2, 1])
def test_a_saved_policy_flies_demonstrations_as_it_flies_alone(repeat):
    """``demo_policy = "shipped"``: the demonstration episode is the shipped policy's own
    episode on that seed (it is fed every env frame through ``AgentObservation.frames``): the
    stored actions are the ones it commands flying the plain env, decision by decision, and the
    outcome is its evaluation's.  A run deciding at another period (``repeat`` 1; the shipped
    policy was trained at 2) has it flown at the run's (``AgentView.set_decision_period``)."""
    from alhat_mj.learning import build_model
    from alhat_mj.learning.demonstrations import PolicyTeacher, collect_demonstrations
    from alhat_mj.learning.view import make_train_env

    env_kwargs = {"observation_backend": "analytic"}
    cfg = _tiny(history=(), demo_policy="shipped", demo_episodes=1, env=env_kwargs,
                action_repeat=repeat)
    model = build_model(cfg, make_train_env(cfg))
    buffer, outcomes, pilots = collect_demonstrations(cfg, model, progress=False)
    assert pilots == ["shipped"]
    # the teacher flies the env's camera, whatever its own (as PolicyTeacher does)
    agent, env = load_policy(None, env_kwargs, any_camera=True), gym.make(ENV_ID, **env_kwargs)
    assert agent.action_repeat == 2
    agent.view.set_decision_period(repeat)
    obs, _ = env.reset(seed=cfg.demo_seed)
    agent.reset(env.unwrapped)
    actions, done = [], False
    while not done:
        action = agent.act(obs)
        if (agent._count - 1) % repeat == 0:                # a decision: the model was asked
            actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    env.close()
    stored = buffer.actions[: buffer.size(), 0]
    np.testing.assert_allclose(stored, 2.0 * np.asarray(actions) - 1.0, atol=1e-6)
    assert outcomes == [info["outcome"]]
    assert PolicyTeacher("shipped", cfg.replace(action_repeat=4)).agent.view.action_repeat == 4
    with pytest.raises(ValueError, match="action_repeat must be an integer >= 1, got 0"):
        agent.view.set_decision_period(0)
    with pytest.raises(ValueError, match="demo_policy_calm"):
        TrainConfig(demo_policy_calm="autopilot")


def test_demo_policy_calm_is_checked():
    with pytest.raises(ValueError, match="demo_policy_calm"):
        TrainConfig(demo_policy_calm="no-such-baseline")
    with pytest.raises(ValueError, match="demo_policy_calm 'straight' needs demo_policy"):
        TrainConfig(demo_policy="", bc_weight=0.0, demo_policy_calm="straight")


def test_demonstrations_kept_in_a_cache_and_taken_from_it(tmp_path, monkeypatch):
    import alhat_mj.learning.demonstrations as demonstrations

    cache, cfg = tmp_path / "cache", _tiny(history=(), demo_policy="straight", demo_episodes=2)
    (tmp_path / "a_file").write_text("")
    with pytest.raises(ValueError, match="demo_cache must be a folder, got the file .*a_file"):
        train(cfg, tmp_path / "x", progress=False, demo_cache=tmp_path / "a_file")
    first = train(cfg, tmp_path / "a", progress=False, demo_cache=cache)
    (entry,) = cache.iterdir()
    assert sorted(p.name for p in entry.iterdir()) == ["key.json", "part_0000.npz"]
    assert not (tmp_path / "a" / "demonstrations").exists()   # the run's parts went, not these

    def not_flown(*args, **kwargs):
        raise AssertionError("demonstrations flown")

    monkeypatch.setattr(demonstrations, "_fly", not_flown)
    other_learning = cfg.replace(bc_weight=0.1, batch_size=8, total_steps=20, learning_starts=10)
    second = train(other_learning, tmp_path / "b", progress=False, demo_cache=cache)
    d = json.loads((tmp_path / "b" / "state.json").read_text())["demonstrations"]
    assert d["from_cache"]["entry"] == str(entry) and "taken_up" not in d
    assert d["from_cache"]["flown_by"] == str((tmp_path / "a").resolve())
    a, b = first.replay_buffer.demos, second.replay_buffer.demos
    n = a.size()
    assert n == b.size() == d["transitions"] > 20
    for name in ("observations", "next_observations", "actions", "rewards", "dones"):
        assert np.array_equal(getattr(a, name)[:n], getattr(b, name)[:n]), name
    for changed in (dict(demo_episodes=1), dict(env={**ENV, "fovy": 70.0}), dict(history=(10,))):
        with pytest.raises(AssertionError, match="demonstrations flown"):
            train(cfg.replace(**changed), tmp_path / f"c{len(list(tmp_path.iterdir()))}",
                  progress=False, demo_cache=cache)
    monkeypatch.undo()
    (entry / "part_0000.npz").unlink()                  # an entry that lost its parts: flown
    train(cfg, tmp_path / "d", progress=False, demo_cache=cache)      # and written again
    assert sorted(p.name for p in entry.iterdir()) == ["key.json", "part_0000.npz"]


def test_the_demonstration_key_follows_teachers_files_and_names_real_fields(tmp_path):
    from alhat_mj.learning.demo_cache import LEARNING_ONLY, demonstration_key

    assert LEARNING_ONLY < set(TrainConfig().to_dict())
    teacher = tmp_path / "teacher"
    teacher.mkdir()
    (teacher / "policy.safetensors").write_bytes(b"weights")
    cfg = _tiny(demo_policy=str(teacher))
    key = demonstration_key(cfg)
    assert key == demonstration_key(cfg.replace(learning_rate=1e-4, bc_weight=0.0))
    assert set(key["config"]).isdisjoint(LEARNING_ONLY) and key["code"]
    (teacher / "policy.safetensors").write_bytes(b"retrained")
    assert demonstration_key(cfg)["teachers"] != key["teachers"]
    assert demonstration_key(cfg.replace(demo_seed=cfg.demo_seed + 1)) != key



def test_the_flight_code_digest_follows_source_files_only(tmp_path, monkeypatch):
    import alhat_mj.learning.demo_cache as demo_cache

    models = tmp_path / "models"
    models.mkdir()
    (models / "scene.xml").write_text("<mujoco/>")
    monkeypatch.setattr(demo_cache, "MODELS", models)
    before = demo_cache.code_digest()
    (models / "build.log").write_text("written by a run")      # not a source file
    assert demo_cache.code_digest() == before
    (models / "scene.xml").write_text("<mujoco model='x'/>")
    assert demo_cache.code_digest() != before
