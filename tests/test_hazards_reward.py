"""Hazard geometry (eq. 14) and reward functions (eqs. 18-21) against hand-computed values."""

import math

import numpy as np
import pytest

from alhat_mj.task.hazards import HazardField
from alhat_mj.task.observation import frame_from_mask
from alhat_mj.task.reward import HazardMeasure, gate, hazard_measure, logistic, mask


def one(cx=0.0, cy=0.0, a=20.0, b=10.0, th=0.0):
    return HazardField(np.array([[cx, cy]]), np.array([[a, b]]), np.array([th]))


def test_membership_exact():
    h = one(5.0, -3.0, 20.0, 10.0, math.pi / 2)      # major axis along world y
    pts = np.array([[5.0, 16.9], [5.0, 17.1], [14.9, -3.0], [15.1, -3.0], [5.0, -3.0]])
    assert h.contains(pts).tolist() == [True, False, True, False, True]


def test_clearance_signed():
    circle = one(0.0, 0.0, 10.0, 10.0)
    assert circle.clearance((13.0, 4.0)) == pytest.approx(math.hypot(13, 4) - 10.0, abs=1e-7)
    assert circle.clearance((3.0, 0.0)) == pytest.approx(-7.0, abs=1e-7)
    ell = one(0.0, 0.0, 20.0, 10.0, 0.3)
    # a point on the rotated minor axis, outside: distance = r - b exactly
    r = 14.0
    p = (-r * math.sin(0.3), r * math.cos(0.3))
    assert ell.clearance(p) == pytest.approx(4.0, abs=1e-7)
    # nearest of several hazards
    two = HazardField(
        np.array([[0.0, 0.0], [30.0, 0.0]]), np.array([[5.0, 5.0], [5.0, 5.0]]), np.zeros(2)
    )
    assert two.clearance((22.0, 0.0)) == pytest.approx(3.0, abs=1e-7)


def test_coverage_matches_poisson_estimate():
    """75 ellipses, a, b ~ U(10, 40) m on [-250, 250]^2: 1 - exp(-N pi E[ab] / A) = 0.445."""
    rng = np.random.default_rng(0)
    cov = [HazardField.sample(rng, 75, 250.0, (10.0, 40.0)).coverage(250.0) for _ in range(20)]
    expected = 1.0 - math.exp(-75 * math.pi * 25.0**2 / 500.0**2)
    assert np.mean(cov) == pytest.approx(expected, abs=0.03)


def test_the_compiled_coverage_is_the_raster_upside_down():
    """Where the kernel is compiled, ``coverage`` rasterises in C: the same cells as ``raster``
    (flipped: row 0 is the far edge), up to cell centres on an ellipse's edge."""
    from alhat_mj.physics import native

    if not native.available()[0]:
        pytest.skip(f"no compiled kernel here: {native.available()[1]}")
    rng = np.random.default_rng(4)
    for n, half, res in ((75, 250.0, 500), (30, 100.0, 137), (1, 50.0, 64)):
        field = HazardField.sample(rng, n, half, (10.0, 40.0))
        grid = np.zeros((res, res), dtype=bool)
        native.hazard_mask(grid, (0.0, 0.0, 1.0), (0.0, 1.0), 2 * half / res, 1e300,
                           field.kernel_table())
        raster = field.raster(half, res)
        assert np.count_nonzero(grid[::-1] != raster) <= 2
        assert field.coverage(half, res) == pytest.approx(raster.mean(), abs=2 / res ** 2)
    assert HazardField(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)).coverage(250.0) == 0.0


def test_frame_values_eq16():
    m = np.array([[True, False]])
    assert frame_from_mask(m, 1.0, 0.5).tolist() == [[128, 1]]  # ceil(255 * 0.5) = 128
    assert frame_from_mask(m, 0.0, 0.5).tolist() == [[255, 1]]
    assert frame_from_mask(m, 0.3, 0.5).tolist() == [[math.ceil(255 * 0.85), 1]]
    assert frame_from_mask(m, 0.3, 0.5).dtype == np.uint8


def test_mask_pyramid_and_forward():
    w = mask((4, 4), "pyramid")
    # pixel centres at +-0.25, +-0.75: centre 0.75, edge-middle 0.25
    assert w[1, 1] == pytest.approx(0.75) and w[0, 1] == pytest.approx(0.25)
    assert w[0, 0] == pytest.approx(0.25) and np.allclose(w, w[::-1, ::-1])
    f = mask((4, 4), "forward")
    assert f[0, 1] == pytest.approx(0.5) and f[3, 1] == pytest.approx(0.25)  # ahead doubled
    with pytest.raises(ValueError, match="mask_shape"):
        mask((4, 4), "diamond")


def test_gate_and_measure_by_hand():
    frame = np.array([[1, 200], [128, 1]], dtype=np.uint8)
    assert gate(frame).tolist() == [[0.0, 200.0], [128.0, 0.0]]
    w = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert hazard_measure(frame, w) == pytest.approx((200 * 2 + 128 * 3) / (255 * 10))
    assert hazard_measure(np.ones((3, 3), np.uint8), np.ones((3, 3))) == 0.0
    assert hazard_measure(np.full((3, 3), 255, np.uint8), np.ones((3, 3))) == pytest.approx(1.0)


@pytest.mark.parametrize("native", [True, False])
@pytest.mark.parametrize("kind", ["pyramid", "forward"])
def test_hazard_measure_of_the_env_equals_eq_18(kind, native):
    """The env's per-step ``HazardMeasure`` (the compiled sum, or numpy) against
    ``hazard_measure`` on random frames (camera-like values: free ground 1, hazard 2-255, a few
    0s; C-contiguous, strided, and float frames), and its shape check."""
    rng = np.random.default_rng(4)
    w = mask((48, 64), kind)
    measure = HazardMeasure(w, native=native)
    for _ in range(20):
        frame = rng.integers(0, 256, size=(48, 64)).astype(np.uint8)
        frame[rng.random((48, 64)) < 0.5] = 1
        want = hazard_measure(frame, w)
        assert want > 0.01
        assert measure(frame) == pytest.approx(want, rel=1e-12, abs=1e-15)
        strided = np.repeat(frame, 2, axis=1)[:, ::2]           # not C-contiguous: numpy
        assert measure(strided) == pytest.approx(want, rel=1e-12, abs=1e-15)
        assert measure(frame.astype(float)) == pytest.approx(want, rel=1e-12, abs=1e-15)
    assert measure(np.ones((48, 64), np.uint8)) == 0.0
    with pytest.raises(ValueError, match="shape"):
        measure(np.ones((64, 48), np.uint8))


def test_frame_stack_shifts_and_does_not_alias():
    from alhat_mj.task.observation import FrameStack, frame_from_mask
    stack = FrameStack(3)
    frames = [frame_from_mask(np.eye(4, dtype=bool) if k % 2 else np.zeros((4, 4), bool),
                              0.1 * k, 0.5) for k in range(5)]
    stack.reset(frames[0])
    first = stack.observation()
    assert first.shape == (3, 4, 4) and all((f == frames[0]).all() for f in first)
    for k in range(1, 5):
        stack.push(frames[k])
    np.testing.assert_array_equal(stack.observation(), np.stack(frames[2:]))
    np.testing.assert_array_equal(stack.latest, frames[4])
    assert (first == frames[0]).all()                  # an earlier observation is not changed
    assert frames[1][0, 0] == int(np.ceil(255 * (1 - 0.5 * 0.1))) and frames[1][0, 1] == 1


def test_logistic_by_hand():
    # Table 1: eps 0.15, L 10, k 7.5
    assert logistic(0.15, 0.15, 10, 7.5) == pytest.approx(0.0)
    assert logistic(0.0, 0.15, 10, 7.5) == pytest.approx(-10 * (1 / (1 + math.exp(1.125)) - 0.5))
    assert logistic(0.0, 0.15, 10, 7.5) == pytest.approx(2.5491, abs=1e-4)
    assert logistic(1.0, 0.15, 10, 7.5) == pytest.approx(-4.9830, abs=1e-4)


def test_frame_stack_advance_gives_the_newest_slot_to_write():
    """``advance`` shifts like ``push`` and hands out the newest slot, at ``latest_address``."""
    from alhat_mj.task.observation import FrameStack
    a, b = FrameStack(3), FrameStack(3)
    start = np.zeros((4, 5), np.uint8)
    a.reset(start)
    b.reset(start)
    for k in range(1, 5):
        frame = np.full((4, 5), k, np.uint8)
        a.push(frame)
        slot = b.advance()
        assert slot.flags.c_contiguous and slot.ctypes.data == b.latest_address
        slot[...] = frame
        np.testing.assert_array_equal(a.observation(), b.observation())
    assert b.observation()[:, 0, 0].tolist() == [2, 3, 4]


def test_the_analytic_camera_is_exact_membership_of_every_pixel():
    """``AnalyticCamera.hazard_mask`` (each hazard tested on its own pixel box, in C or numpy)
    gives exactly ``HazardField.contains`` on every pixel's ground point, over random fields and
    poses."""
    from alhat_mj.task.observation import AnalyticCamera, footprint_candidates, ground_points

    rng = np.random.default_rng(7)
    cameras = [AnalyticCamera((64, 64), 60.0, native=n) for n in (True, False)]
    hazardous = 0
    for _ in range(300):
        field = HazardField.sample(rng, 75, 250.0, (10.0, 40.0))
        pos = (rng.uniform(-200, 200), rng.uniform(-200, 200), rng.uniform(0.5, 150.0))
        yaw = rng.uniform(-math.pi, math.pi)
        heading = (math.cos(yaw), math.sin(yaw))
        pts = ground_points((64, 64), 60.0, pos, heading).reshape(-1, 2)
        keep = footprint_candidates(field, (64, 64), 60.0, pos)
        want = (field.subset(keep).contains(pts).reshape(64, 64) if keep.any()
                else np.zeros((64, 64), bool))
        for camera in cameras:      # the compiled kernel (where it builds) and numpy
            np.testing.assert_array_equal(camera.hazard_mask(field, pos, heading), want)
        hazardous += int(want.any())
    assert hazardous > 100                     # most frames show some hazard


def test_the_analytic_frame_is_eq16_of_the_mask_in_one_call():
    """``AnalyticCamera.frame`` (mask and intensities in one compiled call, or numpy) is
    ``frame_from_mask`` of ``hazard_mask`` exactly, at every height ratio and for an empty
    field; its output is a fresh array each call."""
    from alhat_mj.task.observation import AnalyticCamera, frame_from_mask

    rng = np.random.default_rng(5)
    cameras = [AnalyticCamera((48, 64), 60.0, native=n) for n in (True, False)]
    for k in range(120):
        field = HazardField.sample(rng, 0 if k == 0 else 75, 250.0, (10.0, 40.0))
        pos = (rng.uniform(-200, 200), rng.uniform(-200, 200), rng.uniform(0.5, 150.0))
        yaw = rng.uniform(-math.pi, math.pi)
        heading = (math.cos(yaw), math.sin(yaw))
        h_bar, eta = rng.uniform(-0.1, 1.1), rng.uniform(0.0, 1.0)
        for camera in cameras:
            want = frame_from_mask(camera.hazard_mask(field, pos, heading), h_bar, eta)
            got = camera.frame(field, pos, heading, h_bar, eta)
            assert got.dtype == np.uint8 and got.shape == (48, 64)
            np.testing.assert_array_equal(got, want)
    a = cameras[0].frame(field, pos, heading, 0.5, 0.5)
    assert a is not cameras[0].frame(field, pos, heading, 0.5, 0.5)


def test_frame_measure_writes_the_frame_and_returns_its_eq18_measure():
    """``AnalyticCamera.frame_measure`` (frame and eq. 18 sum in one compiled call, or numpy)
    writes exactly ``frame`` into the array it is given and returns ``hazard_measure`` of it,
    for random fields and poses and an empty field."""
    from alhat_mj.task.observation import AnalyticCamera

    rng = np.random.default_rng(11)
    w = mask((48, 64), "pyramid")
    seen = 0
    for native in (True, False):
        camera = AnalyticCamera((48, 64), 60.0, native=native)
        measure = HazardMeasure(w, native=native)
        out = np.zeros((48, 64), np.uint8)
        for k in range(60):
            field = HazardField.sample(rng, 0 if k == 0 else 75, 250.0, (10.0, 40.0))
            pos = (rng.uniform(-200, 200), rng.uniform(-200, 200), rng.uniform(0.5, 150.0))
            yaw = rng.uniform(-math.pi, math.pi)
            heading = (math.cos(yaw), math.sin(yaw))
            h_bar, eta = rng.uniform(0.0, 1.0), 0.5
            want = camera.frame(field, pos, heading, h_bar, eta)
            got = camera.frame_measure(field, pos, heading, h_bar, eta, out, out.ctypes.data,
                                       measure)
            np.testing.assert_array_equal(out, want)
            assert got == pytest.approx(hazard_measure(want, w), rel=1e-12, abs=1e-15)
            seen += got > 0
    assert seen > 40                               # most frames hold hazard pixels


@pytest.mark.parametrize("size, axes", [((32, 48), (0.3, 3.0)), ((17, 64), (50.0, 200.0)),
                                        ((64, 64), (1.0, 80.0))])
def test_the_compiled_row_runs_are_exact_membership_for_any_frame_and_hazard_size(size, axes):
    """The C kernel finds each row's run of hazard pixels from the ellipse's quadratic and
    settles its ends with the exact test: the same mask as ``HazardField.contains`` for
    non-square frames, hazards far below a pixel and far above the frame."""
    from alhat_mj.physics import native
    from alhat_mj.task.observation import AnalyticCamera, footprint_candidates, ground_points

    if not native.available()[0]:
        pytest.skip(f"no compiled kernel here: {native.available()[1]}")
    rng = np.random.default_rng(11)
    camera = AnalyticCamera(size, 60.0, native=True)
    for _ in range(200):
        field = HazardField.sample(rng, 120, 150.0, axes)
        pos = (rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(0.3, 150.0))
        yaw = rng.uniform(-math.pi, math.pi)
        heading = (math.cos(yaw), math.sin(yaw))
        pts = ground_points(size, 60.0, pos, heading).reshape(-1, 2)
        keep = footprint_candidates(field, size, 60.0, pos)
        want = (field.subset(keep).contains(pts).reshape(size) if keep.any()
                else np.zeros(size, bool))
        np.testing.assert_array_equal(camera.hazard_mask(field, pos, heading), want)
