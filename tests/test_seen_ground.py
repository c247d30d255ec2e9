"""The seen-ground map (``alhat_mj.baselines.seen_ground.GroundMap``): geometry of the dead
reckoning and the plane, the registration on frames, bad arguments; the agent's view and
widened network with it (``TrainConfig.ground_map``); the map heuristic that steers on it
(``alhat_mj.baselines.map_heuristic``)."""

from types import SimpleNamespace

import numpy as np
import pytest

from alhat_mj.baselines.seen_ground import GroundMap
from alhat_mj.learning.config import TrainConfig
from alhat_mj.task.observation import focal_length

SHAPE = (32, 32)


def _estimate(height=50.0, wind=None):
    """A stand-in for ``DriftEstimate`` with what ``GroundMap`` reads: a 120 deg camera, 0.2 s
    decisions, 30 deg/s per unit turn command, an air velocity of 7 m/s ahead."""
    return SimpleNamespace(height=height, fovy=120.0, period=0.2, turn_rate=30.0, wind=wind,
                           air=lambda u, s: np.array([7.0, 0.0]))


def _rows_of(plane, value=GroundMap.HAZARD):
    rows, _ = np.nonzero(plane == value)
    return rows


def test_a_hazard_seen_ahead_moves_behind_as_the_vehicle_flies_on():
    """A hazard in the frame's top rows is drawn in the plane's matching rows at once (the
    plane's central half is the frame at half resolution), and after 2 s of straight flight at
    7 m/s it lies 14 m further back: 14 / (2 h / f) plane rows lower."""
    est = _estimate()
    ground = GroundMap(est, registration=False)
    frame = np.ones(SHAPE, np.uint8)
    frame[0:4, 12:20] = 200                       # ahead of the vehicle, centred
    plane = ground.plane(frame)[0]
    assert plane.dtype == np.uint8 and plane.shape == SHAPE
    assert set(np.unique(plane)) == {GroundMap.UNSEEN, GroundMap.CLEAR, GroundMap.HAZARD}
    before = _rows_of(plane).mean()
    assert 8 <= before <= 10                      # frame rows 0-3 -> plane rows 8-9
    for _ in range(10):
        ground.record((0.0, 0.0))
    np.testing.assert_allclose(ground.position, (14.0, 0.0), atol=1e-9)
    step = 2.0 * est.height / focal_length(SHAPE[0], est.fovy)   # metres per plane row
    after = _rows_of(ground.view(SHAPE)).mean()
    assert after - before == pytest.approx(14.0 / step, abs=0.6)
    cols = np.nonzero(ground.view(SHAPE) == GroundMap.HAZARD)[1]
    assert 12 <= cols.mean() <= 20 - 1            # still straight ahead-behind


def test_a_left_turn_puts_what_was_ahead_to_the_right():
    """A quarter turn to the left (left brake: u > 0, heading counter-clockwise) on the spot
    (no air velocity) turns the plane: the hazard seen ahead is now to the right."""
    est = _estimate()
    est.air = lambda u, s: np.zeros(2)
    ground = GroundMap(est, registration=False)
    frame = np.ones(SHAPE, np.uint8)
    frame[0:4, 12:20] = 200
    ground.plane(frame)
    for _ in range(15):                           # 15 x 0.2 s x 30 deg/s = 90 deg
        ground.record((1.0, 0.0))
    assert ground.heading == pytest.approx(np.pi / 2)
    rows, cols = np.nonzero(ground.view(SHAPE) == GroundMap.HAZARD)
    assert 13 <= rows.mean() <= 18 and cols.mean() > 21


def test_the_wind_estimate_carries_the_dead_reckoning():
    """Ground velocity = air velocity + the estimate's wind (heading frame: ahead, right)."""
    est = _estimate(wind=np.array([-2.0, 1.0]))
    ground = GroundMap(est, registration=False)
    ground.plane(np.ones(SHAPE, np.uint8))
    ground.record((0.0, 0.0))
    np.testing.assert_allclose(ground.position, (5.0 * 0.2, -1.0 * 0.2))   # right = -y


def test_registration_takes_back_a_dead_reckoning_error():
    """The pose set 12 m off (2.2 pixels) after a distinctive frame was written is brought back
    by the same frame (the map's prediction matched with it) to within half a pixel: a hazard
    mask's edges move by whole pixels, so that is all a match of masks resolves."""
    rng = np.random.default_rng(3)
    frame = np.ones(SHAPE, np.uint8)
    for _ in range(6):
        i, j = rng.integers(4, 26, 2)
        frame[i:i + 4, j:j + 3] = 180
    est = _estimate()
    ground = GroundMap(est)
    ground.plane(frame)
    pixel = est.height / focal_length(SHAPE[0], est.fovy)
    ground.position = np.array([10.0, -6.0])
    ground.register(frame)
    assert np.abs(ground.position).max() < pixel / 2
    off = GroundMap(est, registration=False)
    off.plane(frame)
    off.position = np.array([10.0, -6.0])
    off.plane(frame)                              # without registration nothing corrects it
    np.testing.assert_allclose(off.position, (10.0, -6.0))


def test_bad_map_arguments_are_refused_by_name():
    with pytest.raises(ValueError, match="GroundMap cell must be finite and > 0, got 0.0"):
        GroundMap(_estimate(), cell=0)
    with pytest.raises(ValueError, match="GroundMap gain must be finite and >= 0, got -1.0"):
        GroundMap(_estimate(), gain=-1)
    with pytest.raises(ValueError, match="reach must be finite and > 0, got nan"):
        GroundMap(_estimate(), reach=float("nan"))
    with pytest.raises(ValueError, match="rotation_steps must be an integer >= 0, got -1"):
        GroundMap(_estimate(), rotation_steps=-1)
    with pytest.raises(TypeError, match=r"unknown argument\(s\) \['spacing'\]"):
        GroundMap(_estimate(), spacing=1.0)


def test_ground_map_needs_the_wind_estimate():
    with pytest.raises(ValueError, match="ground_map = true needs wind_estimate = true"):
        TrainConfig(ground_map=True)
    with pytest.raises(ValueError, match="ground_map must be"):
        TrainConfig(ground_map="yes", wind_estimate=True)


def test_the_shipped_network_widened_for_the_plane_acts_as_the_shipped_policy():
    """``ground_map`` on a run started from the shipped policy (which has the wind planes):
    the agent's observation gains one plane in front, its first convolutions zero weights for
    it, so the new network's actions are the shipped policy's whatever the plane holds."""
    import torch as th

    from alhat_mj.learning import build_model
    from alhat_mj.learning.policies import init_from_policy, load_policy
    from alhat_mj.learning.view import make_train_env
    env = {"observation_backend": "analytic", "fovy": 120.0, "edge_visible": True}
    cfg = TrainConfig(env=env, torch_threads=1, wind_estimate=True, ground_map=True,
                      init_policy="shipped")
    train_env = make_train_env(cfg)
    obs, _ = train_env.reset(seed=4)
    assert obs.shape == (11, 32, 32)
    assert set(np.unique(obs[0])) <= {GroundMap.UNSEEN, GroundMap.CLEAR, GroundMap.HAZARD}
    model = build_model(cfg, train_env)
    loaded = init_from_policy(model, cfg)
    assert loaded["widened"]
    shipped = load_policy("shipped", env).model
    rng = np.random.default_rng(0)
    for _ in range(5):
        rest = rng.integers(0, 256, (10, 32, 32), dtype=np.uint8)
        plane = rng.choice([0, 64, 255], (1, 32, 32)).astype(np.uint8)
        new, _ = model.predict(np.concatenate([plane, rest]), deterministic=True)
        old, _ = shipped.predict(rest, deterministic=True)
        np.testing.assert_allclose(new, old, atol=1e-6)
    first = model.policy.actor.features_extractor.convs[0].weight
    assert first.shape[1] == 11 and th.count_nonzero(first[:, :1]) == 0


# -- the map heuristic -------------------------------------------------------------------------
def _heuristic_over(grid_value, blocks=(), height=50.0):
    """A ``map-heuristic`` at the origin heading +x, 50 m up in calm air, its map all
    ``grid_value`` but ``blocks`` ((rows: y, cols: x) slices of the grid, value) pairs)."""
    from alhat_mj.baselines.map_heuristic import MapHeuristicPolicy
    policy = MapHeuristicPolicy()
    policy.reset(None)
    policy.estimate.height = height
    policy.map.grid.fill(grid_value)
    for (rows, cols), value in blocks:
        policy.map.grid[rows, cols] = value
    return policy


def _slice_of(ground, lo, hi):
    """Grid index slice of map coordinates [lo, hi) [m]."""
    return slice(int((lo + ground.half_extent) / ground.cell),
                 int((hi + ground.half_extent) / ground.cell))


def test_map_heuristic_flies_on_over_clear_ground_and_turns_off_a_hazard():
    """Its straight touchdown point lies (h / sink) x airspeed ahead; seen clear there it flies
    straight; with a hazard there and to the right of the track it turns left, with the ground
    to the left blocked it turns right."""
    from alhat_mj.baselines.map_heuristic import MapHeuristicPolicy
    policy = _heuristic_over(GroundMap.CLEAR)
    ahead = 50.0 / policy.estimate.sink * policy.estimate.airspeed
    np.testing.assert_allclose(policy.touchdowns(np.zeros(1))[0], (ahead, 0.0))
    assert policy.turn() == 0.0
    g = policy.map
    hazard_right = [((_slice_of(g, -400, 5), _slice_of(g, 0, 400)), GroundMap.HAZARD)]
    policy = _heuristic_over(GroundMap.CLEAR, hazard_right)
    assert policy.turn() > 0                       # left: y > 0 is clear
    hazard_left = [((_slice_of(g, -5, 400), _slice_of(g, 0, 400)), GroundMap.HAZARD)]
    policy = _heuristic_over(GroundMap.CLEAR, hazard_left)
    assert policy.turn() < 0
    left, right = policy.act(np.ones((4, 64, 64), np.uint8))
    assert right > 0 and left == 0                 # the right brake turns it right
    with pytest.raises(ValueError, match="margin must be finite and >= 0, got -1.0"):
        MapHeuristicPolicy(margin=-1)
    with pytest.raises(ValueError, match="frame_size must be an integer >= 1, got 0"):
        MapHeuristicPolicy(frame_size=0)
    with pytest.raises(ValueError, match="frame_size 24 must divide the frames' size 64 x 64"):
        MapHeuristicPolicy(frame_size=24).act(np.ones((4, 64, 64), np.uint8))


def test_map_heuristic_counts_unseen_ground_as_blocked_and_holds_between_decisions():
    """Only a patch seen clear behind it: it turns (round to it) rather than glide onto ground
    no frame showed; nothing seen anywhere: it flies straight.  Between its decisions (every
    2 control steps) it holds the brakes it chose."""
    g = GroundMap(_estimate())
    behind = [((_slice_of(g, -20, 20), _slice_of(g, -55, -20)), GroundMap.CLEAR)]
    policy = _heuristic_over(GroundMap.UNSEEN, behind, height=20.0)
    assert abs(policy.turn()) >= np.radians(90)
    assert _heuristic_over(GroundMap.UNSEEN).turn() == 0.0
    policy = _heuristic_over(GroundMap.CLEAR)
    frame = np.ones((4, 64, 64), np.uint8)
    first = policy.act(frame)
    before = policy.map.position.copy()
    np.testing.assert_array_equal(policy.act(frame), first)
    np.testing.assert_array_equal(policy.map.position, before)   # no decision, no dead reckoning


def test_map_heuristic_flies_alike_in_the_env_and_in_a_training_env():
    """Called every 0.1 s control step with the env's 64 x 64 frames, or once per 0.2 s
    decision with a training env's pooled 32 x 32 view (its demonstrations), it decides on the
    same frames at the same moments: the same episode lands at the same point."""
    import gymnasium as gym

    from alhat_mj.baselines.map_heuristic import MapHeuristicPolicy
    from alhat_mj.learning.view import make_train_env
    from alhat_mj.task import ENV_ID
    env_kwargs = {"observation_backend": "analytic", "fovy": 120.0, "edge_visible": True,
                  "condition": "breezy"}
    touchdowns = []
    for env in (gym.make(ENV_ID, **env_kwargs),
                make_train_env(TrainConfig(env=env_kwargs, wind_estimate=True,
                                           ground_map=True, torch_threads=1))):
        policy = MapHeuristicPolicy()
        obs, _ = env.reset(seed=30790)
        policy.reset(env)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.act(obs, env))
            done = terminated or truncated
        touchdowns.append(np.asarray(info["touchdown_position"], float))
        env.close()
    assert np.all(np.isfinite(touchdowns[0])) and touchdowns[0].shape[-1] >= 2
    np.testing.assert_allclose(touchdowns[0], touchdowns[1], atol=1e-6)
