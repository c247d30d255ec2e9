"""The refinements of the frames-only wind estimate (``DriftEstimate``: ``correlate_values``,
``arc_air``, ``running_start``, ``rotation_steps``; the ``STEADY`` preset), the training
parameter that picks them (``TrainConfig.wind_estimate_params``) and a policy re-fitted with
another estimate (``learning.policy_with_estimate``).  The ``STEADY`` estimate in flight:
``test_drift_heuristic``."""

import json
import math

import numpy as np
import pytest

from alhat_mj.baselines.drift import DriftEstimate
from alhat_mj.learning import TrainConfig


def _with_commands(turns, symmetric, **params):
    estimate = DriftEstimate(**params)
    estimate.reset(None, 0.2)
    estimate._turns, estimate._symmetric = list(turns), list(symmetric)
    return estimate


def test_arc_air_is_the_plain_model_in_straight_flight_and_turns_with_a_turn():
    """Straight (u = 0): the integrated air velocity is the plain model's.  A steady turn u over
    the baseline's n decisions: each decision's air velocity turned by the heading change since
    its midpoint, so the mean points rate u n dt / 2 to the right of the one flown now and is
    shortened by sin(n a / 2) / (n sin(a / 2)), a = rate u dt (the mean of n unit vectors
    spaced a apart)."""
    straight = [0.0] * 6, [0.4] * 6
    plain = _with_commands(*straight, baseline=1.2)._air_velocity()
    arc = _with_commands(*straight, baseline=1.2, arc_air=True)._air_velocity()
    assert arc == pytest.approx(plain)

    u = 0.8
    estimate = _with_commands([u] * 6, [0.0] * 6, baseline=1.2, arc_air=True)
    n, a = estimate.lag, math.radians(estimate.turn_rate) * u * 0.2
    now = estimate.air(u, 0.0)
    mean = estimate._air_velocity()
    turned = math.atan2(mean[1], mean[0]) - math.atan2(now[1], now[0])
    assert n == 6
    assert turned == pytest.approx(n * a / 2)        # > 0: to the right of the heading now
    shrink = math.sin(n * a / 2) / (n * math.sin(a / 2))
    assert np.linalg.norm(mean) == pytest.approx(shrink * np.linalg.norm(now))


def _frames(shift_px, count, shape=(32, 32)):
    """Frames of a hazard pattern moving down the image by ``shift_px`` per decision (the
    camera moving ahead), hazard value 200."""
    rng = np.random.default_rng(0)
    big = np.zeros((shape[0] * 4, shape[1]), np.uint8)
    for _ in range(30):
        i, j = rng.integers(0, big.shape[0]), rng.integers(0, shape[1])
        big[max(0, i - 3):i + 3, max(0, j - 4):j + 4] = 200
    start = big.shape[0] - shape[0] - 1
    return [big[start - k * shift_px:start - k * shift_px + shape[0]] for k in range(count)]


def test_running_start_takes_the_first_sample_whole():
    """The same frames and commands: the plain estimate blends its first sample in from zero
    with weight period / tau, the running start takes it whole, so their first estimates differ
    by exactly that factor; at the second sample the running start is the two samples' mean."""
    frames = _frames(1, 8)
    plain = DriftEstimate(min_height=0.0)
    running = DriftEstimate(min_height=0.0, running_start=True)
    firsts, seconds = [], []
    for estimate in (plain, running):
        estimate.reset(None, 0.2)
        winds = []
        for frame in frames:
            estimate.update(frame)
            estimate.record(np.zeros(2))
            if estimate.wind is not None:
                winds.append(np.array(estimate.wind))
        assert len(winds) >= 2
        firsts.append(winds[0])
        seconds.append(winds[1])
    weight = 0.2 / plain.tau
    assert firsts[0] == pytest.approx(weight * firsts[1])
    assert np.linalg.norm(firsts[1]) > 0.5
    # the plain second estimate is (1 - w) w s1 + w s2, so s2 follows, and the running one
    # must be (s1 + s2) / 2
    s1 = firsts[1]
    s2 = (seconds[0] - (1 - weight) * firsts[0]) / weight
    assert seconds[1] == pytest.approx(0.5 * (s1 + s2))


@pytest.mark.parametrize("kwargs, name", [
    (dict(correlate_values="yes"), "correlate_values"), (dict(arc_air=1), "arc_air"),
    (dict(rotation_steps=-1), "rotation_steps"), (dict(rotation_steps=1.5), "rotation_steps"),
    (dict(rotation_steps=True), "rotation_steps")])
def test_bad_refinements_name_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        DriftEstimate(**kwargs)
    with pytest.raises(TypeError, match="unknown"):
        DriftEstimate(baseline_s=1.0)


def test_the_training_parameter_is_checked_and_reaches_the_view():
    from alhat_mj.learning.view import agent_view

    with pytest.raises(ValueError, match="wind_estimate_params.*baseline"):
        TrainConfig(wind_estimate=True, wind_estimate_params={"baseline": -1.0})
    with pytest.raises(ValueError, match="wind_estimate_params.*unknown"):
        TrainConfig(wind_estimate=True, wind_estimate_params={"speed": 1.0})
    with pytest.raises(ValueError, match="needs wind_estimate"):
        TrainConfig(wind_estimate_params=dict(DriftEstimate.STEADY))
    with pytest.raises(ValueError, match="wind_estimate_params must be a table"):
        TrainConfig(wind_estimate=True, wind_estimate_params=[1.2])
    config = TrainConfig(wind_estimate=True, wind_estimate_params=dict(DriftEstimate.STEADY))
    estimate = agent_view(config).wind.estimate
    assert (estimate.baseline, estimate.rotation_steps, estimate.correlate_values,
            estimate.arc_air, estimate.running_start) == (1.2, 4, True, True, True)
    assert TrainConfig.from_dict(config.to_dict()) == config
    assert agent_view(TrainConfig(wind_estimate=True)).wind.estimate.baseline == 0.4


def test_a_policy_with_another_estimate_keeps_its_weights(tmp_path):
    """``policy_with_estimate``: the shipped weights, byte for byte the same tensors, with the
    ``STEADY`` estimate in the loaded agent's view; its metadata names where they came from.  A
    policy without wind planes is refused."""
    from safetensors.torch import load_file

    from alhat_mj.learning.policies import load_policy, policy_camera, policy_with_estimate
    from alhat_mj.resources import policy_path

    dest = policy_with_estimate("shipped", tmp_path / "steady", DriftEstimate.STEADY)
    source = policy_path("shipped")
    old = load_file(str(source / "policy.safetensors"))
    new = load_file(str(dest / "policy.safetensors"))
    assert old.keys() == new.keys() and all((old[k] == new[k]).all() for k in old)
    meta = json.loads((dest / "metadata.json").read_text())
    shipped = json.loads((source / "metadata.json").read_text())
    assert meta["estimate_from"]["sha256"] == shipped["weights"]["sha256"]
    assert meta["config"]["wind_estimate_params"] == DriftEstimate.STEADY
    assert policy_camera(str(dest)) == policy_camera()           # its camera travels with it
    agent = load_policy(str(dest), {"observation_backend": "analytic", **policy_camera()})
    assert agent.view.wind.estimate.arc_air and agent.view.wind.estimate.baseline == 1.2
    with pytest.raises(ValueError, match="no wind planes"):
        policy_with_estimate("sac_calm", tmp_path / "calm", DriftEstimate.STEADY)
