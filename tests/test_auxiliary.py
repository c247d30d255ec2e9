"""The auxiliary touchdown-geometry loss (alhat_mj.learning.auxiliary): its labels, their way
through the training env and the replay buffer, the head's training, and its checkpoint."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from alhat_mj import ENV_ID
from alhat_mj.baselines.vector_field import VectorFieldPolicy, hazard_clearance
from alhat_mj.learning import TrainConfig, build_model
from alhat_mj.learning.auxiliary import (
    GEOMETRY_KEY,
    N_LABELS,
    TURNS_DEG,
    GeometryLabels,
    GeometryLoss,
    touchdown_geometry,
)
from alhat_mj.learning.view import make_train_vec_env

ENV = {"observation_backend": "analytic", "image_size": [32, 32]}


def _env(**task):
    env = gym.make(ENV_ID, **{**ENV, **task})
    env.reset(seed=4)
    for _ in range(30):                      # settle into the glide
        env.step(np.array([0.2, 0.0]))
    return env


def test_calm_air_labels_are_the_vector_field_laws_touchdown_point():
    env = _env()
    base = env.unwrapped
    labels = touchdown_geometry(env)
    assert labels.shape == (N_LABELS,) and labels.dtype == np.float32
    law = VectorFieldPolicy()
    point = law.predicted_touchdown(base.physics)        # straight glide, ground velocity
    d = hazard_clearance(base.task.hazards, point[None], none=30.0)[0]
    assert labels[3] == pytest.approx(np.clip(d / 30.0, -1, 1), abs=1e-5)
    edge = base.task.config.world_half_extent - np.max(np.abs(point))
    assert labels[9] == pytest.approx(np.clip(edge / 30.0, -1, 1), abs=1e-5)
    assert labels[1] == 0.0 and labels[2] == 0.0                   # no wind
    z_b = base.physics.payload_bottom()
    assert labels[0] == pytest.approx(z_b / 75.0 - 1.0, abs=1e-5)


def test_a_steady_wind_is_read_in_the_heading_frame_and_drifts_every_point():
    env = _env(wind=(3.0, 0.0, 0.0))
    base = env.unwrapped
    physics = base.physics
    labels = touchdown_geometry(env)
    hx, hy = physics.heading()
    assert labels[1] == pytest.approx(3.0 * hx / 5.0, abs=1e-5)     # along the heading
    assert labels[2] == pytest.approx(-3.0 * hy / 5.0, abs=1e-5)    # to its left
    # the turned points, computed here from the docstring's formula
    v = physics.confluence_velocity()
    t = max(physics.payload_bottom(), 0.0) / max(-v[2], 0.5)
    air = math.hypot(v[0] - 3.0, v[1])
    psi = math.atan2(hy, hx) + np.radians(TURNS_DEG)
    pts = physics.payload_position()[:2] + t * (
        air * np.stack([np.cos(psi), np.sin(psi)], 1) + np.array([3.0, 0.0]))
    expected = np.clip(hazard_clearance(base.task.hazards, pts, none=30.0) / 30.0, -1, 1)
    np.testing.assert_allclose(labels[3:9], expected, atol=1e-5)
    # the 180 deg turn flies back against the wind: its point lies 2 T w nearer the wind's
    # origin than the straight-on point's drift-free mirror
    assert pts[5, 0] - (2 * physics.payload_position()[0] - pts[0, 0]) == pytest.approx(
        2 * t * 3.0)


def test_labels_wrapper_gives_each_step_the_labels_of_the_observation_acted_on():
    env = GeometryLabels(gym.make(ENV_ID, **ENV))
    env.reset(seed=2)
    before = touchdown_geometry(env)
    _, _, _, _, info = env.step(np.array([0.0, 0.5]))
    np.testing.assert_array_equal(info[GEOMETRY_KEY], before)
    after = touchdown_geometry(env)
    assert not np.array_equal(after, before)
    _, _, _, _, info = env.step(np.array([0.0, 0.5]))
    np.testing.assert_array_equal(info[GEOMETRY_KEY], after)
    with pytest.raises(RuntimeError, match="before reset"):
        GeometryLabels(gym.make(ENV_ID, **ENV)).step(np.zeros(2))


def _model(**changes):
    cfg = TrainConfig(**{**dict(buffer_size=300, batch_size=32, learning_starts=10, env=ENV,
                                torch_threads=1, demo_policy="", bc_weight=0.0,
                                history=(), geometry_weight=1.0), **changes})
    return cfg, build_model(cfg, make_train_vec_env(cfg))


def test_the_buffer_keeps_labels_beside_their_observations_and_refuses_steps_without():
    _, model = _model()
    buffer = model.replay_buffer
    shape = model.observation_space.shape
    for k in range(50):
        obs = np.full((1, *shape), k, np.uint8)
        buffer.add(obs, obs, np.zeros((1, 2), np.float32), np.zeros(1), np.array([k % 10 == 9]),
                   [{GEOMETRY_KEY: np.full(N_LABELS, k / 100.0, np.float32)}])
    batch = buffer.sample(32)
    obs, actions, labels = buffer.last_geometry
    assert labels.shape == (32, N_LABELS)
    # every row's labels are those stored with its observation (before the shift, which keeps
    # a constant image constant)
    pixel = (obs.reshape(32, -1)[:, 0]).float()
    np.testing.assert_allclose(labels[:, 0].numpy(), pixel.numpy() / 100.0, atol=1e-6)
    assert th.equal(obs, batch.observations)
    with pytest.raises(ValueError, match=GEOMETRY_KEY):
        buffer.add(obs[:1].numpy(), obs[:1].numpy(), np.zeros((1, 2), np.float32),
                   np.zeros(1), np.array([False]), [{}])


def test_labels_stay_with_their_observations_across_several_envs():
    from alhat_mj.learning.replay import ShiftAugmentedReplayBuffer

    obs_space = gym.spaces.Box(0, 255, (1, 4, 4), np.uint8)
    act_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    buffer = ShiftAugmentedReplayBuffer(64, obs_space, act_space, n_envs=3, shift=0, n_steps=3)
    buffer.keep_geometry()
    for k in range(40):                      # env i's observation k holds 10 k + i everywhere
        obs = np.stack([np.full((1, 4, 4), 10 * (k % 20) + i, np.uint8) for i in range(3)])
        buffer.add(obs, obs, np.zeros((3, 2), np.float32), np.zeros(3),
                   np.array([k % 7 == 6] * 3),
                   [{GEOMETRY_KEY: np.full(N_LABELS, (10 * (k % 20) + i) / 255.0, np.float32)}
                    for i in range(3)])
    buffer.sample(256)
    obs, _, labels = buffer.last_geometry
    np.testing.assert_allclose(labels[:, 5].numpy(), obs[:, 0, 0, 0].float().numpy() / 255.0,
                               atol=1e-6)
    assert len(set(obs[:, 0, 0, 0].numpy() % 10)) == 3          # rows of every env were drawn


def test_the_head_learns_the_labels_and_is_kept_in_the_checkpointed_buffer(tmp_path):
    cfg, model = _model()
    model.learn(60)                            # the env's own transitions, labels included
    buffer = model.replay_buffer
    assert np.abs(buffer.geometry[:buffer.pos]).sum() > 0
    aux = GeometryLoss(model, cfg.geometry_weight, 1e-3)
    obs = th.as_tensor(buffer.observations[:buffer.pos, 0])
    labels = th.as_tensor(buffer.geometry[:buffer.pos, 0])

    def error():
        with th.no_grad():
            actor = model.actor
            return float(th.mean((aux.head(actor.extract_features(
                obs, actor.features_extractor)) - labels) ** 2))

    before = error()
    model.train(gradient_steps=150, batch_size=32)
    assert np.isfinite(aux.last_loss) and aux.last_loss > 0
    assert error() < 0.3 * before
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    head = {k: v.clone() for k, v in buffer.geometry_head.state_dict().items()}
    model.load_replay_buffer(tmp_path / "buffer.pkl")
    again = GeometryLoss(model, cfg.geometry_weight, 1e-3)     # as --resume builds it
    for k, v in again.head.state_dict().items():
        assert th.equal(v, head[k])
    assert again.optimizer.state_dict()["state"]             # Adam's moments came along


def test_the_loss_needs_a_buffer_that_keeps_labels_and_a_valid_weight():
    _, model = _model(geometry_weight=0.0)
    with pytest.raises(ValueError, match="keep_geometry"):
        GeometryLoss(model, 1.0, 1e-3)
    with pytest.raises(ValueError, match="geometry_weight"):
        TrainConfig(geometry_weight=-0.5)


def test_a_training_run_with_the_loss_checkpoints_its_labels_and_head_and_resumes(tmp_path):
    import pickle

    from alhat_mj.learning import train

    cfg = TrainConfig(total_steps=40, learning_starts=20, buffer_size=200, batch_size=16,
                      eval_every=40, eval_episodes=1, checkpoint_every=40, env=ENV,
                      torch_threads=1, demo_policy="", bc_weight=0.0, history=(),
                      geometry_weight=1.0)
    train(cfg, tmp_path, progress=False)
    with open(tmp_path / "checkpoints" / "step_40" / "replay_buffer.pkl", "rb") as f:
        buffer = pickle.load(f)
    assert buffer.geometry_head is not None and buffer.geometry_optimizer.state_dict()["state"]
    assert np.abs(buffer.geometry[:40]).sum() > 0 and not buffer.geometry[40:].any()
    model = train(cfg.replace(total_steps=60), tmp_path, resume=True, progress=False)
    assert model.num_timesteps == 60
    assert np.abs(model.replay_buffer.geometry[40:60]).sum() > 0
