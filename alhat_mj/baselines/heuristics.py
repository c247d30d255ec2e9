"""The frames-only heuristics: ``image-heuristic`` (memoryless avoidance and loiter) and
``circle-heuristic`` (the same, committing to a full-brake circle over ground it saw clear).

Conventions: ``alhat_mj.baselines.base``.
"""

from __future__ import annotations

import math

import numpy as np

from ..task.observation import focal_length, ground_points
from .base import differential_brakes, task_and_period

__all__ = ["ImageHeuristicPolicy", "CircleHeuristicPolicy", "height_ratio"]


def height_ratio(frame: np.ndarray, eta: float, min_pixels: int) -> float | None:
    """b = h / h_0 read from eq. 16's brightest hazard value G of ``frame``,
    b = (1 - G / 255) / eta clipped to [0, 1]; None when no hazard value is held by at least
    ``min_pixels`` pixels (average-pooled edge pixels would bias it) or eta is 0."""
    top = int(frame.max())
    if top > 1 and np.count_nonzero(frame == top) >= min_pixels and eta > 0:
        return min(1.0, max(0.0, 1.0 - top / 255.0) / eta)
    return None


class ImageHeuristicPolicy:
    """Steer away from the hazard seen in the latest frame; sees only ``obs``.

    Let H be the hazard mask of the latest frame (pixel > 1), (V, U) pixels, with normalised
    pixel-centre coordinates x in [-1, 1] (right) and y in [-1, 1] (ahead; row 0 is y ~ +1).
    The weight ``w(x, y) = (1 - |x|)^alpha`` times ``(1 + beta max(y, 0))`` favours the image's
    centre line and what lies ahead.  The left and right hazard masses are

        m_L = sum_{x < 0} w H / sum_{x < 0} w,    m_R = sum_{x > 0} w H / sum_{x > 0} w,

    and the turn command is ``u = clip(K (m_R - m_L), -1, 1)`` (> 0: left brake, turn left,
    away from a heavier right side), zeroed inside the deadband |m_R - m_L| < ``deadband``.

    Loiter: when the central disc of radius ``loiter_radius`` (a fraction of the half image,
    i.e. ``loiter_radius h tan(fovy/2)`` [m] on the ground at height h) holds hazard fraction at
    most ``loiter_clear``, the canopy circles on a constant one-sided ``loiter_brake`` (full
    brake: ~31 deg/s, radius ~13 m) and so stays over the clear ground until it lands; it
    breaks off as soon as the disc sees more hazard than that.  An all-clear frame loiters too.

    If the centre pixel is hazard and the two sides balance within the deadband (e.g. inside
    a wide hazard), it turns on ``search_brake`` the loiter way to look for its edge.

    Arguments (defaults tuned on 2 x 40-60 episodes of the analytic backend, Table 1 task):
        gain           K, brake per unit of side-mass difference [-]
        deadband       |m_R - m_L| below which no avoidance turn is commanded [-]
        centre_power   alpha, centre weighting exponent [-]
        ahead_weight   beta, extra weight of the half ahead [-]
        loiter_radius  radius of the clear-check disc, fraction of the half image [-]
        loiter_clear   hazard fraction of the disc allowed to (keep) loiter [-]
        loiter_brake   one-sided brake while loitering [-] (0: never loiter)
        search_brake   one-sided brake when centred on a hazard with balanced sides [-]
        loiter_side    +1 loiters turning left, -1 right
    """

    name = "image-heuristic"

    def __init__(self, seed: int = 0, *, gain: float = 8.0, deadband: float = 0.02,
                 centre_power: float = 1.0, ahead_weight: float = 1.0,
                 loiter_radius: float = 0.5, loiter_clear: float = 0.0,
                 loiter_brake: float = 1.0, search_brake: float = 0.5, loiter_side: int = 1):
        del seed
        self.gain = float(gain)
        self.deadband = float(deadband)
        self.centre_power = float(centre_power)
        self.ahead_weight = float(ahead_weight)
        self.loiter_radius = float(loiter_radius)
        self.loiter_clear = float(loiter_clear)
        self.loiter_brake = float(loiter_brake)
        self.search_brake = float(search_brake)
        self.loiter_side = 1 if loiter_side >= 0 else -1
        self._cache: dict = {}

    def reset(self, env, repeat: int | None = None) -> None:
        """Nothing of ``env`` is read (the policy is memoryless)."""

    def _weights(self, shape):
        if shape not in self._cache:
            rows, cols = shape
            y = 1.0 - (2.0 * np.arange(rows) + 1.0) / rows     # +1 ahead (row 0)
            x = (2.0 * np.arange(cols) + 1.0) / cols - 1.0     # +1 right
            yy, xx = np.meshgrid(y, x, indexing="ij")
            w = ((1.0 - np.abs(xx)) ** self.centre_power
                 * (1.0 + self.ahead_weight * np.maximum(yy, 0.0)))
            left = np.where(xx < 0.0, w, 0.0)
            right = np.where(xx > 0.0, w, 0.0)
            disc = np.hypot(xx, yy) <= self.loiter_radius
            self._cache[shape] = (left / left.sum(), right / right.sum(), disc)
        return self._cache[shape]

    def side_difference(self, hazard: np.ndarray) -> float:
        """m_R - m_L of the bool hazard mask ``hazard`` (class docstring)."""
        left, right, _ = self._weights(hazard.shape)
        return float(np.sum(right * hazard) - np.sum(left * hazard))

    def act(self, obs, env=None) -> np.ndarray:
        frame = np.asarray(obs)[-1]
        hazard = frame > 1
        _, _, disc = self._weights(frame.shape)
        if self.loiter_brake > 0.0 and hazard[disc].mean() <= self.loiter_clear:
            return differential_brakes(self.loiter_side * self.loiter_brake)
        diff = self.side_difference(hazard)
        if abs(diff) < self.deadband:
            rows, cols = frame.shape
            if hazard[rows // 2, cols // 2]:
                return differential_brakes(self.loiter_side * self.search_brake)
            return np.zeros(2, dtype=np.float32)
        return differential_brakes(self.gain * diff)


class CircleHeuristicPolicy(ImageHeuristicPolicy):
    """The image heuristic, plus a commitment to a circle whose ground it has seen clear.

    A steady full one-sided brake flies a stationary circle (no wind): with the Table 1
    vehicle from trim, the circle's centre lies ``circle_ahead`` ahead of and ``circle_side``
    beside the point C where the brake is pulled (on the braked side), and C and the payload
    then stay within ``circle_reach`` of that centre (roll-in included) until touchdown; the
    defaults are those of the model, and ``tests/test_baselines_eval.py`` re-measures them.

    Every step, for each side (``loiter_side`` first), the policy checks the disc of radius
    r = ``circle_reach`` + ``margin`` around that centre in the latest frame: when all of it
    lies inside the frame and none of it is hazard, it pulls that brake fully and keeps it
    there for the rest of the episode (``committed``): the payload lands inside a disc seen
    clear.  Before it commits it is ``ImageHeuristicPolicy`` (avoidance, and its loiter rule
    once too low to fit a disc in the frame).

    Height from the frames alone.  A hazard pixel of eq. 16 has G = ceil(255 (1 - eta h/h_0)),
    so h/h_0 >= b = (1 - G/255) / eta, read from the brightest value of the latest frame (held
    by at least ``min_pixels`` pixels, so that average-pooled edge pixels do not bias it).  The
    first frame is taken at h = h_0, so after t seconds h_0 (1 - h/h_0) = S(t), the height lost,
    and S(t) >= ``min_sink`` t for one-sided brakes (``min_sink`` lies below the mean sink rate
    of every flight of the baselines from 0.5 s on; ``tests/test_baselines_eval.py`` checks
    the bound along episodes).  Hence

        h >= h_lo = max(h_0,min, min_sink t / (1 - b)) b,

    with h_0,min the lowest spawn height (Table 1: 100 m).  Between frames showing a hazard,
    h_lo is lowered by ``max_sink`` [m/s] per elapsed second.  Checking the disc as if C were
    at h_lo <= h checks a disc of the true ground that contains the needed one (its centre and
    radius both scale by h/h_lo >= 1, and |centre| <= r), so a commitment is safe whatever h_0
    was.  ``fovy``, ``eta``, the spawn heights and the decision period (control timestep times
    ``reset``'s ``repeat``, or else any ``ActionRepeat`` wrapper's) are read from the env at
    ``reset`` (without one, from the default ``TaskConfig``): camera and task constants, not
    state; elapsed time is counted in calls of ``act``.

    Arguments (besides ``ImageHeuristicPolicy``'s):
        circle_ahead, circle_side, circle_reach   the full-brake circle above [m]
        margin      extra radius of the checked disc [m] (r must be >= |centre|: >= 0.4 m)
        min_sink    lower bound on the mean sink rate since release [m/s] (see above)
        max_sink    upper bound on the sink rate [m/s] (above the full-brake glide's sink,
                    ``docs/validation.md``)
        min_pixels  pixels that must hold the brightest value to read the height from it
    """

    name = "circle-heuristic"

    def __init__(self, seed: int = 0, *, circle_ahead: float = 7.8, circle_side: float = 13.9,
                 circle_reach: float = 15.6, margin: float = 2.0, min_sink: float = 3.6,
                 max_sink: float = 5.0,
                 min_pixels: int = 4, **image_heuristic):
        super().__init__(seed, **image_heuristic)
        self.circle_ahead = float(circle_ahead)
        self.circle_side = float(circle_side)
        self.radius = float(circle_reach) + float(margin)
        if self.radius < math.hypot(self.circle_ahead, self.circle_side):
            raise ValueError(f"margin {margin!r} too small: circle_reach + margin must be at "
                             f"least the centre's distance "
                             f"{math.hypot(circle_ahead, circle_side):.2f} m")
        self.min_sink = float(min_sink)
        self.max_sink = float(max_sink)
        self.min_pixels = int(min_pixels)
        self.reset(None)

    def reset(self, env, repeat: int | None = None) -> None:
        """Read the camera and task constants of ``env`` (without one: the default
        ``TaskConfig``'s) and the decision period (``Policy.reset``); forget the commitment."""
        cfg, self.period = task_and_period(env, repeat)
        self.fovy, self.eta = float(cfg.fovy), float(cfg.eta)
        self.pitch = float(cfg.camera_pitch)
        self.h0_min = float(cfg.spawn_height[0])
        self.committed = 0
        self._h_lo = None
        self._calls = 0

    def height_lower_bound(self, frame: np.ndarray) -> float | None:
        """h_lo [m] from the latest frame (or the last one decayed by ``max_sink``); None if no
        frame has shown a hazard yet."""
        b = height_ratio(frame, self.eta, self.min_pixels)
        if b is not None:
            lost = self.min_sink * self._calls * self.period
            h0 = self.h0_min if b >= 1.0 else max(self.h0_min, lost / (1.0 - b))
            self._h_lo = h0 * b
        elif self._h_lo is not None:
            self._h_lo = max(0.0, self._h_lo - self.max_sink * self.period)
        return self._h_lo

    def _pixel_offsets(self, shape):
        """Per metre of height: (ahead, right) ground offsets of every pixel centre from C
        (eq. 16, ``observation.ground_points`` with C at 1 m heading +x, so right = -y), and
        the half extents (ahead, right) of the frame — of a tilted camera's, the largest
        rectangle centred below C inside its footprint (its near edge)."""
        key = ("offsets", shape, self.fovy, self.pitch)
        if key not in self._cache:
            rows, cols = shape
            points = ground_points(shape, self.fovy, (0.0, 0.0, 1.0), (1.0, 0.0), self.pitch)
            f = focal_length(rows, self.fovy)
            c, s = math.cos(math.radians(self.pitch)), math.sin(math.radians(self.pitch))
            t = rows / 2.0 / f                                 # tan(fovy / 2)
            half = ((t * c - s) / (c + t * s), cols / 2.0 / f / (c + t * s))
            self._cache[key] = ((points[..., 0], -points[..., 1]), half)
        return self._cache[key]

    def circle_clear(self, hazard: np.ndarray, side: int, h: float) -> bool:
        """Whether the disc a ``side`` (+1 left, -1 right) circle would sweep lies wholly in
        the frame and clear, with C taken at height ``h`` [m]."""
        (ahead, right), (half_ahead, half_right) = self._pixel_offsets(hazard.shape)
        ca, cr = self.circle_ahead, -side * self.circle_side
        r = self.radius
        if abs(cr) + r > h * half_right or abs(ca) + r > h * half_ahead:
            return False
        inside = (h * ahead - ca) ** 2 + (h * right - cr) ** 2 <= r * r
        return not hazard[inside].any()

    def act(self, obs, env=None) -> np.ndarray:
        frame = np.asarray(obs)[-1]
        h = self.height_lower_bound(frame)
        self._calls += 1
        if not self.committed and h is not None and h > 0:
            hazard = frame > 1
            for side in (self.loiter_side, -self.loiter_side):
                if self.circle_clear(hazard, side, h):
                    self.committed = side
                    break
        if self.committed:
            return differential_brakes(float(self.committed))  # full brake: the measured circle
        return super().act(obs, env)
