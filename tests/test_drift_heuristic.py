"""The drift-aware heuristic (``alhat_mj.baselines.drift``): its image-motion estimate on
synthetic masks, its wind estimate against the true wind in flight, and its input checks.

The flights use the analytic backend with 64 x 64 frames (the task's default size)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import alhat_mj  # noqa: F401  (registers the env id)
from alhat_mj.baselines import DriftHeuristicPolicy, make_baseline
from alhat_mj.baselines.drift import DriftEstimate, ImageMotion
from alhat_mj.task.envs import ENV_ID


def _ellipses(shape, seed, n=12):
    """A bool mask of random ellipses, drawn on a grid larger than ``shape`` so that it can be
    cut out shifted and rotated; returns a function (shift_rows, shift_cols, angle) -> mask."""
    rng = np.random.default_rng(seed)
    rows, cols = shape
    centres = rng.uniform(-0.7 * rows, 0.7 * rows, size=(n, 2))
    axes = rng.uniform(4.0, 12.0, size=(n, 2))
    turns = rng.uniform(0.0, math.pi, size=n)

    def view(shift_rows=0.0, shift_cols=0.0, angle=0.0):
        i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
        x, y = j + 0.5 - cols / 2.0, rows / 2.0 - i - 0.5          # right, ahead [px]
        # the camera turned left by `angle` and moved: a ground point at (X, Y) of the first
        # view appears at its rotation by -angle, moved by the image shift
        x, y = x - shift_cols, y + shift_rows
        c, s = math.cos(angle), math.sin(angle)
        gx, gy = c * x - s * y, s * x + c * y
        mask = np.zeros(shape, bool)
        for (cx, cy), (a, b), t in zip(centres, axes, turns):
            dx, dy = gx - cx, gy - cy
            u = dx * math.cos(t) + dy * math.sin(t)
            v = -dx * math.sin(t) + dy * math.cos(t)
            mask |= (u / a) ** 2 + (v / b) ** 2 <= 1.0
        return mask

    return view


@pytest.mark.parametrize("shift_rows, shift_cols, angle_deg",
                         [(3.0, 0.0, 0.0), (0.0, -4.0, 0.0), (2.5, 1.5, 0.0), (2.0, -1.0, 8.0),
                          (-3.0, 2.0, -6.0)])
def test_image_motion_recovers_a_known_shift_and_turn(shift_rows, shift_cols, angle_deg):
    view = _ellipses((64, 64), seed=int(10 * shift_rows + shift_cols) % 97)
    earlier, later = view(), view(shift_rows, shift_cols, math.radians(angle_deg))
    assert 0.05 < earlier.mean() < 0.95
    motion = ImageMotion((64, 64))
    ahead, right, quality = motion.displacement(earlier, later, math.radians(angle_deg))
    # the ground moved down (rows +) when the camera moved ahead, left when it moved right
    assert ahead == pytest.approx(shift_rows, abs=0.5)
    assert right == pytest.approx(-shift_cols, abs=0.5)
    assert quality > 0.8
    if angle_deg:
        # ignoring the turn gives a worse match than undoing it
        assert motion.displacement(earlier, later, 0.0)[2] < quality


def test_image_motion_of_a_uniform_mask_and_bad_shapes():
    motion = ImageMotion((32, 32))
    assert motion.displacement(np.zeros((32, 32), bool), np.ones((32, 32), bool))[2] == 0.0
    with pytest.raises(ValueError, match=r"\(16, 16\)"):
        motion.displacement(np.zeros((16, 16), bool), np.zeros((16, 16), bool))


def _fly(policy, seconds, seed=3, **task):
    env = gym.make(ENV_ID, observation_backend="analytic", **task)
    base = env.unwrapped
    obs, _ = env.reset(seed=seed)
    policy.reset(base)
    estimates, truths = [], []
    for _ in range(int(round(seconds / base.task.config.control_timestep))):
        action = policy.act(obs, base)
        obs, _, terminated, truncated, _ = env.step(action)
        if policy.wind is not None:
            hx, hy = base.physics.heading()
            w = np.asarray(task.get("wind", (0.0, 0.0, 0.0)))[:2]
            estimates.append(np.array(policy.wind))
            truths.append(np.array([w @ (hx, hy), w @ (hy, -hx)]))     # (ahead, right)
        if terminated or truncated:
            break
    env.close()
    return np.array(estimates), np.array(truths)


def test_steady_wind_is_estimated_and_the_canopy_turns_into_it():
    """A steady 4 m/s wind from the side of the initial heading (no turbulence), five flights
    (seeds 0-4): over the second 10 s of each the estimate (heading frame) lies within 1.5 m/s
    of the true wind on average in the median flight, every flight hovers, and the median one
    has turned to within 45 deg of upwind.  One flight alone does not tell: the loop of
    estimate and hover is chaotic — seed 3 reads 0.64 m/s from the ground-relative start and
    2.39 from the air-relative one, while over seeds 0-9 the medians are 0.86 and 0.92."""
    errors, angles = [], []
    for seed in range(5):
        policy = DriftHeuristicPolicy()
        est, true = _fly(policy, 20.0, seed=seed, wind=(0.0, 4.0, 0.0))
        late = slice(len(est) // 2, None)
        errors.append(np.mean(np.linalg.norm(est[late] - true[late], axis=1)))
        assert policy.hovering, seed
        ahead, right = true[-1]
        angles.append(math.degrees(abs(math.atan2(right, -ahead))))
    assert np.median(errors) < 1.5, errors
    assert np.median(angles) < 45.0, angles


def test_the_steady_estimate_tracks_a_steady_wind():
    """The ``STEADY`` estimate in a 4 m/s side wind (no turbulence): over the second 10 s of
    flight within 1.5 m/s of the true wind on average, the plain estimate's bound
    (above; in this one hovering flight the plain one is closer, 0.64 against
    1.06 m/s: the refinements were chosen on the shipped policy's flights in turbulence)."""
    policy = DriftHeuristicPolicy(**DriftEstimate.STEADY)
    assert policy.estimate.baseline == 1.2 and policy.estimate.arc_air
    est, true = _fly(policy, 20.0, wind=(0.0, 4.0, 0.0))
    late = slice(len(est) // 2, None)
    assert len(est) > 50
    assert np.mean(np.linalg.norm(est[late] - true[late], axis=1)) < 1.5


def test_calm_air_reads_as_calm_and_it_flies_the_image_heuristic():
    policy = DriftHeuristicPolicy()
    est, _ = _fly(policy, 15.0)
    assert len(est) > 50
    assert np.median(np.linalg.norm(est, axis=1)) < policy.hover_wind
    assert not policy.hovering


@pytest.mark.parametrize("kwargs, name", [(dict(tau=-1.0), "tau"), (dict(baseline=0.0), "baseline"),
                                          (dict(hover_wind=float("nan")), "hover_wind"),
                                          (dict(hover_brake=1.5), "hover_brake")])
def test_bad_parameters_name_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        DriftHeuristicPolicy(**kwargs)


def test_it_reads_the_decision_period_and_forgets_the_episode():
    policy = make_baseline("drift-heuristic")
    policy.reset(None, repeat=2)
    assert policy.period == pytest.approx(0.2) and policy.lag == 2
    with pytest.raises(ValueError, match="repeat"):
        policy.reset(None, repeat=0)
    policy.wind, policy.hovering = np.ones(2), True
    policy.reset(None)
    assert policy.wind is None and not policy.hovering


@pytest.mark.parametrize("params", [{}, DriftEstimate.STEADY], ids=["plain", "steady"])
def test_an_agent_view_with_wind_estimate_shows_the_heuristics_own_estimate(params):
    """``TrainConfig.wind_estimate``: the two planes in front of the agent's frames hold the
    estimate the drift heuristic steers by (the same ``DriftEstimate`` on the same pooled frames
    and commands), to the planes' resolution of 1/16 m/s, at every decision of a windy flight;
    with ``wind_estimate_params`` the estimate of those arguments."""
    from alhat_mj.learning import TrainConfig
    from alhat_mj.learning.view import WindPlanes, make_train_env

    cfg = TrainConfig(wind_estimate=True, wind_estimate_params=dict(params),
                      env=dict(observation_backend="analytic", wind=(0.0, 4.0, 0.0)))
    env = make_train_env(cfg)
    obs, _ = env.reset(seed=3)
    pilot = DriftHeuristicPolicy(**params)
    pilot.reset(env)
    largest = 0.0
    for _ in range(100):
        action = pilot.act(obs, env)
        shown = (obs[:2, 0, 0].astype(float) - 128.0) / WindPlanes.SCALE
        wind = np.zeros(2) if pilot.wind is None else pilot.wind
        assert np.all(np.abs(shown - wind) <= 0.5 / WindPlanes.SCALE + 1e-9)
        largest = max(largest, float(np.hypot(*shown)))
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    env.close()
    assert largest > 2.0        # it saw the 4 m/s wind (the planes are not stuck at zero)
