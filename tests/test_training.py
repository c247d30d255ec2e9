"""Training smoke test (save, resume, ship, reload, evaluate) and policy-loading errors."""

import json
import zipfile

import gymnasium as gym
import numpy as np
import pytest

from alhat_mj import ENV_ID
from alhat_mj.cli import main
from alhat_mj.evaluation import evaluate
from alhat_mj.policies import PolicyLoadError, load_policy, ship_policy
from alhat_mj.training import TrainConfig, pool_frames, train

ENV = {"observation_backend": "analytic", "image_size": [32, 32]}
BC_TEST_WEIGHT = 50.0


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cfg = TrainConfig(total_steps=120, learning_starts=60, buffer_size=500, batch_size=32,
                      eval_every=60, eval_episodes=1, checkpoint_every=60, env=ENV,
                      torch_threads=1)
    train(cfg, out, progress=False)
    return cfg, out


def test_run_folder_contents(run):
    cfg, out = run
    for name in ("config.json", "checkpoint.zip", "replay_buffer.pkl", "state.json",
                 "best_model.zip", "curve.csv", "final_model.zip", "model_60.zip", "model_120.zip"):
        assert (out / name).is_file(), name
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


def test_ship_reload_evaluate_deterministic(run, tmp_path):
    cfg, out = run
    dest = ship_policy(out, tmp_path / "policy")
    meta = json.loads((dest / "metadata.json").read_text())
    assert meta["env_observation_shape"] == [4, 32, 32] and meta["pool"] == 2
    assert meta["recipe"] == "training/configs/default.toml" and meta["demonstrations"] is None
    assert meta["provenance"]["commit"] is None or len(meta["provenance"]["commit"]) == 40
    assert meta["validation"] == meta["best_validation"] and meta["source"] == "best_model.zip"
    # a model validated part-way is shipped with its own validation row
    early = json.loads((ship_policy(out, tmp_path / "early", which="model_60.zip") / "metadata.json").read_text())
    assert early["validation"]["decisions"] == 60 and early["source"] == "model_60.zip"
    agent = load_policy(dest, ENV)
    a = evaluate(agent, episodes=1, seed=7, env_kwargs=ENV)
    b = evaluate(load_policy(dest, ENV), episodes=1, seed=7, env_kwargs=ENV)
    assert a.to_dict()["records"] == b.to_dict()["records"]
    assert a.records[0].outcome in ("safe_landing", "hazard_landing", "flipped", "out_of_bounds",
                                    "time_limit")


def test_a_run_and_its_models_load_without_shipping(run, tmp_path):
    """``--policy RUN`` loads the run's best model and ``--policy RUN/model_N.zip`` that model,
    acting exactly as the shipped copy; a folder that is neither a run nor shipped is refused."""
    cfg, out = run
    shipped = evaluate(load_policy(ship_policy(out, tmp_path / "p60", which="model_60.zip"), ENV),
                       episodes=1, seed=7, env_kwargs=ENV)
    direct = evaluate(load_policy(out / "model_60.zip", ENV), episodes=1, seed=7, env_kwargs=ENV)
    assert direct.to_dict()["records"] == shipped.to_dict()["records"]
    best = evaluate(load_policy(out, ENV), episodes=1, seed=7, env_kwargs=ENV)
    shipped_best = evaluate(load_policy(ship_policy(out, tmp_path / "pb"), ENV), episodes=1,
                            seed=7, env_kwargs=ENV)
    assert best.to_dict()["records"] == shipped_best.to_dict()["records"]
    loose = tmp_path / "loose"
    loose.mkdir()
    (loose / "model.zip").write_bytes((out / "model_60.zip").read_bytes())
    with pytest.raises(PolicyLoadError, match="metadata.json is missing.*not a training run"):
        load_policy(loose, ENV)


def test_wrong_observation_shape_refused(run, tmp_path):
    dest = ship_policy(run[1], tmp_path / "policy")
    with pytest.raises(PolicyLoadError, match=r"trained for observations of shape \(4, 32, 32\)"):
        load_policy(dest, {})          # the default env gives (4, 64, 64)


def test_loading_errors_are_one_line(run, tmp_path, capsys):
    with pytest.raises(PolicyLoadError, match="neither a baseline"):
        load_policy(tmp_path / "nothing")
    dest = ship_policy(run[1], tmp_path / "policy")
    (dest / "model.zip").write_bytes(b"not a zip at all")
    with pytest.raises(PolicyLoadError, match="not a valid zip"):
        load_policy(dest, ENV)
    assert main(["evaluate", "--policy", str(dest), "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "error" in err


def test_pool_frames_block_mean():
    obs = np.arange(16, dtype=np.uint8).reshape(1, 4, 4)
    assert pool_frames(obs, 2).tolist() == [[[2, 4], [10, 12]]]    # rint of 2.5, 4.5, ...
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

    from alhat_mj.training import ShiftAugmentedReplayBuffer
    obs_space = gym.spaces.Box(0, 255, (2, 8, 8), np.uint8)
    act_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    main_buf = ShiftAugmentedReplayBuffer(50, obs_space, act_space, shift=1, n_steps=3)
    demos = NStepReplayBuffer(20, obs_space, act_space, n_steps=3)
    for buf, value in ((main_buf, 0), (demos, 255)):
        o = np.full((1, 2, 8, 8), value, np.uint8)
        for k in range(20):
            buf.add(o, o, np.zeros((1, 2), np.float32), np.array([1.0]), np.array([k % 10 == 9]),
                    [{}])
    main_buf.attach_demonstrations(demos, 0.25)
    batch = main_buf.sample(32)
    from_demo = (batch.observations.reshape(32, -1) == 255).all(1)
    assert int(from_demo.sum()) == 8
    assert ((batch.observations.reshape(32, -1) == 0).all(1) | from_demo).all()
    with pytest.raises(ValueError, match="demo_fraction"):
        main_buf.attach_demonstrations(demos, 1.0)


def test_demonstrations_collected_and_kept_apart(tmp_path):
    cfg = TrainConfig(total_steps=40, learning_starts=20, buffer_size=200, batch_size=16,
                      eval_every=40, eval_episodes=1, checkpoint_every=40, env=ENV,
                      torch_threads=1, demo_policy="image-heuristic", demo_episodes=1)
    model = train(cfg, tmp_path, progress=False)
    state = json.loads((tmp_path / "state.json").read_text())
    demo = state["demonstrations"]
    buf = model.replay_buffer
    assert demo["episodes"] == 1 and demo["transitions"] == buf.demos.size() > 20
    assert buf.size() == 40                      # the agent's own transitions, separately
    assert buf.demos.dones[buf.demos.size() - 1, 0]   # the episode ends in the buffer
    assert np.abs(buf.demos.actions[:buf.demos.size()]).max() <= 1.0
    # resuming keeps the demonstrations (they travel in the pickled replay buffer)
    resumed = train(cfg.replace(total_steps=60), tmp_path, resume=True, progress=False)
    assert resumed.replay_buffer.demos.size() == demo["transitions"]
    assert resumed.replay_buffer.size() == 60
    (record,) = json.loads((tmp_path / "state.json").read_text())["resumed"]
    assert record["at_decisions"] == 40 and "commit" in record["provenance"]
    meta = json.loads((ship_policy(tmp_path, tmp_path / "policy", recipe="x.toml")
                       / "metadata.json").read_text())
    assert meta["recipe"] == "x.toml" and meta["demonstrations"] == demo


@pytest.mark.parametrize("changes, match", [
    (dict(demo_policy="autopilot", demo_episodes=5), "demo_policy"),
    (dict(demo_policy="straight", demo_episodes=0), "demo_episodes"),
    (dict(demo_policy="straight", demo_episodes=10, demo_seed=995), "test seeds"),
    (dict(demo_policy="straight", demo_episodes=10, demo_seed=5010), "validation seeds"),
    (dict(demo_fraction=1.0), "demo_fraction"),
])
def test_demonstration_parameters_validated(changes, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**changes)


def test_behaviour_cloning_term_pulls_the_actor_to_the_teacher():
    import torch as th
    from stable_baselines3.common.buffers import NStepReplayBuffer

    from alhat_mj.training import BehaviourCloning, build_model, make_train_env
    cfg = TrainConfig(buffer_size=300, batch_size=32, env=ENV, torch_threads=1,
                      demo_policy="straight", demo_episodes=1, bc_weight=1.0)
    model = build_model(cfg, make_train_env(cfg))
    model.learn(80)                                   # own transitions, no updates yet
    rng = np.random.default_rng(0)
    demos = NStepReplayBuffer(100, model.observation_space, model.action_space, n_steps=3)
    teacher = np.array([[0.8, -0.6]], np.float32)      # in the [-1, 1] box
    for k in range(100):
        o = rng.integers(0, 255, (1, *model.observation_space.shape), dtype=np.uint8)
        demos.add(o, o, teacher, np.array([0.0]), np.array([k % 20 == 19]), [{}])
    model.replay_buffer.attach_demonstrations(demos, 0.5)
    obs = th.as_tensor(demos.observations[:100, 0]).float() / 255.0

    def gap():
        with th.no_grad():
            return float(th.mean(th.abs(model.actor(obs, deterministic=True) - th.as_tensor(teacher))))

    before = gap()
    bc = BehaviourCloning(model, BC_TEST_WEIGHT)
    model.train(gradient_steps=150, batch_size=32)
    assert np.isfinite(bc.last_loss) and bc.last_loss > 0
    assert gap() < 0.05 * before                      # without the term: ~0.57 x before


def test_bc_weight_needs_demonstrations():
    with pytest.raises(ValueError, match="bc_weight"):
        TrainConfig(bc_weight=0.4)
    with pytest.raises(ValueError, match="bc_weight"):
        TrainConfig(bc_weight=-1.0, demo_policy="straight", demo_episodes=1)


# -- frame history (the agent's memory of its own frames) -----------------------------------------
def test_frame_history_puts_the_lagged_frames_in_front():
    from alhat_mj.training import FrameHistory
    hist = FrameHistory((3, 1))
    frames = [np.full((4, 2, 2), k, np.uint8) for k in range(6)]
    hist.reset(frames[0])
    np.testing.assert_array_equal(hist.observation(frames[0])[:, 0, 0], [0, 0, 0, 0, 0, 0])
    for k in range(1, 6):
        hist.push(frames[k])
    out = hist.observation(frames[5])
    assert out.shape == (6, 2, 2)
    np.testing.assert_array_equal(out[:2, 0, 0], [2, 4])      # 3 and 1 steps before frame 5
    np.testing.assert_array_equal(out[2:], frames[5])          # the stack itself, latest last
    assert FrameHistory(()).observation(frames[5]) is frames[5]


@pytest.mark.parametrize("history", [[0], [3, 2], [2, 2], "10", [1.5]])
def test_history_validated(history):
    with pytest.raises(ValueError, match="history"):
        TrainConfig(history=history)


def _decisions_beside_training(cfg, commands, seed, **agent_options):
    """Fly ``SACAgent`` (its model a spy answering ``commands`` in turn) in the plain env
    beside the training env of ``cfg``, both given the agent's actions (a residual training env
    the model's command, which it turns into the brakes itself); yield, per decision,
    (what the model was shown, the training env's observation then, the agent's action, the
    training env's next observation)."""
    from alhat_mj.training import SACAgent, make_train_env
    train_env = make_train_env(cfg)
    plain = gym.make(ENV_ID, **ENV)
    obs_t, _ = train_env.reset(seed=seed)
    obs, _ = plain.reset(seed=seed)
    seen = []

    class Spy:
        def predict(self, o, deterministic):
            seen.append(o)
            return commands[len(seen) - 1], None

    agent = SACAgent(Spy(), cfg.pool, cfg.action_repeat, history=cfg.history, **agent_options)
    agent.reset(plain.unwrapped)
    try:
        for command in commands:
            action = agent.act(obs)                     # a decision: the model is asked
            shown = seen[-1]
            obs, *_ = plain.step(action)
            agent.act(obs)                              # held (action repeat 2)
            obs, *_ = plain.step(action)
            # a residual training env takes the model's correction, the others the brakes
            next_t, *_ = train_env.step(command if cfg.residual else action)
            yield shown, obs_t, action, next_t
            obs_t = next_t
        assert len(seen) == len(commands)
    finally:
        train_env.close()
        plain.close()


def test_history_run_trains_ships_and_acts_like_in_training(tmp_path):
    """A run with a frame memory: the training env and the shipped agent build the same
    observation (the agent's memory is rebuilt from the frames it is shown every env step)."""
    cfg = TrainConfig(total_steps=40, learning_starts=20, buffer_size=200, batch_size=16,
                      eval_every=40, eval_episodes=1, checkpoint_every=40, env=ENV,
                      torch_threads=1, history=(2, 6))
    model = train(cfg, tmp_path / "run", progress=False)
    assert model.observation_space.shape[0] == 4 + 2
    policy = load_policy(ship_policy(tmp_path / "run", tmp_path / "policy"), ENV)
    assert policy.history.lags == (6, 2)
    # the agent's input equals the training env's observation at every decision
    commands = [np.array([0.3, 0.0], np.float32)] * 12
    for shown, obs_t, _, _ in _decisions_beside_training(cfg, commands, seed=3):
        np.testing.assert_array_equal(shown, obs_t)


# -- last command (the agent sees the brakes it commanded at its previous decision) ---------------
def test_action_planes_hold_the_command():
    from alhat_mj.training import action_planes
    planes = action_planes([0.0, 1.0], (3, 4))
    assert planes.shape == (2, 3, 4) and planes.dtype == np.uint8
    assert (planes[0] == 0).all() and (planes[1] == 255).all()
    np.testing.assert_array_equal(action_planes([0.5, 2.0], (1, 1))[:, 0, 0], [128, 255])
    assert not action_planes(None, (2, 2)).any()


def test_last_action_validated():
    with pytest.raises(ValueError, match="last_action"):
        TrainConfig(last_action=1)


def test_last_action_run_trains_ships_and_acts_like_in_training(tmp_path):
    """With ``last_action`` the training env and the shipped agent both put the previous
    decision's command in front of the frames (zeros at reset), so the agent's input equals the
    training env's observation at every decision."""
    cfg = TrainConfig(total_steps=40, learning_starts=20, buffer_size=200, batch_size=16,
                      eval_every=40, eval_episodes=1, checkpoint_every=40, env=ENV,
                      torch_threads=1, history=(2,), last_action=True)
    model = train(cfg, tmp_path / "run", progress=False)
    assert model.observation_space.shape[0] == 2 + 4 + 1
    policy = load_policy(ship_policy(tmp_path / "run", tmp_path / "policy"), ENV)
    assert policy.last_action and policy.history.lags == (2,)
    commands = [np.array([0.2 * (k % 5), 1.0 - 0.1 * k], np.float32) for k in range(8)]
    decisions = _decisions_beside_training(cfg, commands, seed=4, last_action=True)
    for k, (shown, obs_t, action, next_t) in enumerate(decisions):
        if k == 0:
            assert not obs_t[:2].any()                  # zeros at reset
        np.testing.assert_array_equal(shown, obs_t)
        np.testing.assert_array_equal(action, np.clip(commands[k], 0, 1))
        np.testing.assert_array_equal(next_t[:2, 0, 0], np.rint(255 * np.clip(commands[k].astype(float), 0, 1)))


# -- asymmetric critic (the critics see the privileged state, the actor does not) ----------------
def test_critic_state_needs_own_encoders():
    with pytest.raises(ValueError, match="critic_state"):
        TrainConfig(critic_state=True, drq=True)
    with pytest.raises(ValueError, match="critic_state"):
        TrainConfig(critic_state="yes", drq=False)


def test_state_plane_round_trip_and_features_follow_the_map():
    from alhat_mj.privileged import N_FEATURES, read_state_plane, state_plane
    from alhat_mj.training import make_train_env
    f = np.linspace(0, 1, N_FEATURES)
    plane = state_plane(f, (32, 32))
    np.testing.assert_allclose(read_state_plane(plane[None] / 255.0)[0], f, atol=0.5 / 255)
    assert not plane.reshape(-1)[N_FEATURES:].any() and not state_plane(None, (2, 2)).any()
    env = make_train_env(TrainConfig(env=ENV, critic_state=True, drq=False))
    obs, _ = env.reset(seed=7)
    base = env.unwrapped
    feats = read_state_plane(obs[None].astype(float) / 255.0)[0]
    # feature 3: clearance of the payload's ground point, (d + 30) / 60
    d = base.task.hazards.clearance(base.physics.payload_position()[:2])
    assert abs((feats[3] * 60 - 30) - np.clip(d, -30, 30)) < 2.0
    assert abs(feats[0] * 150 - base.physics.payload_bottom()) < 1.0
    env.close()


def test_critic_state_run_actor_ignores_the_state_and_agent_matches_training(tmp_path):
    """The actor's output does not depend on the state plane, the critics' does; the shipped
    agent feeds the model the training env's observation with the plane zeroed."""
    import torch as th
    cfg = TrainConfig(total_steps=40, learning_starts=20, buffer_size=200, batch_size=16,
                      eval_every=40, eval_episodes=1, checkpoint_every=40, env=ENV,
                      torch_threads=1, critic_state=True, drq=False)
    model = train(cfg, tmp_path / "run", progress=False)
    assert model.observation_space.shape[0] == 1 + 4
    obs = th.rand(3, *model.observation_space.shape)
    other = obs.clone()
    other[:, 0] = th.rand_like(other[:, 0])
    with th.no_grad():
        th.testing.assert_close(model.actor(obs, deterministic=True),
                                model.actor(other, deterministic=True))
        a = th.zeros(3, 2)
        assert not th.allclose(model.critic(obs, a)[0], model.critic(other, a)[0])
    policy = load_policy(ship_policy(tmp_path / "run", tmp_path / "policy"), ENV)
    assert policy.state_plane
    commands = [np.array([0.4, 0.0], np.float32)] * 6
    for shown, obs_t, _, _ in _decisions_beside_training(cfg, commands, seed=3, state_plane=True):
        assert obs_t[0].any() and not shown[0].any()
        np.testing.assert_array_equal(shown[1:], obs_t[1:])


# -- residual policy learning (the agent corrects a frames-only baseline's command) ---------------
@pytest.mark.parametrize("changes, match", [
    (dict(residual="vector-field"), "residual"),         # privileged: reads the state
    (dict(residual="circle-heuristic", residual_scale=0.0), "residual_scale"),
    (dict(residual="circle-heuristic", residual_scale=1.5), "residual_scale"),
    (dict(residual="circle-heuristic", last_action=True), "last_action"),
])
def test_residual_parameters_validated(changes, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**changes)


def test_residual_command_adds_the_scaled_correction_and_clips():
    from alhat_mj.training import residual_command
    np.testing.assert_allclose(residual_command([0.5, 1.0], [0.5, -1.0], 0.5), [0.75, 0.5])
    np.testing.assert_allclose(residual_command([1.0, 0.0], [1.0, -1.0], 0.5), [1.0, 0.0])
    np.testing.assert_allclose(residual_command([0.2, 0.2], [3.0, -3.0], 1.0), [1.0, 0.0])


def test_zero_correction_flies_the_base_exactly():
    """A residual training env given zero corrections flies the episode its base flies in an
    unpooled plain training env (the base sees the full-resolution frames in both: same return,
    outcome, length, commands), and shows the base's command."""
    from alhat_mj.baselines import make_baseline
    from alhat_mj.training import ResidualAction, make_train_env
    cfg = TrainConfig(env=ENV, history=(10,), residual="circle-heuristic")
    runs = []
    for residual in (True, False):
        env = make_train_env(cfg if residual else cfg.replace(residual="", pool=1))
        base = make_baseline("circle-heuristic")
        obs, _ = env.reset(seed=11)
        base.reset(env)
        total, done, n, commands = 0.0, False, 0, []
        while not done:
            if residual:
                wrapper = env
                while not isinstance(wrapper, ResidualAction):
                    wrapper = wrapper.env
                commands.append(wrapper.base_action.copy())
                np.testing.assert_array_equal(obs[:2, 0, 0], np.rint(255 * commands[-1]))
                action = np.zeros(2, np.float32)
            else:
                action = base.act(obs, env)
                commands.append(action)
            obs, reward, terminated, truncated, info = env.step(action)
            total, done, n = total + reward, terminated or truncated, n + 1
        runs.append((info["outcome"], total, n, np.array(commands)))
        env.close()
    (o1, r1, n1, c1), (o2, r2, n2, c2) = runs
    assert (o1, n1) == (o2, n2) and r1 == r2 and n1 > 50
    np.testing.assert_array_equal(c1, c2)
    assert c1.max() == 1.0                        # it commits to a full-brake circle


def test_residual_demonstrations_are_the_corrections_of_the_base():
    """Demonstrations in residual mode store the correction that turns the base's command into
    the teacher's, the teacher seeing the frames the base sees (full resolution): zero when the
    teacher is the base; the teacher's brakes themselves over the straight base (b = 0) with
    scale 1, i.e. the stored actions of an unpooled plain env mapped back from SAC's [-1, 1]
    box."""
    from alhat_mj.training import build_model, collect_demonstrations, make_train_env
    kw = dict(env=ENV, buffer_size=100, demo_policy="circle-heuristic", demo_episodes=1,
              demo_seed=100_003)
    stored = {}
    for name, cfg in (("plain", TrainConfig(**kw, pool=1)),
                      ("self", TrainConfig(**kw, residual="circle-heuristic")),
                      ("straight", TrainConfig(**kw, residual="straight", residual_scale=1.0))):
        model = build_model(cfg, make_train_env(cfg))
        buf, (outcome,) = collect_demonstrations(cfg, model, progress=False)
        stored[name] = buf.actions[:buf.size(), 0]
    assert not stored["self"].any() and len(stored["self"]) > 20
    np.testing.assert_allclose(stored["straight"], (stored["plain"] + 1) / 2, atol=1e-6)
    assert stored["straight"].max() == 1.0


def test_residual_base_counts_time_in_decisions_with_or_without_env():
    """The agent resets its residual base to the training decision period (control timestep x
    action repeat) whether or not it is given the env; a bad repeat is refused by name."""
    from alhat_mj.baselines import CircleHeuristicPolicy
    from alhat_mj.training import SACAgent
    env = gym.make(ENV_ID, **ENV)
    env.reset(seed=3)
    for given in (None, env.unwrapped):
        agent = SACAgent(None, pool=2, action_repeat=3, residual=CircleHeuristicPolicy())
        agent.reset(given)
        assert agent.residual.period == pytest.approx(0.3)
    with pytest.raises(ValueError, match="repeat must be .* got 0"):
        CircleHeuristicPolicy().reset(None, repeat=0)
    env.close()


def test_residual_run_trains_ships_and_acts_like_in_training(tmp_path):
    """A residual run ships a policy that builds its base again; at every decision the agent
    shows the model what the training env shows (the base's command in front), and flies
    clip(b + scale r, 0, 1) for the model's correction r."""
    from alhat_mj.baselines import CircleHeuristicPolicy
    from alhat_mj.training import residual_command
    cfg = TrainConfig(total_steps=40, learning_starts=20, buffer_size=200, batch_size=16,
                      eval_every=40, eval_episodes=1, checkpoint_every=40, env=ENV,
                      torch_threads=1, history=(4,), residual="circle-heuristic",
                      residual_scale=0.5, demo_policy="circle-heuristic", demo_episodes=1,
                      bc_weight=0.4)
    model = train(cfg, tmp_path / "run", progress=False)
    assert model.observation_space.shape[0] == 2 + 1 + 4
    policy = load_policy(ship_policy(tmp_path / "run", tmp_path / "policy"), ENV)
    assert isinstance(policy.residual, CircleHeuristicPolicy) and policy.residual_scale == 0.5
    commands = [np.array([0.8 - 0.2 * k, -0.5 + 0.1 * k], np.float32) for k in range(12)]
    decisions = _decisions_beside_training(cfg, commands, seed=5, residual=CircleHeuristicPolicy(),
                                           residual_scale=0.5)
    for k, (shown, obs_t, action, _) in enumerate(decisions):
        np.testing.assert_array_equal(shown, obs_t)
        base = shown[:2, 0, 0] / 255.0
        np.testing.assert_allclose(action, residual_command(base, commands[k], 0.5), atol=0.003)
