"""The agent camera tilted forward (``TaskConfig.camera_pitch``, ``task.geometry``): its ground
geometry, the two backends' agreement, the nadir view the frames-only estimates read, and the
task parameter's validation."""

import math
from pathlib import Path

import numpy as np
import pytest

from alhat_mj.task.config import TaskConfig
from alhat_mj.task.geometry import footprint_reach, ground_points, nadir_resampling
from alhat_mj.task.hazards import HazardField
from alhat_mj.task.observation import AnalyticCamera, MujocoCamera
from alhat_mj.task.scene import hazard_geom_range


def _ahead_right(points, position, heading):
    """(ahead, right) [m] of ground points (..., 2) from ``position`` with unit ``heading``."""
    d = points - np.asarray(position[:2])
    ax, ay = heading
    return d[..., 0] * ax + d[..., 1] * ay, d[..., 0] * ay - d[..., 1] * ax


def test_a_tilted_camera_looks_ahead_by_its_pitch():
    """Pixel rays of the camera tilted by tau meet the ground where the tilted pinhole says:
    the frame's far and near edge rows at tan(tau +- fovy/2) h, the centre row's rays through
    tan(tau) h ahead, every ray's elevation from the camera axis within the half angle of
    view; tau = 0 is eq. 16 itself."""
    size, fovy, h = (64, 48), 120.0, 37.0
    pos, heading = (12.0, -4.0, h), (math.cos(0.7), math.sin(0.7))
    for tau in (0.0, 15.0, 25.0):
        pts = ground_points(size, fovy, pos, heading, tau)
        ahead, right = _ahead_right(pts, pos, heading)
        t = math.radians(tau)
        # the ray angle from the vertical, along the heading, at each row
        angle = np.degrees(np.arctan2(ahead[:, 0], h))
        half = fovy / 2.0
        assert angle[0] < tau + half and angle[0] > tau + half - 3.0   # far edge row
        assert angle[-1] > tau - half and angle[-1] < tau - half + 3.0  # near edge row
        middle = 0.5 * (ahead[31, 24] + ahead[32, 24])
        assert middle == pytest.approx(h * math.tan(t), rel=0.02, abs=0.5)
        # across the frame: a row's points are a straight line across the heading
        np.testing.assert_allclose(ahead[10], ahead[10, 0], rtol=1e-9, atol=1e-9)
        assert right[10, -1] > 0 > right[10, 0]
    np.testing.assert_allclose(ground_points(size, fovy, pos, heading, 0.0),
                               ground_points(size, fovy, pos, heading))


def test_the_footprint_reach_bounds_every_ground_point():
    """``footprint_reach`` is the farthest pixel centre's distance per metre of height (within
    the half pixel to the frame's edge) for nadir and tilted cameras; tilted, it reaches
    tan(tau + fovy/2) ahead at least."""
    for size, fovy, tau in (((64, 64), 60.0, 0.0), ((64, 64), 120.0, 15.0),
                            ((48, 64), 90.0, 20.0)):
        pts = ground_points(size, fovy, (0.0, 0.0, 1.0), (1.0, 0.0), tau)
        far = float(np.hypot(pts[..., 0], pts[..., 1]).max())
        reach = footprint_reach(size, fovy, tau)
        assert far <= reach <= far * 1.15
        assert reach >= math.tan(math.radians(tau + fovy / 2.0)) * 0.999


def test_the_rendered_and_analytic_tilted_frames_agree(hazard_scene):
    """Tilted by 15 deg, MuJoCo's render and the analytic ray test agree on >= 98 % of the
    pixels of every random pose (>= 99.5 % on average), and the tilted frame is not the nadir
    one (the comparison can fail)."""
    config, model, data, hazards, rng = hazard_scene(21, TaskConfig(fovy=120.0, camera_pitch=15.0))
    cam = MujocoCamera(model, config.image_size, model.camera("agent").id,
                       hazard_geom_range(model, config), fovy_deg=config.fovy, pitch_deg=15.0)
    ana = AnalyticCamera(config.image_size, config.fovy, pitch_deg=15.0)
    nadir = AnalyticCamera(config.image_size, config.fovy)
    assert not ana.native                     # the compiled kernel draws the nadir camera only
    agreement, differs = [], 0
    for _ in range(60):
        th = rng.uniform(-math.pi, math.pi)
        pos = (*rng.uniform(-150, 150, size=2), rng.uniform(2.0, 150.0))
        heading = (math.cos(th), math.sin(th))
        want = ana.hazard_mask(hazards, pos, heading)
        agreement.append(np.mean(cam.hazard_mask(data, pos, heading) == want))
        differs += bool((want != nadir.hazard_mask(hazards, pos, heading)).any())
    cam.close()
    assert min(agreement) >= 0.98 and np.mean(agreement) > 0.995, agreement
    assert differs > 40


def test_the_analytic_tilted_mask_is_exact_membership():
    """The tilted analytic mask is ``HazardField.contains`` of every pixel's ground point."""
    rng = np.random.default_rng(4)
    cam = AnalyticCamera((32, 40), 100.0, pitch_deg=20.0)
    shown = 0
    for _ in range(80):
        field = HazardField.sample(rng, 75, 250.0, (10.0, 40.0))
        pos = (rng.uniform(-200, 200), rng.uniform(-200, 200), rng.uniform(0.5, 150.0))
        yaw = rng.uniform(-math.pi, math.pi)
        heading = (math.cos(yaw), math.sin(yaw))
        pts = ground_points((32, 40), 100.0, pos, heading, 20.0).reshape(-1, 2)
        want = field.contains(pts).reshape(32, 40)
        np.testing.assert_array_equal(cam.hazard_mask(field, pos, heading), want)
        shown += int(want.any())
    assert shown > 30


def test_the_nadir_view_of_a_tilted_frame_is_the_nadir_cameras_frame():
    """``nadir_resampling`` of a 15 deg tilted 120 deg frame is, to the nearest pixel, the frame
    of a 90 deg nadir camera at the same pose: >= 93 % of pixels on every pose and >= 96 % on
    average (near the axis a tilted pixel spans 1.6 nadir-view pixels, so hazard edges move
    by up to a pixel; measured 94.4 % and 97.5 %), while the tilted frame as it is agrees with
    that nadir frame far less (66.6 %; the comparison can fail)."""
    rng = np.random.default_rng(9)
    size = (64, 64)
    tilted = AnalyticCamera(size, 120.0, pitch_deg=15.0)
    nadir = AnalyticCamera(size, 90.0)
    rows, cols, fovy_n = nadir_resampling(size, 120.0, 15.0)
    assert fovy_n == 90.0 and rows.shape == cols.shape == size
    agreement, raw = [], []
    for _ in range(60):
        field = HazardField.sample(rng, 75, 250.0, (10.0, 40.0))
        pos = (rng.uniform(-150, 150), rng.uniform(-150, 150), rng.uniform(5.0, 150.0))
        yaw = rng.uniform(-math.pi, math.pi)
        heading = (math.cos(yaw), math.sin(yaw))
        frame = tilted.hazard_mask(field, pos, heading)
        want = nadir.hazard_mask(field, pos, heading)
        agreement.append(np.mean(frame[rows, cols] == want))
        raw.append(np.mean(frame == want))
    assert min(agreement) >= 0.93 and np.mean(agreement) >= 0.96, agreement
    assert np.mean(raw) < np.mean(agreement) - 0.05, (np.mean(raw), np.mean(agreement))
    with pytest.raises(ValueError, match="camera_pitch 30"):
        nadir_resampling(size, 60.0, 30.0)


def test_the_drift_estimate_reads_a_tilted_camera_through_its_nadir_view():
    """With ``camera_pitch``, ``DriftEstimate`` reads each frame's nadir view at fovy - 2 pitch
    (its hazard mask is that view's); at 0 it reads the frame as it is."""
    from alhat_mj.baselines.drift import DriftEstimate

    frame = np.ones((32, 32), np.uint8)
    frame[:6] = 200                                  # hazard along the far edge only
    estimate = DriftEstimate()
    estimate.reset(TaskConfig(fovy=120.0), 0.2)
    hazard, _ = estimate.update(frame)
    assert estimate.fovy == 120.0 and hazard[:6].all() and not hazard[6:].any()
    estimate.reset(TaskConfig(fovy=120.0, camera_pitch=15.0), 0.2)
    hazard, _ = estimate.update(frame)
    rows, cols, _ = nadir_resampling((32, 32), 120.0, 15.0)
    assert estimate.fovy == 90.0 and estimate.pitch == 15.0
    np.testing.assert_array_equal(hazard, frame[rows, cols] > 1)
    assert hazard.sum() < (frame > 1).sum()          # the far ground is beyond the nadir view


def test_camera_pitch_is_validated_with_its_name():
    for bad, why in ((-1.0, ">= 0"), (float("nan"), "camera_pitch"), (30.0, "fovy / 2"),
                     (31.0, "fovy / 2")):
        with pytest.raises(ValueError, match="camera_pitch") as err:
            TaskConfig(fovy=60.0, camera_pitch=bad)
        assert why in str(err.value)
    with pytest.raises(ValueError, match="90 - fovy / 2"):
        TaskConfig(fovy=150.0, camera_pitch=20.0)
    assert TaskConfig(fovy=120.0, camera_pitch=15.0).camera_pitch == 15.0


def test_a_tilted_camera_env_flies_and_the_seen_ground_diagnostics_refuse_it():
    """An env with a tilted camera steps on both backends; the baselines that keep a nadir
    camera's footprint or map refuse it by name."""
    from alhat_mj.baselines.vector_field import SeenMapVectorFieldPolicy
    from alhat_mj.task.envs import ParafoilALHATEnv

    for backend in ("analytic", "camera"):
        env = ParafoilALHATEnv(camera_pitch=15.0, fovy=120.0, observation_backend=backend)
        obs, _ = env.reset(seed=5)
        for _ in range(3):
            obs, *_ = env.step(np.array([0.2, 0.0], np.float32))
        assert obs.shape[0] == 4 and obs.dtype == np.uint8
        if backend == "analytic":
            policy = SeenMapVectorFieldPolicy()
            policy.reset(env)
            with pytest.raises(ValueError, match="camera_pitch must be 0"):
                policy.act(obs, env)
        env.close()
    from alhat_mj.baselines.drift import DriftEstimate
    from alhat_mj.baselines.seen_ground import GroundMap

    estimate = DriftEstimate()
    estimate.reset(TaskConfig(fovy=120.0, camera_pitch=15.0), 0.2)
    with pytest.raises(ValueError, match="GroundMap: camera_pitch must be 0"):
        GroundMap(estimate)
    estimate.reset(TaskConfig(fovy=120.0), 0.2)
    assert GroundMap(estimate).estimate is estimate


def test_a_policy_trained_with_a_tilted_camera_is_flown_with_it():
    """``camera_pitch`` is one of the camera fields a saved policy keeps: its training value is
    what it is flown with by default, and another is refused by name."""
    from alhat_mj.learning.policies import PolicyLoadError, _check_camera, trained_camera

    meta = {"env_kwargs": {"fovy": 120.0, "camera_pitch": 15.0}}
    assert trained_camera(meta)["camera_pitch"] == 15.0
    assert trained_camera({"env_kwargs": {"fovy": 120.0}})["camera_pitch"] == 0.0
    _check_camera(Path("p"), meta, {"fovy": 120.0, "camera_pitch": 15.0})
    with pytest.raises(PolicyLoadError, match="camera_pitch=15"):
        _check_camera(Path("p"), meta, {"fovy": 120.0})
