"""Baseline policies (``alhat_mj.baselines``) and their evaluation (``alhat_mj.evaluation``).

Every episode here runs on the analytic backend with 32 x 32 frames (~0.5 s an episode)."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest

import alhat_mj  # noqa: F401  (registers the env id)
from alhat_mj.baselines import (
    BASELINES,
    CircleHeuristicPolicy,
    ImageHeuristicPolicy,
    Policy,
    RandomPolicy,
    SeenGroundVectorFieldPolicy,
    SeenMapVectorFieldPolicy,
    StraightPolicy,
    VectorFieldPolicy,
    differential_brakes,
    make_baseline,
)
from alhat_mj.evaluation import (
    EpisodeRecord,
    EvaluationResult,
    evaluate,
    format_table,
    wilson_interval,
)
from alhat_mj.task import OUTCOMES
from alhat_mj.task.envs import ENV_ID

ENV_KWARGS = dict(observation_backend="analytic", image_size=(32, 32))


@pytest.fixture(scope="module")
def env():
    e = gym.make(ENV_ID, **ENV_KWARGS)
    yield e
    e.close()


# -- Wilson interval ------------------------------------------------------------------------
def _wilson_by_formula(k, n, z=1.959964):
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


@pytest.mark.parametrize("k, n", [(0, 10), (5, 10), (10, 10), (3, 40), (1, 1)])
def test_wilson_interval_matches_formula(k, n):
    low, high = wilson_interval(k, n)
    lo_ref, hi_ref = _wilson_by_formula(k, n)
    assert low == pytest.approx(max(lo_ref, 0.0), abs=1e-8)       # z = 1.959964 vs exact
    assert high == pytest.approx(min(hi_ref, 1.0), abs=1e-8)
    assert 0.0 <= low <= k / n <= high <= 1.0


def test_wilson_interval_is_the_formula_to_six_decimals_for_every_count():
    for n in (1, 7, 50, 200):
        for k in range(n + 1):
            lo_ref, hi_ref = _wilson_by_formula(k, n)
            low, high = wilson_interval(k, n)
            assert abs(low - max(lo_ref, 0.0)) < 5e-7
            assert abs(high - min(hi_ref, 1.0)) < 5e-7


def test_wilson_interval_known_values():
    # z^2 = 3.841459: 0/10 -> [0, z^2 / (n + z^2)]; 5/10 -> 0.5 -+ z sqrt(n/4 + z^2/4) / (n + z^2)
    z2 = 1.959964 ** 2
    assert wilson_interval(0, 10) == pytest.approx((0.0, z2 / (10 + z2)), abs=1e-8)  # (0, 0.2775)
    assert wilson_interval(10, 10) == pytest.approx((10 / (10 + z2), 1.0), abs=1e-8)
    half = 1.959964 * math.sqrt(10 / 4 + z2 / 4) / (10 + z2)
    assert wilson_interval(5, 10) == pytest.approx((0.5 - half, 0.5 + half), abs=1e-8)
    assert wilson_interval(5, 10) == pytest.approx((0.23659, 0.76341), abs=1e-5)


@pytest.mark.parametrize("k, n, name", [
    (0, 0, "n must"), (1, -3, "n must"), (1, 2.0, "n must"), (-1, 10, "successes must"),
    (11, 10, "successes must"), (1.5, 10, "successes must"), (None, 10, "successes must")])
def test_wilson_interval_bad_input(k, n, name):
    with pytest.raises(ValueError, match=name):
        wilson_interval(k, n)


# -- policies ---------------------------------------------------------------------------------
def test_registry_and_unknown_name():
    assert set(BASELINES) == {"straight", "random", "vector-field", "vector-field-wind",
                              "vector-field-seen", "vector-field-seen-ground", "image-heuristic",
                              "circle-heuristic", "drift-heuristic", "map-heuristic",
                              "touchdown-heuristic"}
    for name in BASELINES:
        policy = make_baseline(name, seed=3)
        assert policy.name == name and isinstance(policy, Policy)
    with pytest.raises(ValueError, match="no-such-policy") as err:
        make_baseline("no-such-policy")
    assert "vector-field" in str(err.value)


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_each_baseline_runs_an_episode(env, name):
    result = evaluate(make_baseline(name), episodes=1, seed=7, env=env)
    (record,) = result.records
    assert record.outcome in OUTCOMES and record.length > 0
    assert record.clipped_actions == 0


@pytest.mark.parametrize("name", sorted(BASELINES))
def test_actions_are_valid(env, name):
    policy = make_baseline(name)
    obs, _ = env.reset(seed=11)
    policy.reset(env.unwrapped)
    for _ in range(30):
        a = policy.act(obs, env.unwrapped)
        assert a.dtype == np.float32 and a.shape == (2,)
        assert np.all((a >= 0) & (a <= 1))
        obs, *_ = env.step(a)


def test_image_heuristic_reads_only_the_frames():
    policy = ImageHeuristicPolicy()
    policy.reset(None)                                  # no env needed at all
    obs = np.ones((4, 32, 32), np.uint8)
    obs[-1, :, 20:] = 200                               # hazard on the right, into the centre
    obs[-1, :, :4] = 200                                # a thinner strip on the left
    left, right = policy.act(obs, None)
    assert left > 0 and right == 0                      # turns left, away from the heavier side
    left, right = policy.act(obs[:, :, ::-1].copy(), None)
    assert right > 0 and left == 0
    # only the latest frame matters
    older = obs.copy()
    older[:3] = 255
    np.testing.assert_array_equal(policy.act(older, None), policy.act(obs, None))
    # clear ground: circles (loiters) on one brake
    clear = policy.act(np.ones((4, 32, 32), np.uint8), None)
    assert sorted(clear.tolist()) == [0.0, 1.0]


# -- circle heuristic -------------------------------------------------------------------------
def test_full_brake_circle_matches_the_circle_heuristic_constants(env):
    """Re-measures the circle the heuristic relies on: after 4 s of straight flight one brake
    is pulled fully; for 15 s (more than a turn) C and the payload stay within circle_reach of
    the centre circle_ahead ahead and circle_side to the braked side of where it was pulled."""
    policy = CircleHeuristicPolicy()
    base = env.unwrapped
    for seed, side in [(1, 1), (2, -1), (3, 1)]:
        env.reset(seed=seed)
        for _ in range(40):
            env.step(np.zeros(2, np.float32))
        c0 = base.physics.confluence_position()[:2].copy()
        ahead = np.array(base.physics.heading())
        right = np.array([ahead[1], -ahead[0]])
        centre = c0 + policy.circle_ahead * ahead - side * policy.circle_side * right
        dist = []
        for _ in range(150):
            *_, terminated, truncated, _ = env.step(differential_brakes(side))
            for point in (base.physics.confluence_position(), base.physics.payload_position()):
                dist.append(np.linalg.norm(point[:2] - centre))
            if terminated or truncated:
                break
        assert len(dist) > 200                           # most of a turn was flown
        assert max(dist) <= 15.6 + 0.3, (seed, max(dist))
        assert min(dist) >= 10.0, (seed, min(dist))       # a circle around it, not near it


def test_seen_map_holds_exactly_the_hazards_the_frames_showed(env):
    """The seen-map vector field's map: every hazard pixel of every frame lies in a hazard it
    marked seen, every hazard it marked seen held a pixel centre of some frame, the map only
    grows, and it is far from the whole field."""
    from alhat_mj.task.observation import ground_points
    policy = SeenMapVectorFieldPolicy()
    obs, _ = env.reset(seed=11)
    base = env.unwrapped
    policy.reset(base)
    cfg = base.task.config
    hazards = base.task.hazards
    shown = np.zeros(len(hazards), bool)
    previous = np.zeros(len(hazards), bool)
    done, frames_with_hazard = False, 0
    while not done:
        action = policy.act(obs, base)
        physics = base.physics
        points = ground_points(cfg.image_size, cfg.fovy, physics.confluence_position(),
                               physics.heading()).reshape(-1, 2)
        shown |= hazards.membership(points).any(axis=0)   # every hazard, no culling
        pixels = obs[-1].reshape(-1) > 1                  # hazard pixels of the latest frame
        frames_with_hazard += bool(pixels.any())
        assert hazards.subset(policy.seen).contains(points[pixels]).all()
        assert (policy.seen >= previous).all()
        previous = policy.seen.copy()
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    np.testing.assert_array_equal(policy.seen, shown)
    assert frames_with_hazard > 10 and 0 < policy.seen.sum() < len(hazards) / 4
    assert info["outcome"] in OUTCOMES


def test_seen_ground_is_the_frame_footprint_and_blocks_the_unseen_touchdown(env):
    """Observed ground after the first frame: the ground below C and just inside the footprint's
    corners, not just outside its edges; the straight-glide touchdown point (1.86 h ahead) is
    unobserved; the ground-blocking law touches down on observed ground."""
    from alhat_mj.task.observation import ground_footprint
    obs, _ = env.reset(seed=4)
    base = env.unwrapped
    blocked, free = SeenGroundVectorFieldPolicy(), SeenMapVectorFieldPolicy()
    for policy in (blocked, free):
        policy.reset(base)
        policy.observe(base)
    c = base.physics.confluence_position()
    a = np.asarray(base.physics.heading())
    right = np.array([a[1], -a[0]])
    cfg = base.task.config
    half_ahead, half_right = ground_footprint(cfg.image_size, cfg.fovy, c[2])
    inside = [c[:2], c[:2] + 0.95 * (half_ahead * a + half_right * right),
              c[:2] + 0.95 * (-half_ahead * a - half_right * right)]
    outside = [c[:2] + 1.1 * half_ahead * a, c[:2] - 1.1 * half_right * right]
    assert blocked.ground_known(np.array(inside)).all()
    assert not blocked.ground_known(np.array(outside)).any()
    assert free.ground_known(np.array(outside)).all()            # the other law aims anywhere
    target = blocked.predicted_touchdown(base.physics)
    assert np.linalg.norm(target - c[:2]) > 1.5 * c[2]
    assert not blocked.ground_known(target[None])[0]
    # flown to the ground, it touches down on ground some frame showed
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(blocked.act(obs, base))
        done = terminated or truncated
    assert info["outcome"] == "safe_landing"
    assert blocked.ground_known(np.asarray(info["touchdown_position"][:2])[None])[0]
    with pytest.raises(ValueError, match="ground_cell"):
        SeenMapVectorFieldPolicy(ground_cell=0.0)


def test_refusing_unseen_ground_lands_safely_where_aiming_at_it_does_not(env):
    """Fixed seeds 0-11 (32 x 32 frames): the seen-ground law lands all 12 safely, the law that
    aims at unseen touchdown points fewer (measured: 12 and 10)."""
    ground = evaluate(make_baseline("vector-field-seen-ground"), episodes=12, seed=0, env=env)
    seen = evaluate(make_baseline("vector-field-seen"), episodes=12, seed=0, env=env)
    assert ground.summary()["safe_landing"] == 1.0
    assert seen.summary()["safe_landing"] < 1.0


def test_circle_heuristic_height_bound_holds_along_episodes():
    """h_lo never exceeds the true height of C: in the eval env and in the training env
    (pooled frames, action repeat 2, whose decision period reset() must find)."""
    from alhat_mj.learning.view import AgentObservation, AgentView
    plain = gym.make(ENV_ID, observation_backend="analytic", image_size=(64, 64))
    inner = gym.make(ENV_ID, observation_backend="analytic", image_size=(64, 64))
    wrapped = AgentObservation(inner, AgentView(inner.observation_space, pool=2,
                                                action_repeat=2))
    for env, period in ((plain, 0.1), (wrapped, 0.2)):
        policy = CircleHeuristicPolicy()
        committed = 0
        for seed in (5, 6):
            obs, _ = env.reset(seed=seed)
            policy.reset(env)
            assert policy.period == pytest.approx(period)
            base = env.unwrapped
            done, bounds = False, 0
            while not done:
                action = policy.act(obs, env)
                h = base.physics.confluence_position()[2]
                if policy._h_lo is not None:
                    assert policy._h_lo <= h + 1e-9, (seed, policy._h_lo, h)
                    bounds += 1
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            assert bounds > 50
            committed += bool(policy.committed)
            if policy.committed:
                assert info["outcome"] == "safe_landing"
        assert committed >= 1
        env.close()


def _frame_with_corner_hazard(value, size=64):
    obs = np.ones((4, size, size), np.uint8)
    obs[-1, -6:, -6:] = value                       # behind, right: outside both discs
    return obs


def test_circle_heuristic_commits_to_a_clear_disc_and_keeps_it():
    policy = CircleHeuristicPolicy()
    policy.reset(None)                                 # Table 1 constants, no env needed
    # h/h_0 = 1 (value 128): h_lo = 99.6 m, the frame spans +-57 m: the left disc fits, clear
    np.testing.assert_array_equal(policy.act(_frame_with_corner_hazard(128), None), [1.0, 0.0])
    assert policy.committed == 1
    assert policy._h_lo == pytest.approx(100 * (1 - 128 / 255) / 0.5)
    # committed: keeps circling whatever it sees
    np.testing.assert_array_equal(policy.act(np.full((4, 64, 64), 200, np.uint8), None), [1.0, 0.0])
    # the left disc blocked by a hazard on the left: commits to the right circle
    policy.reset(None)
    obs = _frame_with_corner_hazard(128)
    obs[-1, :, :24] = 128
    np.testing.assert_array_equal(policy.act(obs, None), [0.0, 1.0])
    assert policy.committed == -1
    # both blocked (hazard straight ahead in both discs): no commitment, the image heuristic
    policy.reset(None)
    obs = _frame_with_corner_hazard(128)
    obs[-1, 10:28, 8:56] = 128
    assert policy.act(obs, None).tolist() == ImageHeuristicPolicy().act(obs, None).tolist()
    assert policy.committed == 0
    # too low for the disc to fit in the frame (h/h_0 = 0.3 at release: h_lo = 30 m)
    policy.reset(None)
    policy.act(_frame_with_corner_hazard(int(np.ceil(255 * (1 - 0.5 * 0.3)))), None)
    assert policy.committed == 0 and policy._h_lo == pytest.approx(30.0, abs=0.5)
    # no hazard seen yet: no height, no commitment
    policy.reset(None)
    policy.act(np.ones((4, 64, 64), np.uint8), None)
    assert policy.committed == 0 and policy._h_lo is None


def test_circle_heuristic_margin_must_cover_the_centre_offset():
    with pytest.raises(ValueError, match="margin 0.0"):
        CircleHeuristicPolicy(margin=0.0)


def test_straight_is_zero_and_random_reseeds_per_episode(env):
    assert np.array_equal(StraightPolicy().act(None, None), np.zeros(2, np.float32))
    policy = RandomPolicy(seed=1)
    env.reset(seed=3)
    policy.reset(env.unwrapped)
    first = [policy.act(None, None) for _ in range(5)]
    env.reset(seed=4)
    policy.reset(env.unwrapped)
    other = policy.act(None, None)
    env.reset(seed=3)
    policy.reset(env.unwrapped)
    again = [policy.act(None, None) for _ in range(5)]
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first[0], other)


# -- evaluation -------------------------------------------------------------------------------
def test_evaluation_is_deterministic(env):
    a = evaluate(RandomPolicy(seed=2), episodes=2, seed=5, env=env)
    b = evaluate(RandomPolicy(seed=2), episodes=2, seed=5, env=env)
    assert a.records == b.records
    assert [r.seed for r in a.records] == [5, 6]
    c = evaluate(VectorFieldPolicy(), episodes=1, seed=5, env=env)
    d = evaluate(VectorFieldPolicy(), episodes=1, seed=5, env=env)
    assert c.records == d.records


def test_vector_field_beats_straight(env):
    # measured: seeds 100-111 straight 4/12, vector field 12/12 safe; over the eight blocks
    # of 12 in seeds 0-95 straight lands 4-8 safely, the vector field 12 every time
    straight = evaluate(StraightPolicy(), episodes=12, seed=100, env=env)
    field = evaluate(VectorFieldPolicy(), episodes=12, seed=100, env=env)
    n_straight = sum(r.outcome == "safe_landing" for r in straight.records)
    n_field = sum(r.outcome == "safe_landing" for r in field.records)
    assert n_field >= 11 and n_field >= n_straight + 3, (n_field, n_straight)
    assert field.summary()["mean_clearance"] > straight.summary()["mean_clearance"] + 5.0


class _GlidingPhysics:
    """A stand-in for the task's ``Physics``: C at (x, y, 50) gliding with ground velocity
    ``v`` [m/s, world] and sink 2 m/s (T = 25 s to the ground) in the wind ``w``, heading
    ``h``."""

    def __init__(self, v, w, h=(1.0, 0.0)):
        self.v, self.w, self.h = np.array([*v, -2.0]), np.array([*w, 0.0]), tuple(h)
        self.flight = self

    def confluence_velocity(self):
        return self.v.copy()

    def confluence_position(self):
        return np.array([10.0, -5.0, 51.0])

    def payload_position(self):
        return np.array([10.0, -5.0, 50.5])

    def payload_bottom(self):
        return 50.0

    def heading(self):
        return self.h

    def wind_at(self, point):
        assert point[2] == 51.0          # read at C
        return self.w.copy()


def test_the_wind_aware_law_glides_along_the_ground_track_and_turns_in_the_wind():
    """``vector-field-wind``'s straight glide: P + T v_g along the ground track (the law's
    runs T |v_g| along the heading); a candidate turned by delta: P + T (R(delta) v_a + w)."""
    from alhat_mj.baselines import WindAwareVectorFieldPolicy
    # heading +x, air velocity (7, 0) along it, a 3 m/s wind towards +y: ground (7, 3)
    phys = _GlidingPhysics(v=(7.0, 3.0), w=(0.0, 3.0))
    law, aware = VectorFieldPolicy(), WindAwareVectorFieldPolicy()
    start = np.array([10.0, -5.0])
    np.testing.assert_allclose(aware.predicted_touchdown(phys), start + 25.0 * np.array([7, 3]))
    np.testing.assert_allclose(law.predicted_touchdown(phys),
                               start + 25.0 * np.hypot(7, 3) * np.array([1.0, 0.0]))
    turns = np.array([0.0, np.pi / 2, np.pi])
    glide = aware.glide_range(phys)
    pts = aware.turned_touchdowns(phys, start, turns, glide)
    np.testing.assert_allclose(pts, start + 25.0 * np.array([[7, 3], [0, 10], [-7, 3]]),
                               atol=1e-9)
    # in calm air the turned glides are the ground velocity turned (the law's, along the track)
    calm = _GlidingPhysics(v=(0.0, 6.0), w=(0.0, 0.0), h=(0.0, 1.0))
    np.testing.assert_allclose(aware.turned_touchdowns(calm, start, turns, 150.0),
                               law.turned_touchdowns(calm, start, turns, 150.0), atol=1e-9)
    # hardly moving over the ground (held by the wind): the heading, as the law
    held = _GlidingPhysics(v=(0.05, 0.0), w=(-7.0, 0.0), h=(1.0, 0.0))
    np.testing.assert_allclose(aware.glide_direction(held), [1.0, 0.0])
    np.testing.assert_allclose(aware.turned_touchdowns(held, start, turns, 1.0),
                               law.turned_touchdowns(held, start, turns, 1.0))


def test_the_wind_aware_law_takes_its_wind_from_the_truth_nothing_or_the_frames_estimate():
    """``wind="none"``: the ground velocity turned; ``"estimate"``: the drift estimate's
    (ahead, right) turned into the world by the heading (right of +x is -y), zero before its
    first sample; another source is refused naming ``wind``."""
    from alhat_mj.baselines import WindAwareVectorFieldPolicy
    phys = _GlidingPhysics(v=(7.0, 3.0), w=(0.0, 3.0))
    start, turns = np.array([10.0, -5.0]), np.array([0.0, np.pi / 2])
    none = WindAwareVectorFieldPolicy(wind="none")
    np.testing.assert_allclose(none.turned_touchdowns(phys, start, turns, 0.0),
                               start + 25.0 * np.array([[7, 3], [-3, 7]]), atol=1e-9)
    est = WindAwareVectorFieldPolicy(wind="estimate")
    est.reset(None, 1)
    np.testing.assert_allclose(est.wind_now(phys), [0.0, 0.0])
    est.estimate.wind = np.array([1.0, 3.0])           # 1 m/s ahead (+x), 3 m/s to the right
    np.testing.assert_allclose(est.wind_now(phys), [1.0, -3.0])
    np.testing.assert_allclose(est.turned_touchdowns(phys, start, turns, 0.0),
                               start + 25.0 * np.array([[7, 3], [-5, 3]]), atol=1e-9)
    assert WindAwareVectorFieldPolicy().wind_now(phys).tolist() == [0.0, 3.0]
    with pytest.raises(ValueError, match="wind must be one of .*got 'gps'"):
        WindAwareVectorFieldPolicy(wind="gps")


def test_summary_json_round_trip_and_table(env, tmp_path):
    result = evaluate(StraightPolicy(), episodes=2, seed=0, env=env)
    s = result.summary()
    assert s["episodes"] == 2
    rates = [s["safe_landing"]] + [s[o] for o in OUTCOMES[1:]]
    assert sum(rates) == pytest.approx(1.0)
    low, high = s["safe_landing_ci95"]
    assert low <= s["safe_landing"] <= high
    path = result.save_json(tmp_path / "out" / "straight.json")
    data = json.loads(path.read_text())
    assert data["policy"] == "straight" and data["episodes"] == 2
    assert len(data["records"]) == 2
    for rec, orig in zip(data["records"], result.records):
        rec = {k: tuple(v) if isinstance(v, list) else v for k, v in rec.items()}
        assert EpisodeRecord(**rec) == orig
    table = format_table([result, evaluate(RandomPolicy(), episodes=1, seed=0, env=env)])
    lines = table.splitlines()
    assert len(lines) == 4 and lines[0].startswith("| policy |")
    assert lines[2].startswith("| straight | 2 |") and lines[3].startswith("| random | 1 |")


def test_summary_of_records_without_touchdown():
    result = EvaluationResult("x", 0, 2, [
        EpisodeRecord(0, "flipped", None, None, -100.0, 10, 0),
        EpisodeRecord(1, "time_limit", None, None, 5.0, 900, 0)])
    s = result.summary()
    assert s["flipped"] == 0.5 and s["time_limit"] == 0.5 and s["safe_landing"] == 0.0
    assert math.isnan(s["mean_clearance"])
    assert result.to_dict()["mean_clearance"] is None       # JSON-able: no NaN
    json.dumps(result.to_dict(), allow_nan=False)
    assert "n/a" in format_table([result])


@pytest.mark.parametrize("kwargs, name", [(dict(episodes=0), "episodes"),
                                          (dict(episodes=2.5), "episodes"),
                                          (dict(seed=-1), "seed"),
                                          (dict(seed="3"), "seed")])
def test_evaluate_bad_input_names_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        evaluate(StraightPolicy(), env_kwargs=ENV_KWARGS, **kwargs)


def test_evaluate_makes_its_own_env_with_progress():
    result = evaluate(StraightPolicy(), episodes=1, seed=2, env_kwargs=ENV_KWARGS, progress=True)
    assert len(result.records) == 1 and result.records[0].seed == 2


def test_mcnemar_exact_known_values_and_bad_input():
    from alhat_mj.evaluation import mcnemar_exact
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(4, 0) == pytest.approx(0.125)              # 2 / 2^4
    assert mcnemar_exact(10, 2) == pytest.approx(2 * (1 + 12 + 66) / 4096)
    assert mcnemar_exact(2, 10) == mcnemar_exact(10, 2)
    assert mcnemar_exact(5, 5) == 1.0                                # capped
    with pytest.raises(ValueError, match="b must be"):
        mcnemar_exact(-1, 2)


def test_paired_comparison_counts_the_discordant_episodes_on_shared_seeds():
    from alhat_mj.evaluation import paired_comparison

    def result(name, outcomes, first_seed=0):
        return EvaluationResult(name, first_seed, len(outcomes), [
            EpisodeRecord(first_seed + i, o, None, None, 0.0, 1, 0)
            for i, o in enumerate(outcomes)])
    a = result("a", ["safe_landing", "safe_landing", "hazard_landing", "safe_landing"])
    b = result("b", ["hazard_landing", "safe_landing", "safe_landing", "out_of_bounds", "x"], 0)
    r = paired_comparison(a, b)
    assert (r["episodes"], r["first_safe"], r["second_safe"]) == (4, 3, 2)
    assert (r["only_first_safe"], r["only_second_safe"]) == (2, 1)
    assert (r["either_safe"], r["neither_safe"]) == (4, 0)  # seed 2 b lands, 3 a lands
    both_fail = paired_comparison(result("a", ["flipped", "safe_landing", "hazard_landing"]),
                                  result("b", ["hazard_landing", "flipped", "safe_landing"]))
    assert (both_fail["either_safe"], both_fail["neither_safe"]) == (2, 1)
    assert r["difference_pp"] == pytest.approx(25.0) and r["mcnemar_p"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="share no seed"):
        paired_comparison(a, result("c", ["safe_landing"], first_seed=10))


def _diagnostic(name):
    """A module of training/diagnostics/ by file name (they are scripts, not a package)."""
    import importlib.util
    import pathlib
    path = pathlib.Path(__file__).parents[1] / f"training/diagnostics/{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_returns_by_outcome_groups_an_evaluations_records(tmp_path, capsys):
    """training/diagnostics/returns_by_outcome.py: per outcome, the count, mean / median / range
    of the return and the mean return per env step, from an ``alhat evaluate --json`` file."""
    module = _diagnostic("returns_by_outcome")
    records = [dict(outcome="safe_landing", episode_return=-100.0, length=100,
                    touchdown_clearance=4.0),
               dict(outcome="safe_landing", episode_return=-300.0, length=300,
                    touchdown_clearance=12.0),
               dict(outcome="safe_landing", episode_return=50.0, length=50,
                    touchdown_clearance=5.0),
               dict(outcome="flipped", episode_return=-200.0, length=40,
                    touchdown_clearance=None)]
    table = module.by_outcome(records)
    assert list(table) == ["safe_landing", "flipped"]
    assert table["safe_landing"] == pytest.approx(dict(
        episodes=3, mean=-350 / 3, median=-100.0, low=-300.0, high=50.0, length=150.0,
        per_step=-1 / 3, clearance=5.0))
    assert table["flipped"]["per_step"] == -5.0 and table["flipped"]["clearance"] is None
    saved = tmp_path / "eval.json"
    saved.write_text(json.dumps({"policy": "sac", "records": records}))
    assert module.main([str(saved)]) == 0
    out = capsys.readouterr().out
    assert "| flipped | 1 | -200 | -200 | -200 to -200 | 40 | -5.00 |  |" in out
    assert "| safe_landing | 3 | -117 | -100 | -300 to 50 | 150 | -0.33 | 5.0 |" in out
    with pytest.raises(SystemExit):
        module.main([str(tmp_path / "missing.json")])


def test_pooled_comparison_sums_the_pairs_and_tests_the_sums():
    from alhat_mj.evaluation import mcnemar_exact, pooled_comparison
    one = dict(first="a", second="b", episodes=10, first_safe=9, second_safe=7,
               only_first_safe=3, only_second_safe=1, either_safe=10, neither_safe=0)
    two = dict(one, episodes=5, first_safe=4, second_safe=5, only_first_safe=0,
               only_second_safe=1, either_safe=5)
    r = pooled_comparison([one, two])
    assert (r["episodes"], r["first_safe"], r["second_safe"]) == (15, 13, 12)
    assert (r["only_first_safe"], r["only_second_safe"], r["either_safe"]) == (3, 2, 15)
    assert r["difference_pp"] == pytest.approx(100 / 15)
    assert r["mcnemar_p"] == mcnemar_exact(3, 2) and (r["first"], r["second"]) == ("a", "b")
    with pytest.raises(ValueError, match="no comparison"):
        pooled_comparison([])


def test_failure_anatomy_files_each_failure_under_one_kind():
    """training/diagnostics/failure_anatomy.py: a hazard landing by where its ground point was
    LOOKBACK s before touchdown, a flip by its brakes over the last BRAKE_WINDOW s."""
    module = _diagnostic("failure_anatomy")
    dt, n = 0.1, 200
    brakes = np.zeros((n, 2))
    late = np.where(np.arange(n) < n - 50, 5.0, -1.0)       # clear until 5 s before the end
    early = np.where(np.arange(n) < n - 150, 5.0, -1.0)     # inside since 15 s before it
    assert module.classify("safe_landing", late, brakes, dt) is None
    assert module.classify("hazard_landing", late, brakes, dt) == "hazard, entered in the last 10 s"
    assert module.classify("hazard_landing", early, brakes, dt) == "hazard, over it 10 s before"
    spiral = brakes.copy()
    spiral[-20:] = (1.0, 0.1)                              # the last 2 s: one brake down
    assert module.classify("flipped", late, spiral, dt) == "flip, one-sided brake"
    spiral[-10:] = 0.0                                     # only 1 s of it: mean 0.45 < 0.5
    assert module.classify("flipped", late, spiral, dt) == "flip, other"
    deep = brakes.copy()
    deep[-20:] = (0.95, 0.8)
    assert module.classify("flipped", late, deep, dt) == "flip, deep brake"
    assert module.classify("out_of_bounds", late, brakes, dt) == "out of bounds"
    assert module.classify("time_limit", late, brakes, dt) == "time limit"


def test_failure_anatomy_report_pairs_two_policies_on_their_seeds():
    module = _diagnostic("failure_anatomy")

    def row(seed, outcome, kind, wind=2.0, height=0.3):
        return dict(seed=seed, outcome=outcome, kind=kind, wind_speed=wind, end_height=height)
    a = [row(0, "safe_landing", None), row(1, "flipped", "flip, deep brake", 4.0, 7.0),
         row(2, "hazard_landing", "hazard, entered in the last 10 s", 3.0),
         row(3, "hazard_landing", "hazard, entered in the last 10 s", 1.0)]
    b = [row(0, "hazard_landing", "hazard, over it 10 s before"), row(1, "safe_landing", None),
         row(2, "safe_landing", None), row(3, "out_of_bounds", "out of bounds")]
    text = module.report(a, b)
    assert text.startswith("safe landings 1 / 4")
    assert "| hazard, entered in the last 10 s | 2 | 2.0 | 0.3 | 1 |" in text
    assert "| flip, deep brake | 1 | 4.0 | 7.0 | 1 |" in text
    assert "either policy lands 3 / 4 (75.0 %), neither 1" in text
    assert "the other landed" not in module.report(a)
    with pytest.raises(ValueError, match="same seeds"):
        module.report(a, b[:3])


def test_failure_anatomy_checks_against_before_it_flies(tmp_path, capsys):
    """A missing --against file or one of other seeds is refused before any episode is flown
    (a parser error naming --against, exit 2), not after the flights."""
    module = _diagnostic("failure_anatomy")
    other = tmp_path / "other.json"
    other.write_text(json.dumps([dict(seed=s, outcome="safe_landing", kind=None,
                                      wind_speed=0.0, end_height=0.0) for s in (5, 6)]))
    for path, message in ((tmp_path / "missing.json", "not a --json file"),
                          (other, "holds other seeds than --seed 7 --episodes 2")):
        with pytest.raises(SystemExit) as exit_:
            module.main(["--policy", "no-such-policy", "--seed", "7", "--episodes", "2",
                         "--against", str(path)])
        assert exit_.value.code == 2 and message in capsys.readouterr().err


def test_failure_anatomy_with_workers_gives_the_serial_rows(tmp_path):
    """--workers 2 (alhat_mj.parallel.map_chunks) writes the rows of the serial run, in seed
    order (run as the script it is: its workers import it as the main module)."""
    import pathlib
    import subprocess
    import sys
    script = pathlib.Path(__file__).parents[1] / "training/diagnostics/failure_anatomy.py"
    rows = {}
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}.json"
        proc = subprocess.run([sys.executable, str(script), "--policy", "straight",
                               "--backend", "analytic", "--seed", "25400", "--episodes", "5",
                               "--workers", workers, "--json", str(out)],
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
        rows[workers] = json.loads(out.read_text())
    assert [r["seed"] for r in rows["2"]] == list(range(25400, 25405))
    assert rows["1"] == rows["2"]


def test_sampled_policy_keeps_one_sample_per_action_and_acts_as_its_agent():
    from alhat_mj.evaluation import SampledPolicy
    kwargs = dict(observation_backend="analytic")
    plain = evaluate(make_baseline("straight"), episodes=2, seed=7, env_kwargs=kwargs)
    sampled = SampledPolicy(make_baseline("straight"), lambda env: float(env.physics.data.time))
    result = evaluate(sampled, episodes=2, seed=7, env_kwargs=kwargs)
    assert sampled.name == "straight" and len(sampled.tracks) == 2
    for track, record, same in zip(sampled.tracks, result.records, plain.records):
        assert len(track) == record.length and record == same     # flights unchanged
        assert track[0] == 0.0 and np.all(np.diff(track) > 0)      # before each action


def test_geometry_probe_ridge_scores_held_out_rows():
    """training/diagnostics/geometry_probe.py: a label linear in the features is read back
    (held-out R^2 near 1, with a fixed penalty and with 'cv'); labels unrelated to them score
    no better than their mean (R^2 <= ~0) — so a probe cannot read geometry that is not there."""
    module = _diagnostic("geometry_probe")
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 30))
    y = x[:, :3] @ np.array([[1.0], [-2.0], [0.5]]) + 0.05 * rng.normal(size=(400, 1))
    for alpha in (10.0, "cv"):
        assert module.ridge_r2(x[:200], y[:200], x[200:], y[200:], alpha) > 0.98
    noise = rng.normal(size=(400, 2))
    assert module.ridge_r2(x[:200], noise[:200], x[200:], noise[200:], "cv") < 0.05
    assert module.ALPHAS[0] > 0


def test_flip_tracks_prints_the_last_seconds_of_an_episode(capsys):
    """training/diagnostics/flip_tracks.py: the outcome, then every --every-th control step of
    the last --last seconds (height, attitude, brakes); a bad --last is refused."""
    module = _diagnostic("flip_tracks")
    assert module.main(["--policy", "straight", "--seeds", "3", "--last", "1", "--every", "5",
                        "--backend", "analytic"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("seed 3: ") and " after " in lines[0]
    assert len(lines) == 1 + 2                       # 10 control steps, every 5th
    assert all("brakes 0.00 0.00" in line and "roll" in line for line in lines[1:])
    with pytest.raises(SystemExit):
        module.main(["--seeds", "3", "--last", "0"])


def test_touchdown_heading_reads_the_tailwind_by_outcome(tmp_path, capsys):
    """training/diagnostics/touchdown_heading.py: in a steady 2 m/s wind every episode's mean
    wind is 2 m/s and its tailwind within +-2; the printed counts cover every episode; the
    summary's share and mean are those of its rows; bad --last and --min-wind are refused."""
    module = _diagnostic("touchdown_heading")
    out = tmp_path / "rows.json"
    assert module.main(["--policy", "straight", "--seed", "3", "--episodes", "3", "--backend",
                        "analytic", "--set", "wind=[2.0, 0.0, 0.0]", "--min-wind", "0",
                        "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [r["seed"] for r in rows] == [3, 4, 5]
    assert all(r["wind"] == pytest.approx(2.0) and abs(r["tailwind"]) <= 2.0 + 1e-9
               for r in rows)
    lines = capsys.readouterr().out.splitlines()
    assert sum(int(line.split()[1]) for line in lines[1:]) == 3
    rows = [dict(outcome="safe_landing", wind=3.0, tailwind=-1.0),
            dict(outcome="safe_landing", wind=3.0, tailwind=2.0),
            dict(outcome="hazard_landing", wind=1.0, tailwind=2.0)]
    assert module.summary(rows, 2.0) == [("safe_landing", 2, 0.5, 0.5)]
    for bad in (["--last", "0"], ["--min-wind", "nan"]):
        with pytest.raises(SystemExit):
            module.main(["--seed", "3", *bad])


def test_decision_rate_holds_a_baselines_command(tmp_path, capsys):
    """training/diagnostics/decision_rate.py: ``HeldPolicy`` asks its agent at steps 0, N, 2N,
    ... and flies that command in between (a new episode restarts the count); ``main`` writes
    each hold's flight and pairs them; a policy that counts time and hold 0 are refused; the
    shipped policy gets its view's decision period (and its wind estimate's) instead."""
    module = _diagnostic("decision_rate")

    class Counter:
        name = "counter"

        def __init__(self):
            self.calls = 0

        def reset(self, env=None):
            pass

        def act(self, obs, env=None):
            self.calls += 1
            return np.array([self.calls / 10.0, 0.0])

    agent = Counter()
    held = module.HeldPolicy(agent, 3)
    held.reset()
    flown = [float(held.act(None)[0]) for _ in range(7)]
    assert flown == pytest.approx([0.1] * 3 + [0.2] * 3 + [0.3])
    held.reset()
    assert float(held.act(None)[0]) == pytest.approx(0.4) and agent.calls == 4
    with pytest.raises(ValueError, match="hold must be"):
        module.HeldPolicy(agent, 0)
    with pytest.raises(SystemExit):                 # a hold twice would be flown once
        module.main(["--policy", "straight", "--episodes", "1", "--holds", "2", "2"])
    assert "--holds must not repeat" in capsys.readouterr().err
    prefix = tmp_path / "straight_hold"
    assert module.main(["--policy", "straight", "--seed", "3", "--episodes", "2", "--holds",
                        "1", "2", "--backend", "analytic", "--json-prefix", str(prefix)]) == 0
    out = capsys.readouterr().out
    assert "hold 1 against 2: " in out
    one, two = (json.loads((tmp_path / f"straight_hold{h}.json").read_text()) for h in (1, 2))
    assert [r["seed"] for r in one["records"]] == [r["seed"] for r in two["records"]] == [3, 4]
    for bad in (["--policy", "circle-heuristic"], ["--holds", "0"]):
        with pytest.raises(SystemExit):
            module.main(["--episodes", "1", *bad])
    from alhat_mj.results import policy_task
    agent = module.with_period("shipped", 1, policy_task(None, {}), 0)
    assert agent.view.action_repeat == 1 and agent.view.wind.action_repeat == 1
    assert agent.name.endswith("(every 1)")


def test_wind_knowledge_flies_each_source_on_the_same_seeds(tmp_path, capsys):
    """training/diagnostics/wind_knowledge.py: one flight per wind source on the same seeds,
    each written as an evaluation JSON and compared with the first; the law's own episodes are
    ``vector-field``'s; an unknown source is refused."""
    module = _diagnostic("wind_knowledge")
    prefix = tmp_path / "wind_"
    assert module.main(["--condition", "windy", "--backend", "analytic", "--seed", "3",
                        "--episodes", "1", "--sources", "none", "law",
                        "--json-prefix", str(prefix)]) == 0
    out = capsys.readouterr().out
    assert "vector-field-wind (none): " in out and "1 shared episodes: " in out
    law = json.loads((tmp_path / "wind_law.json").read_text())
    assert law["policy"] == "vector-field"
    alone = evaluate(VectorFieldPolicy(), episodes=1, seed=3,
                     env_kwargs={"observation_backend": "analytic", "condition": "windy"})
    assert law["records"][0]["outcome"] == alone.records[0].outcome
    assert law["records"][0]["length"] == alone.records[0].length
    with pytest.raises(SystemExit):
        module.main(["--episodes", "1", "--sources", "gps"])
    with pytest.raises(ValueError, match="'gps' is not one of law's"):
        module.law_for("gps")
    # the touchdown heuristic's plan by the true wind, and the drift heuristic without a plan
    assert module.main(["--planner", "touchdown", "--condition", "windy", "--backend",
                        "analytic", "--seed", "3", "--episodes", "1", "--sources", "true",
                        "drift", "--json-prefix", str(prefix)]) == 0
    assert json.loads((tmp_path / "wind_drift.json").read_text())["policy"] == "drift-heuristic"
    assert "touchdown-heuristic (true): " in capsys.readouterr().out
    with pytest.raises(SystemExit):                 # the law has no "drift" source
        module.main(["--episodes", "1", "--sources", "drift"])
    with pytest.raises(SystemExit):                 # a source twice would be flown once
        module.main(["--episodes", "1", "--sources", "true", "true"])
    assert "--sources must not repeat" in capsys.readouterr().err
