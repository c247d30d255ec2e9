"""The landing task: suite-wide checks on every registered task, outcomes and penalties,
observation backends, seeding, bad input, and the Gymnasium / SB3 interfaces."""

import hashlib
import math
import subprocess
import sys

import numpy as np
import pytest

from alhat_mj import suite
from alhat_mj.physics.wind import WindField
from alhat_mj.task.config import TaskConfig
from alhat_mj.task.hazards import HazardField
from alhat_mj.task.observation import AnalyticCamera, MujocoCamera
from alhat_mj.task.reward import margin_penalty, tailwind_charge
from alhat_mj.task.scene import hazard_geom_range

SMALL = dict(image_size=(32, 32))


def run_episode_start(env, steps=25, seed_actions=0):
    rng = np.random.default_rng(seed_actions)
    ts = env.reset()
    obs = [ts.observation["frames"]]
    rewards = []
    for _ in range(steps):
        ts = env.step(rng.uniform(0, 1, size=2))
        obs.append(ts.observation["frames"])
        rewards.append(ts.reward)
        if ts.last():
            break
    return obs, rewards


@pytest.mark.parametrize("domain, task", suite.ALL_TASKS)
class TestEveryTask:
    def test_specs_match_and_finite(self, domain, task):
        env = suite.load(domain, task, task_kwargs=dict(random=1, **SMALL))
        spec = env.observation_spec()["frames"]
        ts = env.reset()
        spec.validate(ts.observation["frames"])
        env.action_spec().validate(np.array([0.2, 0.9]))
        for _ in range(10):
            ts = env.step(np.array([0.3, 0.6]))
            spec.validate(ts.observation["frames"])
            assert np.isfinite(ts.reward)
        assert ts.observation["frames"].dtype == np.uint8

    def test_deterministic_per_seed_and_resets_differ(self, domain, task):
        a = run_episode_start(suite.load(domain, task, task_kwargs=dict(random=5, **SMALL)))
        b = run_episode_start(suite.load(domain, task, task_kwargs=dict(random=5, **SMALL)))
        for x, y in zip(a[0], b[0]):
            np.testing.assert_array_equal(x, y)
        assert a[1] == b[1]
        env = suite.load(domain, task, task_kwargs=dict(random=5, **SMALL))
        first = env.reset().observation["frames"]
        hazards_first = env.task.hazards.centers.copy()
        second = env.reset().observation["frames"]
        assert not np.array_equal(hazards_first, env.task.hazards.centers)
        assert not np.array_equal(first, second)

    def test_observations_not_aliased(self, domain, task):
        env = suite.load(domain, task, task_kwargs=dict(random=2, **SMALL))
        ts = env.reset()
        first = ts.observation["frames"]
        keep = first.copy()
        for _ in range(30):
            ts = env.step(np.array([0.0, 1.0]))
        np.testing.assert_array_equal(first, keep)
        assert ts.observation["frames"] is not first
        assert not np.shares_memory(ts.observation["frames"], first)

    def test_reward_is_sum_of_info_terms(self, domain, task):
        env = suite.load(domain, task, task_kwargs=dict(random=3, **SMALL))
        env.reset()
        for _ in range(40):
            ts = env.step(np.array([0.5, 0.1]))
            info = env.task.info
            assert ts.reward == pytest.approx(info["shaping"] + info["penalty"])
            assert 0.0 <= info["r_bar"] <= 1.0


def test_full_episode_outcome_and_info():
    env = suite.load("parafoil", "alhat_analytic", task_kwargs=dict(random=11))
    env.reset()
    steps = 0
    while True:
        ts = env.step(np.zeros(2))
        steps += 1
        if ts.last():
            break
    info = env.task.info
    assert info["outcome"] in ("safe_landing", "hazard_landing")
    assert ts.discount == 0.0
    assert 200 < steps < 500                  # Table 1 starts: about 26-40 s of descent
    x, y = info["touchdown_position"]
    inside = env.task.hazards.contains(np.array([[x, y]]))[0]
    assert (info["outcome"] == "hazard_landing") == inside
    assert (info["touchdown_clearance"] < 0) == inside
    assert 0.2 < info["hazard_coverage"] < 0.7
    if inside:
        assert ts.reward == -1000.0
    else:
        assert ts.reward == pytest.approx(info["shaping"])


def _force_touchdown(env, inside: bool):
    """Put a hazard right under (or far from) the payload, 0.2 m above the ground."""
    env.reset()
    phys = env.physics
    task = env.task
    c = phys.confluence_position()
    if inside:
        centers = np.array([[c[0], c[1]]])
    else:
        centers = np.array([[c[0] + 200.0, c[1] + 200.0]])
    task.hazards = HazardField(centers, np.array([[30.0, 30.0]]), np.zeros(1))
    qpos = phys.data.qpos.copy()
    qpos[2] = 0.45                           # payload bottom 0.225 m above the ground
    phys.flight.set_state(qpos, phys.data.qvel.copy(), phys.data.act.copy())
    ts = env.step(np.zeros(2))
    return ts, task.info


def test_touchdown_in_hazard_gets_r_fail():
    env = suite.load("parafoil", "alhat_analytic", task_kwargs=dict(random=0, n_hazards=1))
    ts, info = _force_touchdown(env, inside=True)
    assert info["outcome"] == "hazard_landing"
    assert ts.reward == -1000.0 and ts.last() and ts.discount == 0.0
    assert info["touchdown_clearance"] < -20.0
    ts, info = _force_touchdown(env, inside=False)
    assert info["outcome"] == "safe_landing" and ts.reward == pytest.approx(info["shaping"])


@pytest.mark.parametrize("backend", ["analytic", "camera"])
def test_edge_visible_draws_the_ground_beyond_the_world_as_hazard(backend):
    """edge_visible: the pixels whose ground point lies beyond the world edge show eq. 16's
    hazard intensity (and count in eq. 18's measure, unless edge_in_reward is off: then the
    frames are the same and the measure is the plain world's); inside the world the frame is
    the paper's; off (the default) the frame is the paper's everywhere."""
    from alhat_mj.task.observation import frame_value, ground_points, outside_world
    frames, r_bar = {}, {}
    for edge, in_reward in ((False, True), (True, True), (True, False)):
        env = suite.load("parafoil", "alhat", task_kwargs=dict(
            random=4, n_hazards=0, edge_visible=edge, observation_backend=backend,
            spawn_half_extent=240.0, fovy=120.0, edge_in_reward=in_reward))
        ts = env.reset()
        env.step(np.zeros(2))
        ts = env.step(np.zeros(2))
        frames[edge, in_reward] = ts.observation["frames"][-1]
        r_bar[edge, in_reward] = env.task.info["r_bar"]
        phys, cfg = env.physics, env.task.config
        c, heading = phys.confluence_position(), phys.heading()
    assert np.array_equal(frames[True, True], frames[True, False])
    assert r_bar[True, False] == r_bar[False, True] < r_bar[True, True]
    plain, shown = frames[False, True], frames[True, True]
    outside = outside_world(cfg.image_size, cfg.fovy, c, heading, cfg.world_half_extent)
    pts = ground_points(cfg.image_size, cfg.fovy, c, heading)
    assert outside is not None and 0 < outside.sum() < outside.size
    assert np.array_equal(outside, np.abs(pts).max(axis=-1) > cfg.world_half_extent)
    assert (plain == 1).all()                                 # no hazards: free ground only
    value = frame_value(c[2] / env.task.initial_height, cfg.eta)
    assert (shown[outside] == value).all() and (shown[~outside] == 1).all()
    assert outside_world(cfg.image_size, cfg.fovy, (0.0, 0.0, 50.0), heading, 250.0) is None


def _touch_down(env):
    """Put the payload 0.45 m over the ground, take one step with the brakes up: (the time step,
    the task's info), a safe landing checked."""
    phys = env.physics
    qpos = phys.data.qpos.copy()
    qpos[2] = 0.45
    phys.flight.set_state(qpos, phys.data.qvel.copy(), phys.data.act.copy())
    ts = env.step(np.zeros(2))
    assert env.task.info["outcome"] == "safe_landing" and ts.last()
    return ts, env.task.info


def test_touchdown_margin_charges_close_safe_landings():
    """touchdown_margin d: a safe touchdown at clearance c < d gets r_fail (1 - c / d) on top
    of its step reward; d = 0 (the default) and c >= d get none; the outcome stays safe."""
    for margin, expect_penalty in ((0.0, False), (10.0, True), (4.0, False)):
        env = suite.load("parafoil", "alhat_analytic", task_kwargs=dict(
            random=0, n_hazards=1, touchdown_margin=margin))
        env.reset()
        phys, task = env.physics, env.task
        c = phys.confluence_position()
        task.hazards = HazardField(np.array([[c[0] + 36.0, c[1]]]), np.array([[30.0, 30.0]]),
                                   np.zeros(1))
        ts, info = _touch_down(env)
        clearance = info["touchdown_clearance"]
        assert 4.0 < clearance < 8.0
        penalty = -1000.0 * (1.0 - clearance / margin) if expect_penalty else 0.0
        assert info["penalty"] == pytest.approx(penalty)
        assert ts.reward == pytest.approx(info["shaping"] + penalty)
    assert margin_penalty(0.0, 10.0, -1000.0) == -1000.0
    assert margin_penalty(10.0, 10.0, -1000.0) == 0.0


def test_tailwind_penalty_charges_safe_landings_with_the_wind_behind():
    """tailwind_penalty p: a safe touchdown is charged p x max(0, w . h) for the mean wind w
    and the canopy's heading h; into the wind, or with p = 0 (the default), nothing; the outcome
    stays safe."""
    charged = {}
    for sign, penalty in ((1.0, 0.0), (1.0, 20.0), (-1.0, 20.0)):
        env = suite.load("parafoil", "alhat_analytic", task_kwargs=dict(
            random=0, n_hazards=0, tailwind_penalty=penalty))
        env.reset()
        phys, task = env.physics, env.task
        hx, hy = phys.heading()
        wind = WindField(steady=(3.0 * sign * hx, 3.0 * sign * hy, 0.0))
        task.wind = wind
        phys.flight.set_wind(wind)
        ts, info = _touch_down(env)
        h = phys.heading()
        tail = wind.mean_vector[0] * h[0] + wind.mean_vector[1] * h[1]
        assert abs(tail) > 2.9
        charged[sign, penalty] = info["penalty"]
        assert info["penalty"] == pytest.approx(-penalty * max(tail, 0.0))
        assert ts.reward == pytest.approx(info["shaping"] + info["penalty"])
    assert charged[1.0, 20.0] < -58.0 and charged[1.0, 0.0] == charged[-1.0, 20.0] == 0.0
    assert tailwind_charge((2.0, 0.0), (0.0, 1.0), 20.0) == 0.0           # across the wind
    assert tailwind_charge((2.0, 0.0), (1.0, 0.0), 20.0) == -40.0


def test_roll_past_threshold_gets_r_fail_over_10():
    env = suite.load("parafoil", "alhat_analytic", task_kwargs=dict(random=0, r_fail=-500.0))
    env.reset()
    phys = env.physics
    qpos = phys.data.qpos.copy()
    half = math.radians(70.0) / 2             # roll the canopy 70 deg about its x-axis
    q = np.zeros(4)
    import mujoco
    mujoco.mju_mulQuat(q, qpos[3:7].copy(), np.array([math.cos(half), math.sin(half), 0, 0]))
    qpos[3:7] = q
    phys.flight.set_state(qpos, phys.data.qvel.copy(), phys.data.act.copy())
    ts = env.step(np.zeros(2))
    assert env.task.info["outcome"] == "flipped"
    assert ts.reward == -50.0 and ts.last() and ts.discount == 0.0


@pytest.mark.parametrize("share, penalty", [(None, -100.0), (1.0, -1000.0)])
def test_leaving_the_world_is_terminal_with_flip_penalty(share, penalty):
    """eq. 22's r_fail / 10 by default; steering_penalty x r_fail where it is set."""
    extra = {} if share is None else {"steering_penalty": share}
    env = suite.load("parafoil", "alhat_analytic", task_kwargs=dict(random=0, **extra))
    env.reset()
    phys = env.physics
    qpos = phys.data.qpos.copy()
    qpos[0] = 250.5
    phys.flight.set_state(qpos, phys.data.qvel.copy(), phys.data.act.copy())
    ts = env.step(np.zeros(2))
    assert env.task.info["outcome"] == "out_of_bounds"
    assert ts.reward == penalty and ts.discount == 0.0


def test_time_limit_is_truncation():
    env = suite.load("parafoil", "alhat_analytic", task_kwargs=dict(random=0, time_limit=1.0))
    env.reset()
    for _ in range(10):
        ts = env.step(np.zeros(2))
    assert ts.last() and ts.discount == 1.0
    assert env.task.info["outcome"] == "time_limit"


def test_control_timestep_substeps():
    env = suite.load("parafoil", "alhat_analytic", task_kwargs=dict(random=0))
    env.reset()
    env.step(np.zeros(2))
    assert env.physics.data.time == pytest.approx(0.1)
    assert TaskConfig().n_substeps == 5


def test_actions_clipped_and_counted_non_finite_refused():
    env = suite.load("parafoil", "alhat_analytic", task_kwargs=dict(random=0))
    env.reset()
    env.step(np.array([-0.5, 3.0]))
    np.testing.assert_array_equal(env.physics.flight.brake_command, [0.0, 1.0])
    env.step(np.array([0.2, 0.3]))
    np.testing.assert_array_equal(env.physics.flight.brake_command, [0.2, 0.3])
    assert env.task.info["clipped_actions"] == 1
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.1, math.nan]))


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(n_hazards=-1), "n_hazards"),
        (dict(n_hazards=100_000), r"n_hazards must be an integer in \[0, 1000\], got 100000"),
        (dict(random="abc"), r"random must be None, a seed .* got 'abc'"),
        (dict(random=-3), "random must be"),
        (dict(world_half_extent=0.0), "world_half_extent"),
        (dict(world_half_extent=-5.0), "world_half_extent"),
        (dict(image_size=(8, 64)), "image_size"),
        (dict(image_size=(0, 0)), "image_size"),
        (dict(semi_axis_range=(30.0, 30.0)), "semi_axis_range"),
        (dict(semi_axis_range=(40.0, 10.0)), "semi_axis_range"),
        (dict(eta=1.5), "eta"),
        (dict(eta=-0.1), "eta"),
        (dict(observation_backend="lidar"), "observation_backend"),
        (dict(mask_shape="star"), "mask_shape"),
        (dict(control_timestep=0.05), "control_timestep"),
        (dict(frame_stack=0), "frame_stack"),
        (dict(fovy=0.0), "fovy"),
        (dict(wind=(1.0, math.nan, 0.0)), "wind"),
        (dict(spawn_half_extent=300.0), "spawn_half_extent"),
        (dict(r_fail=10.0), "r_fail"),
        (dict(touchdown_margin=-1.0), "touchdown_margin"),
        (dict(steering_penalty=0.0), "steering_penalty"),
        (dict(steering_penalty=math.nan), "steering_penalty"),
        (dict(touchdown_margin=math.inf), "touchdown_margin"),
        (dict(tailwind_penalty=-1.0), "tailwind_penalty"),
        (dict(tailwind_penalty=math.nan), "tailwind_penalty"),
        (dict(edge_visible=1), "edge_visible"),
        (dict(edge_in_reward="no"), "edge_in_reward"),
        (dict(initial_velocity="air"), "initial_velocity.*'trim-air'"),
        (dict(warp_speed=9), "warp_speed"),
    ],
)
def test_bad_task_parameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        suite.load("parafoil", "alhat", task_kwargs=kwargs)


def test_unknown_domain_and_task():
    with pytest.raises(ValueError, match="domain_name.*glider"):
        suite.load("glider", "alhat")
    with pytest.raises(ValueError, match="task_name.*swingup"):
        suite.load("parafoil", "swingup")


def _random_pose(rng):
    """((x, y, h) [m], unit heading) over the hazard field."""
    th = rng.uniform(-math.pi, math.pi)
    return (*rng.uniform(-150, 150, size=2), rng.uniform(0.5, 150)), (math.cos(th), math.sin(th))


def test_backends_agree_on_random_states(hazard_scene):
    """Camera (MuJoCo rendering) and analytic eq. 16 frames: >= 98% identical pixels."""
    config, model, data, hazards, rng = hazard_scene(8)
    cam = MujocoCamera(
        model,
        config.image_size,
        model.camera("agent").id,
        hazard_geom_range(model, config),
        fovy_deg=config.fovy,
    )
    ana = AnalyticCamera(config.image_size, config.fovy)
    agreement = []
    for _ in range(60):
        pos, heading = _random_pose(rng)
        agreement.append(
            np.mean(cam.hazard_mask(data, pos, heading) == ana.hazard_mask(hazards, pos, heading))
        )
    cam.close()
    assert min(agreement) >= 0.98
    assert np.mean(agreement) > 0.995


def test_the_agent_camera_draws_two_stacks_with_the_same_pixels(monkeypatch, hazard_scene):
    """The agent camera's context draws the ellipsoids with ``MujocoCamera.NUMSTACKS`` = 2
    stacks (cheaper) and leaves the model's own setting alone: on random poses its masks are
    those of a camera with the model's 4 stacks, pixel for pixel; with 1 stack (no equator)
    they are not, so the comparison can fail."""
    config, model, data, _, rng = hazard_scene(12)
    poses = [_random_pose(rng) for _ in range(40)]

    def masks(stacks):
        monkeypatch.setattr(MujocoCamera, "NUMSTACKS", stacks)
        cam = MujocoCamera(model, config.image_size, model.camera("agent").id,
                           hazard_geom_range(model, config), fovy_deg=config.fovy)
        assert model.vis.quality.numstacks == 4          # the model keeps its own setting
        out = np.array([cam.hazard_mask(data, pos, heading) for pos, heading in poses])
        cam.close()
        return out

    two, four = masks(2), masks(model.vis.quality.numstacks)
    assert two.any(axis=(1, 2)).sum() > 20                 # most frames show hazards
    np.testing.assert_array_equal(two, four)
    assert (masks(1) != four).any()


def test_the_rendered_camera_compiled_helpers_match_numpy(hazard_scene):
    """``MujocoCamera`` with the compiled culling and frame read (``native``) against the numpy
    path on random poses: the same geom groups drawn, the same mask, and ``frame_measure``
    writes ``frame_from_mask(hazard_mask(...))`` into its slot and returns its eq. 18
    measure."""
    from alhat_mj.task.observation import frame_from_mask
    from alhat_mj.task.reward import HazardMeasure, hazard_measure, mask

    config, model, data, _, rng = hazard_scene(13)
    weights = mask(config.image_size, config.mask_shape)
    cams = {n: MujocoCamera(model, config.image_size, model.camera("agent").id,
                            hazard_geom_range(model, config), fovy_deg=config.fovy, native=n)
            for n in (True, False)}
    measures = {n: HazardMeasure(weights, native=n) for n in (True, False)}
    out = np.zeros(config.image_size, np.uint8)
    drawn_any = 0
    for _ in range(40):
        pos, heading = _random_pose(rng)
        h_bar = rng.uniform(0.0, 1.0)
        drawn = {n: cam._build_scene(data, pos, heading) for n, cam in cams.items()}
        assert drawn[True] == drawn[False]
        np.testing.assert_array_equal(cams[True]._groups, cams[False]._groups)
        drawn_any += drawn[True] > 0
        want = frame_from_mask(cams[False].hazard_mask(data, pos, heading), h_bar, config.eta)
        for n, cam in cams.items():
            r_bar = cam.frame_measure(data, pos, heading, h_bar, config.eta, out,
                                      out.ctypes.data, measures[n])
            np.testing.assert_array_equal(out, want)
            assert r_bar == pytest.approx(hazard_measure(want, weights), rel=1e-12, abs=1e-15)
    for cam in cams.values():
        cam.close()
    assert drawn_any > 20


def test_camera_frames_in_flight_match_the_analytic_ones():
    """The rendered frames of a flying vehicle agree with eq. 16 at the same state: nothing of
    the vehicle is drawn (its sites sit at C, the camera position; drawn, they hid a wedge of
    up to 4.4% of the frame — measured 95.6% minimum agreement before they were switched off,
    99.8% after)."""
    import gymnasium as gym

    import alhat_mj  # noqa: F401

    env = gym.make("alhat_mj/ParafoilALHAT-v0", observation_backend="camera")
    base = env.unwrapped
    obs, _ = env.reset(seed=3)
    agreement = []
    for t in range(60):
        obs, *_ = env.step(
            np.array([0.6, 0.0], np.float32) if t % 20 < 10 else np.zeros(2, np.float32)
        )
        task = base.task
        ana = task._analytic.hazard_mask(
            task.hazards, base.physics.confluence_position(), base.physics.heading()
        )
        agreement.append(np.mean((obs[-1] > 1) == ana))
    env.close()
    assert min(agreement) >= 0.995, min(agreement)


SEED_SCRIPT = """
import hashlib, numpy as np
from alhat_mj import suite
env = suite.load("parafoil", "alhat", task_kwargs=dict(random=21, image_size=(32, 32)))
ts = env.reset(); h = hashlib.sha256(ts.observation["frames"].tobytes())
for _ in range(40):
    ts = env.step(np.array([0.1, 0.7]))
    h.update(ts.observation["frames"].tobytes())
    h.update(repr(ts.reward).encode())
print(h.hexdigest())
"""


def test_seed_bit_identical_across_processes():
    out = [
        subprocess.run(
            [sys.executable, "-c", SEED_SCRIPT], capture_output=True, text=True, check=True
        ).stdout.strip()
        for _ in range(2)
    ]
    env = suite.load("parafoil", "alhat", task_kwargs=dict(random=21, image_size=(32, 32)))
    ts = env.reset()
    h = hashlib.sha256(ts.observation["frames"].tobytes())
    for _ in range(40):
        ts = env.step(np.array([0.1, 0.7]))
        h.update(ts.observation["frames"].tobytes())
        h.update(repr(ts.reward).encode())
    assert out[0] == out[1] == h.hexdigest()


def test_the_lean_segmentation_read_is_mujocos_renderer():
    """The agent camera's mask equals the hazard pixels of ``mujoco.Renderer.render``'s
    segmentation of the same scene, frame after frame of a flight."""
    import mujoco

    env = suite.load("parafoil", "alhat", task_kwargs={"random": 3, "n_hazards": 120})
    env.reset()
    camera = env.task._camera
    reference = mujoco.Renderer(camera.model, *camera.size)
    reference.enable_segmentation_rendering()
    shown = 0
    for k in range(40):
        env.step([0.0, 0.6] if k < 20 else [0.4, 0.0])
        c, heading = env.physics.confluence_position(), env.physics.heading()
        got = camera.hazard_mask(env.physics.data.ptr, c, heading)
        # the same scene (hazards culled as the camera did), rendered by mujoco.Renderer
        m = camera.model
        saved = m.geom_group.copy()
        m.geom_group[:] = camera._groups
        reference.update_scene(env.physics.data.ptr, camera=camera.camera_id,
                               scene_option=camera.option)
        m.geom_group[:] = saved
        seg = reference.render()
        want = ((seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (seg[..., 0] >= camera.first)
                & (seg[..., 0] < camera.last))
        np.testing.assert_array_equal(got, want)
        shown += int(want.sum())
    assert shown > 0
    reference.close()
