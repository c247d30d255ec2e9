"""The Gymnasium registration, spaces, seeding, rendering and both env checkers."""

import gymnasium as gym
import numpy as np
import pytest

import alhat_mj  # noqa: F401  (registers the env id)
from alhat_mj.task.envs import ENV_ID


def test_registered_spaces_and_kwargs():
    env = gym.make(ENV_ID, n_hazards=30, eta=0.3)
    assert env.observation_space == gym.spaces.Box(0, 255, (4, 64, 64), np.uint8)
    assert env.action_space == gym.spaces.Box(0.0, 1.0, (2,), np.float32)
    obs, info = env.reset(seed=0)
    assert obs.shape == (4, 64, 64) and obs.dtype == np.uint8
    assert len(env.unwrapped.task.hazards) == 30 and env.unwrapped.task.config.eta == 0.3
    obs, reward, terminated, truncated, info = env.step(np.array([0.1, 0.2], np.float32))
    assert set(info) >= {"outcome", "r_bar", "shaping", "penalty", "touchdown_position",
                         "touchdown_clearance", "hazard_coverage", "clipped_actions"}
    assert reward == pytest.approx(info["shaping"] + info["penalty"])
    env.close()


def test_bad_kwarg_is_value_error():
    with pytest.raises(ValueError, match="image_size"):
        gym.make(ENV_ID, image_size=(8, 8))


def test_seeded_resets_reproduce_and_differ():
    env = gym.make(ENV_ID, image_size=(32, 32))
    a, _ = env.reset(seed=4)
    b, _ = env.reset(seed=4)
    c, _ = env.reset(seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_render_rgb_array_chase_view():
    env = gym.make(ENV_ID, render_mode="rgb_array", render_size=(120, 160), image_size=(32, 32))
    env.reset(seed=1)
    img = env.render()
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    assert img.std() > 5          # not a blank image
    env.close()


def test_gymnasium_and_sb3_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    env = gym.make(ENV_ID, image_size=(36, 36)).unwrapped
    check_env(env, skip_render_check=True)
    with pytest.warns(UserWarning, match="symmetric"):    # SB3 advises [-1, 1]; brakes are [0, 1]
        sb3_check_env(env)


def test_step_before_reset_and_after_the_end_is_refused_and_success_reported():
    env = gym.make(ENV_ID, image_size=(32, 32), observation_backend="analytic").unwrapped
    with pytest.raises(gym.error.ResetNeeded, match="before reset"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=3)
    done, info = False, {}
    while not done:
        assert "is_success" not in info
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        done = terminated or truncated
    assert info["is_success"] == (info["outcome"] == "safe_landing")
    with pytest.raises(gym.error.ResetNeeded, match="after the episode ended"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=3)                     # a reset starts the next episode as usual
    env.step(np.zeros(2, np.float32))
    env.close()


def test_sb3_monitor_logs_the_success_rate():
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym.make(ENV_ID, image_size=(32, 32), observation_backend="analytic"),
                  info_keywords=("is_success",))
    env.reset(seed=2)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(np.array([0.0, 0.3], np.float32))
        done = terminated or truncated
    assert info["episode"]["l"] > 0 and info["is_success"] in (True, False)
