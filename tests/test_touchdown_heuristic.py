"""The touchdown heuristic (``alhat_mj.baselines.touchdown``): its predicted touchdown points,
their clearance in the latest frame, the heading it picks, and its input checks."""

import math

import numpy as np
import pytest

from alhat_mj.baselines import DriftHeuristicPolicy, TouchdownHeuristicPolicy
from alhat_mj.task.geometry import focal_length


def _policy(wind, height=50.0, **kwargs):
    policy = TouchdownHeuristicPolicy(**kwargs)
    policy.reset(None, repeat=2)
    policy.estimate.fovy = 120.0                  # the shipped policy's camera (the default: 60)
    policy.estimate.wind = np.asarray(wind, float)
    policy.estimate.height = height
    return policy


def test_touchdown_points_drift_with_the_wind():
    """Step 1: t (V (cos d, -sin d) + w), t = h / v_s on the hover brake."""
    policy = _policy((0.0, 0.0))
    est, h = policy.estimate, 50.0
    t = h / est.sink_rate(np.ones(2))
    speed = float(est.air(0.0, 1.0)[0])
    calm = policy.touchdowns(np.array([0.0, math.pi / 2]), h)
    np.testing.assert_allclose(calm, [[t * speed, 0.0], [0.0, -t * speed]], atol=1e-9)
    policy.estimate.wind = np.array([-3.0, 1.0])           # a headwind from the right
    windy = policy.touchdowns(np.array([0.0]), h)
    np.testing.assert_allclose(windy, [[t * (speed - 3.0), t * 1.0]], atol=1e-9)


def test_clearance_is_the_distance_to_the_nearest_hazard_pixel_or_the_frame_edge():
    policy, h = _policy((0.0, 0.0)), 50.0
    scale = h / focal_length(32, policy.estimate.fovy)          # [m / px]
    hazard = np.zeros((32, 32), bool)
    room = policy.clearances(np.array([[0.0, 0.0], [1e4, 0.0]]), hazard, h)
    assert room[0] == pytest.approx(16.0 * scale) and room[1] == 0.0   # the centre; outside
    hazard[15, 25] = True                     # 9.5 px right of the centre, half a row ahead
    room = policy.clearances(np.array([[0.0, 0.0]]), hazard, h)
    assert room[0] == pytest.approx((math.hypot(0.5, 9.5) - 0.5) * scale)


def test_it_holds_into_the_wind_over_clear_ground_and_turns_off_a_hazard():
    """Step 3: the upwind heading while its touchdown disc is clear; else the nearest clear
    candidate, and None when nothing in the frame is clear."""
    policy, h = _policy((-3.0, 0.0), margin=5.0, widest=False), 50.0   # wind from ahead
    hazard = np.zeros((32, 32), bool)
    assert policy.target(hazard, h) == pytest.approx(0.0)
    ahead = policy.touchdowns(np.array([0.0]), h)[0, 0]
    scale = h / focal_length(32, policy.estimate.fovy)
    row = int(round(16.0 - 0.5 - ahead / scale))
    hazard[row - 2:row + 3, 14:18] = True                     # a block on the upwind touchdown
    turned = policy.target(hazard, h)
    assert turned is not None and abs(turned) >= math.radians(policy.turn_step) - 1e-9
    room = policy.clearances(policy.touchdowns(np.array([turned]), h), hazard, h)
    assert room[0] >= policy.margin
    assert policy.target(np.ones((32, 32), bool), h) is None
    widest = _policy((-3.0, 0.0), margin=5.0, widest=True)
    chosen = widest.target(hazard, h)
    deltas = policy._offsets                       # upwind is 0 here
    rooms = widest.clearances(widest.touchdowns(deltas, h), hazard, h)
    best = widest.clearances(widest.touchdowns(np.array([chosen]), h), hazard, h)[0]
    assert best == pytest.approx(rooms.max()) and best >= widest.margin


def test_the_true_wind_diagnostic_steers_by_the_simulator():
    import gymnasium as gym

    import alhat_mj  # noqa: F401
    from alhat_mj.baselines.drift import heading_frame
    from alhat_mj.task.envs import ENV_ID
    env = gym.make(ENV_ID, observation_backend="analytic", wind=(0.0, 3.0, 0.0), fovy=120.0)
    obs, _ = env.reset(seed=1)
    policy = TouchdownHeuristicPolicy(wind="true")
    policy.reset(env.unwrapped)
    policy.act(obs, env.unwrapped)
    physics = env.unwrapped.physics
    w = np.asarray(physics.flight.wind_at(physics.confluence_position()), float)[:2]
    np.testing.assert_allclose(policy.steering_wind(), heading_frame(w, physics.heading()))
    assert policy.estimate.wind is None or not np.allclose(policy.estimate.wind,
                                                           policy.steering_wind())
    with pytest.raises(ValueError, match="wind"):
        TouchdownHeuristicPolicy(wind="oracle")


def test_hovering_it_flies_the_target_and_in_calm_air_the_drift_heuristic():
    policy = _policy((-3.0, 0.0), height=60.0)
    policy.hovering = True
    frame = np.ones((4, 32, 32), np.uint8)
    frame[-1, 0, 0] = 200                                      # a hazard in a corner
    action = policy.act(frame, None)
    assert policy.last_target is not None and action.dtype == np.float32
    calm, drift = TouchdownHeuristicPolicy(), DriftHeuristicPolicy()
    for p in (calm, drift):
        p.reset(None, repeat=2)
    obs = np.ones((4, 32, 32), np.uint8)
    obs[-1, :, 20:] = 200
    np.testing.assert_array_equal(calm.act(obs, None), drift.act(obs, None))
    assert calm.last_target is None


@pytest.mark.parametrize("kwargs, name", [(dict(margin=float("nan")), "margin"),
                                          (dict(turn_step=0.0), "turn_step"),
                                          (dict(margin_rate=float("inf")), "margin_rate"),
                                          (dict(hover_brake=2.0), "hover_brake"),
                                          (dict(widest="no"), "widest")])
def test_bad_parameters_name_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TouchdownHeuristicPolicy(**kwargs)
