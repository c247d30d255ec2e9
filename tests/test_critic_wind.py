"""Asymmetric critics that know the wind (``TrainConfig.critic_wind``): the true-wind planes of
a training env, the actor that drops them, a shipped policy's weights starting such a run, and
what is refused."""

import numpy as np
import pytest
import torch as th

from alhat_mj.baselines.drift import heading_frame
from alhat_mj.learning import TrainConfig, build_model
from alhat_mj.learning.policies import init_from_policy
from alhat_mj.learning.policy_file import observation_layout
from alhat_mj.learning.view import TrueWindPlanes, WindPlanes, agent_view, make_train_env

ENV = {"observation_backend": "analytic", "condition": "windy", "fovy": 120.0,
       "edge_visible": True}


def _config(**changes):
    return TrainConfig(**{**dict(env=ENV, wind_estimate=True, critic_wind=True, torch_threads=1,
                                 buffer_size=100, batch_size=16), **changes})


def test_a_training_env_shows_the_true_wind_at_the_canopy_in_front_of_all():
    """Planes 0-1: 128 + 16 w, w the simulator's wind at C now in the heading frame, at every
    decision; planes 2-3 the frames-only estimate (WindPlanes), then the frames."""
    cfg = _config()
    env = make_train_env(cfg)
    obs, _ = env.reset(seed=4)
    assert obs.shape == (2 + 2 + 4 + 4, 32, 32)
    physics = env.unwrapped.physics
    seen = []
    for _ in range(40):
        w = np.asarray(physics.flight.wind_at(physics.confluence_position()), float)[:2]
        expected = np.clip(np.rint(128 + WindPlanes.SCALE * heading_frame(w, physics.heading())),
                           0, 255)
        np.testing.assert_array_equal(obs[:2, 0, 0], expected)
        assert (obs[:2] == obs[:2, :1, :1]).all()                 # constant planes
        seen.append(obs[:2, 0, 0].copy())
        obs, _, terminated, truncated, _ = env.step(np.array([0.3, 0.0], np.float32))
        if terminated or truncated:
            break
    assert np.ptp(np.array(seen, float), axis=0).max() > 0        # the gusts move them


def test_a_flying_policys_view_has_zeros_there():
    view = agent_view(_config())
    view.reset(np.zeros((4, 64, 64), np.uint8))
    obs = view.observation(np.zeros((4, 64, 64), np.uint8))
    assert view.truth.source is None and not obs[:2].any()
    assert "critic_wind" in observation_layout(_config(), view.frame_space)
    assert "critic_wind" not in observation_layout(_config(critic_wind=False), view.frame_space)


def test_the_actor_drops_the_planes_and_the_critics_read_them():
    cfg = _config()
    env = make_train_env(cfg)
    policy = build_model(cfg, env).policy
    shapes = {k: tuple(v.shape) for k, v in policy.state_dict().items() if "convs.0.weight" in k}
    assert shapes["actor.features_extractor.convs.0.weight"][1] == 10
    assert shapes["critic.features_extractor.convs.0.weight"][1] == 12
    obs, _ = env.reset(seed=2)
    one, _ = policy.obs_to_tensor(obs)
    other = one.clone()
    other[:, :2] = 1.0 - other[:, :2]
    action = th.zeros(1, 2)
    with th.no_grad():
        assert th.equal(policy.actor(one, deterministic=True),
                        policy.actor(other, deterministic=True))
        assert not th.equal(policy.critic(one, action)[0], policy.critic(other, action)[0])


def test_the_shipped_policy_starts_such_a_run_rating_as_it_did():
    """init_policy = "shipped" (no critic_wind): every actor tensor as saved, the critics'
    first convolutions widened by zero weights for the two planes, so that their values are the
    shipped critics' whatever the planes hold."""
    from alhat_mj.learning.policies import load_policy
    cfg = _config(init_policy="shipped")
    env = make_train_env(cfg)
    model = build_model(cfg, env)
    assert init_from_policy(model, cfg)["widened"]
    shipped = load_policy(None, ENV).model
    shipped = getattr(shipped, "policy", shipped)
    ours, theirs = model.policy.state_dict(), shipped.state_dict()
    for key, value in theirs.items():
        if key.startswith("actor."):
            assert th.equal(ours[key], value), key
    conv = "critic.features_extractor.convs.0.weight"
    assert not ours[conv][:, :2].any() and th.equal(ours[conv][:, 2:], theirs[conv])
    obs, _ = env.reset(seed=6)
    for _ in range(15):
        obs, *_ = env.step(np.array([0.0, 0.4], np.float32))
    assert obs[:2].any()
    ours_in, _ = model.policy.obs_to_tensor(obs)
    theirs_in, _ = shipped.obs_to_tensor(obs[2:])
    action = th.tensor([[0.2, -0.5]])
    with th.no_grad():
        for q, q_shipped in zip(model.policy.critic(ours_in, action),
                                shipped.critic(theirs_in, action)):
            assert th.allclose(q, q_shipped, atol=1e-5)


def test_what_is_refused():
    with pytest.raises(ValueError, match="critic_wind.*drq"):
        TrainConfig(critic_wind=True, drq=True)
    with pytest.raises(ValueError, match="critic_wind"):
        TrainConfig(critic_wind="yes")
    from alhat_mj.learning.agent import agent_for
    from alhat_mj.learning.guided import CriticGuidedAgent
    cfg = _config()
    agent = agent_for(build_model(cfg, make_train_env(cfg)).policy, cfg)
    assert isinstance(agent.view.truth, TrueWindPlanes)
    with pytest.raises(ValueError, match="critic_wind"):
        CriticGuidedAgent(agent, samples=4)
