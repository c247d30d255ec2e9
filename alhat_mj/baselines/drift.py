"""The frames-only drift-aware heuristic: ``drift-heuristic`` estimates the wind from the motion
of the ground between its own frames and, in a wind, holds into it instead of circling.

Why: in calm air the image heuristic's loiter circle stays over ground the camera has seen
clear; in a wind the circle drifts downwind at the wind speed w and lands on ground no frame
showed.  Flying into the wind on full symmetric brakes the canopy moves over the ground at
V_a - w upwind (V_a = 6.09 m/s, sink 3.18 m/s, ``alhat glide --brakes 1 1``): less than a
circle's drift once w > V_a / 2, and towards the frame's leading edge, the ground the camera
looks at.  Conventions: ``alhat_mj.baselines.base``.
"""

from __future__ import annotations

import math

import numpy as np

from ..checks import finite_parameter, integer_parameter
from ..task.geometry import focal_length, nadir_resampling
from .base import task_and_period
from .heuristics import ImageHeuristicPolicy, height_ratio

__all__ = ["heading_frame", "true_wind", "ImageMotion", "DriftEstimate", "DriftHeuristicPolicy"]


def heading_frame(vector, heading) -> np.ndarray:
    """A world-frame horizontal vector (x, y) [any unit] in the heading frame the estimate's
    wind is given in: (ahead, right), ``heading`` the unit horizontal heading (hx, hy) (e.g.
    ``Physics.heading()``)."""
    hx, hy = heading
    return np.array([vector[0] * hx + vector[1] * hy, vector[0] * hy - vector[1] * hx])


def true_wind(physics) -> np.ndarray:
    """The simulator's wind at the confluence point C now (``FlightModel.wind_at``: shear and
    turbulence included) in the heading frame (ahead, right) [m/s] — privileged: read by
    diagnostics and by asymmetric critics in training, never by a frames-only policy."""
    w = np.asarray(physics.flight.wind_at(physics.confluence_position()), float)[:2]
    return heading_frame(w, physics.heading())


class ImageMotion:
    """Displacement of the camera over the ground between two hazard masks of one V x U frame
    geometry, after undoing a known heading change.

    Image coordinates of pixel (i, j): x = j + 1/2 - U/2 to the right, y = V/2 - i - 1/2 ahead
    [px].  A heading change of ``angle`` [rad] (> 0: turned left, counter-clockwise seen from
    above) turns the earlier view by -angle about the centre; ``rotated`` resamples the earlier
    mask so (nearest pixel, quantised to ``step`` [rad]).  ``displacement`` then finds the
    translation d maximising the cross-correlation of the two zero-mean masks over their
    overlap (FFT on a 2V x 2U zero-padded grid, each lag divided by its overlap area, at least
    35 % of the frame; parabolic sub-pixel peak).  The ground moved by d in the image, so the
    camera moved by (ahead, right) = (d_rows, -d_cols) [px]: times h / f (f the focal length
    [px], h the height [m]) that is metres over the ground.  ``quality`` is the peak's
    correlation coefficient (1: the masks agree exactly)."""

    def __init__(self, shape: tuple[int, int], step: float = math.radians(1.0)):
        self.shape = (int(shape[0]), int(shape[1]))
        self.step = float(step)
        rows, cols = self.shape
        self.pad = (2 * rows, 2 * cols)
        window = np.zeros(self.pad)
        window[:rows, :cols] = 1.0
        spectrum = np.fft.rfft2(window)
        overlap = np.fft.irfft2(spectrum * np.conj(spectrum), s=self.pad)
        self._overlap = np.maximum(overlap, 0.35 * rows * cols)
        self._maps: dict[int, tuple] = {}

    def rotated(self, mask: np.ndarray, angle: float) -> tuple[np.ndarray, np.ndarray]:
        """(the mask seen after a heading change ``angle`` [rad], float; where it is known)."""
        key = int(round(angle / self.step))
        if key == 0:
            return mask.astype(float), np.ones(self.shape, bool)
        if key not in self._maps:
            rows, cols = self.shape
            i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
            x, y = j + 0.5 - cols / 2.0, rows / 2.0 - i - 0.5
            c, s = math.cos(key * self.step), math.sin(key * self.step)
            src_j = np.rint(c * x - s * y + cols / 2.0 - 0.5).astype(int)
            src_i = np.rint(rows / 2.0 - 0.5 - (s * x + c * y)).astype(int)
            valid = (src_i >= 0) & (src_i < rows) & (src_j >= 0) & (src_j < cols)
            self._maps[key] = (np.clip(src_i, 0, rows - 1), np.clip(src_j, 0, cols - 1), valid)
        src_i, src_j, valid = self._maps[key]
        return mask[src_i, src_j].astype(float), valid

    def displacement(self, earlier: np.ndarray, later: np.ndarray,
                     angle: float = 0.0) -> tuple[float, float, float]:
        """(ahead [px], right [px], quality) the camera moved from ``earlier`` to ``later``
        (masks of ``shape``, bool, or any real-valued images of it, e.g. frames), the heading
        having changed by ``angle`` [rad]."""
        if earlier.shape != self.shape or later.shape != self.shape:
            raise ValueError(f"masks of shape {earlier.shape} and {later.shape}, "
                             f"expected {self.shape}")
        rows, cols = self.shape
        a, valid = self.rotated(earlier, angle)
        a = np.where(valid, a - a[valid].mean(), 0.0)
        b = later.astype(float) - later.mean()
        spread = float(np.std(a[valid]) * np.std(b))
        if spread == 0.0:                  # a uniform mask shows no motion
            return 0.0, 0.0, 0.0
        padded_a = np.zeros(self.pad)
        padded_b = np.zeros(self.pad)
        padded_a[:rows, :cols] = a
        padded_b[:rows, :cols] = b
        corr = np.fft.irfft2(np.fft.rfft2(padded_b) * np.conj(np.fft.rfft2(padded_a)),
                             s=self.pad) / self._overlap
        di, dj = np.unravel_index(int(np.argmax(corr)), corr.shape)
        height, width = self.pad
        peak = corr[di, dj]

        def vertex(before, after):
            curvature = before - 2.0 * peak + after
            return 0.0 if curvature >= 0.0 else 0.5 * (before - after) / curvature

        fi = vertex(corr[(di - 1) % height, dj], corr[(di + 1) % height, dj])
        fj = vertex(corr[di, (dj - 1) % width], corr[di, (dj + 1) % width])
        shift_rows = (di + height // 2) % height - height // 2 + fi
        shift_cols = (dj + width // 2) % width - width // 2 + fj
        return float(shift_rows), float(-shift_cols), float(peak / spread)


class DriftEstimate:
    """Height and wind from a frames-only vehicle's own frames and commands: the estimate the
    ``drift-heuristic`` steers by, and that an agent with ``TrainConfig.wind_estimate`` sees
    (``learning.view``).  It reads nothing but the latest frame of each decision and the
    command flown after it.

    Height h [m] (eq. 16, as ``CircleHeuristicPolicy``): the brightest hazard value of the
    latest frame gives b = h / h_0; the height lost since release is the sum of the sink rates
    of the commands flown (the model below), so h_0 = lost / (1 - b), clipped to the spawn
    heights (their mean until 1 - b > 0.04), and h = b h_0.  Frames without a hazard carry h on
    with the modelled sink.

    Wind, in the heading frame (ahead, right) [m/s].  Every decision the estimate turns with the
    heading change the last command predicts (``turn_rate`` times the turn command u = left -
    right brake, times the decision period).  Above ``min_height``, the latest mask is compared
    with the one ``baseline`` seconds earlier (``ImageMotion``, the heading change taken as the
    commanded one plus k ``rotation_step``, k in -2..2, keeping the best-correlated); a match of
    quality >= ``min_quality`` gives the ground velocity v_g = displacement h / (f dt), and the
    wind sample is v_g minus the air velocity of the commands of the last second (mean u_m and
    mean symmetric brake s_m):

        v_air = (airspeed - sym_slowdown s_m - turn_slowdown |u_m|,  slip u_m),

    (``docs/validation.md`` glide table; ``slip``, the confluence point's velocity to the right
    per unit turn command, measured along full-brake turns).  Samples above ``max_wind`` are
    dropped, the others blended in with weight period / ``tau``, starting from zero wind.

    Three refinements, off by default (the drift heuristic's and the session-15 shipped
    policy's estimate is the plain one above): ``correlate_values`` matches the frames' values
    (the pooled frames' grey edges carry sub-pixel position) instead of their hazard masks;
    ``arc_air`` takes the air displacement over the baseline along the headings the commands
    predict, sum_j R(delta_j) v_air(u_j, s_j) period with delta_j the commanded heading change
    from decision j's midpoint to now, instead of the last second's mean command straight
    ahead (right for a turning vehicle, whose air velocity turns with it); ``running_start``
    blends the n-th sample with weight max(period / tau, 1 / n), a running mean until it
    reaches the time constant, instead of from zero.  Measured on recorded flights of the
    shipped policy (``training/diagnostics/estimate_variants.py``): with ``baseline`` 1.2 s and
    ``rotation_steps`` 4 these cut |estimate - true wind| from a median of 2.39 to 2.06 m/s in
    the windy condition and from 1.09 to 1.00 m/s in calm air (``STEADY``).

    A camera tilted forward (``TaskConfig.camera_pitch`` tau > 0) shows the ground in
    perspective, which the nadir geometry above does not describe: its frames are read through
    ``task.geometry.nadir_resampling``, the nadir view of angle fovy - 2 tau inside the tilted
    frame (``nadir``; ``fovy`` is then that view's angle), so that the image motion, the scale
    h / f and the rotation about the frame's centre hold as for a nadir camera.

    Use: ``reset(task_config, period)`` at an episode's start; at each decision ``update(frame)``
    (the latest frame, uint8 (V, U)) returns (the hazard mask, h), then ``record(action)`` the
    brakes flown until the next decision.  ``wind`` is None until the first accepted sample.

    Arguments (``DriftHeuristicPolicy``'s; defaults chosen with it):
        baseline        time between the two frames compared [s]
        tau             time constant of the wind estimate's blending [s]
        min_quality     correlation a match needs [-]
        rotation_step   spacing of the heading changes tried around the commanded one [deg]
        rotation_steps  how many of them each side (k in -n..n) [-]
        correlate_values, arc_air, running_start   the refinements above (bool)
        min_height      no wind samples below this height [m]
        max_wind        wind samples above this speed are dropped [m/s]
        airspeed, sym_slowdown, turn_slowdown, slip, turn_rate, sink, sym_sink, turn_sink
            the flight model above [m/s, m/s per unit brake, deg/s]; sink rate
            = sink - sym_sink s + turn_sink |u|^1.6 [m/s] (3.83, 3.17, 4.47 m/s at the
            straight, full symmetric and full one-sided glides)
    """

    #: pixels that must hold the brightest value to read the height from it (``height_ratio``)
    min_pixels = 4
    #: the arguments whose value must be > 0 (the others >= 0), with their defaults
    POSITIVE = dict(baseline=0.4, tau=3.0, airspeed=7.14, turn_rate=31.72, sink=3.83,
                    max_wind=8.0)
    NON_NEGATIVE = dict(min_quality=0.5, rotation_step=1.5, min_height=30.0,
                        sym_slowdown=1.05, turn_slowdown=0.15, slip=1.75, sym_sink=0.66,
                        turn_sink=0.64)
    #: the switches (bool) and the integer argument, with their defaults
    SWITCHES = dict(correlate_values=False, arc_air=False, running_start=False)
    COUNTS = dict(rotation_steps=2)
    #: the refined estimate (class docstring), as a ``TrainConfig.wind_estimate_params`` table
    STEADY = dict(baseline=1.2, rotation_steps=4, correlate_values=True, arc_air=True,
                  running_start=True)

    @classmethod
    def parameters(cls) -> dict:
        """Every argument with its default."""
        return {**cls.POSITIVE, **cls.NON_NEGATIVE, **cls.SWITCHES, **cls.COUNTS}

    def __init__(self, **params):
        unknown = sorted(set(params) - set(self.parameters()))
        if unknown:
            raise TypeError(f"DriftEstimate: unknown argument(s) {unknown}")
        for key, default in {**self.POSITIVE, **self.NON_NEGATIVE}.items():
            setattr(self, key,
                    finite_parameter(key, params.get(key, default), key in self.POSITIVE))
        for key, default in self.SWITCHES.items():
            value = params.get(key, default)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"{key} must be true or false, got {value!r}")
            setattr(self, key, bool(value))
        self.rotation_steps = integer_parameter(
            "rotation_steps", params.get("rotation_steps", self.COUNTS["rotation_steps"]))
        self.reset(None, 0.1)

    def reset(self, cfg, period: float) -> None:
        """Forget the episode; ``cfg``: the task's ``TaskConfig`` (None: the default one),
        ``period``: the decision period [s]."""
        if cfg is None:
            from ..task.config import TaskConfig
            cfg = TaskConfig()
        self.period = float(period)
        self.fovy, self.eta = float(cfg.fovy), float(cfg.eta)
        #: the camera's forward tilt [deg] (0: nadir); frames are read through ``nadir``
        self.pitch = float(cfg.camera_pitch)
        self._camera_fovy, self._resampling = self.fovy, None
        if self.pitch:
            self.fovy = self._camera_fovy - 2.0 * self.pitch
        self.spawn_heights = tuple(float(v) for v in cfg.spawn_height)
        self.lag = max(1, int(round(self.baseline / self.period)))
        self.memory = max(self.lag, int(round(1.0 / self.period)))
        self._motion: ImageMotion | None = None
        self._frames: list[np.ndarray] = []     # the latest lag + 1 decisions' frames
        self._samples = 0
        self._turns: list[float] = []
        self._symmetric: list[float] = []
        self._lost = 0.0
        self._hazard_seen = False
        self.height: float | None = None
        self.wind: np.ndarray | None = None

    @property
    def speed(self) -> float:
        """|wind| [m/s] (0 before the first sample)."""
        return 0.0 if self.wind is None else math.hypot(*self.wind)

    def sink_rate(self, action: np.ndarray) -> float:
        """Modelled sink rate [m/s] of the brakes ``action`` (class docstring)."""
        u = abs(float(action[0]) - float(action[1]))
        return self.sink - self.sym_sink * float(min(action)) + self.turn_sink * u ** 1.6

    def nadir(self, frame: np.ndarray) -> np.ndarray:
        """``frame`` (V, U) as the estimate reads it: itself for a nadir camera, else its
        nadir view (class docstring)."""
        frame = np.asarray(frame)
        if not self.pitch:
            return frame
        if self._resampling is None or self._resampling[0].shape != frame.shape:
            self._resampling = nadir_resampling(frame.shape, self._camera_fovy, self.pitch)[:2]
        return frame[self._resampling]

    def update(self, frame: np.ndarray) -> tuple[np.ndarray, float]:
        """Take the decision's latest frame: (its hazard mask, the height estimate [m]; a
        tilted camera's mask is of its nadir view, ``nadir``)."""
        frame = self.nadir(frame)
        hazard = frame > 1
        self._hazard_seen = bool(hazard.any())
        h = self._update_height(frame)
        self._turn_estimate()
        self._sample_wind(frame, hazard, h)
        return hazard, h

    def record(self, action) -> None:
        """The brakes (left, right) flown from this decision to the next."""
        self._turns.append(float(action[0] - action[1]))
        self._symmetric.append(float(min(action)))
        sunk = self.sink_rate(action) * self.period
        self._lost += sunk
        if not self._hazard_seen:           # no frame value to read it from: carry h on
            self.height = max(0.0, self.height - sunk)

    def _update_height(self, frame: np.ndarray) -> float:
        b = height_ratio(frame, self.eta, self.min_pixels)
        if b is not None:
            low, high = self.spawn_heights
            h0 = (0.5 * (low + high) if 1.0 - b < 0.04
                  else min(high, max(low, self._lost / (1.0 - b))))
            self.height = b * h0
        elif self.height is None:
            self.height = 0.5 * sum(self.spawn_heights)
        return self.height

    def _turn_estimate(self) -> None:
        if self.wind is None or not self._turns:
            return
        a = math.radians(self.turn_rate) * self._turns[-1] * self.period
        c, s = math.cos(a), math.sin(a)
        ahead, right = self.wind
        self.wind = np.array([c * ahead - s * right, s * ahead + c * right])

    def _sample_wind(self, frame: np.ndarray, hazard: np.ndarray, h: float) -> None:
        self._frames = [*self._frames[-self.lag:], frame.copy()]   # a caller may reuse it
        if len(self._frames) <= self.lag or h < self.min_height:
            return
        earlier = self._frames[0] > 1
        if not (0.01 <= earlier.mean() <= 0.99 and 0.01 <= hazard.mean() <= 0.99):
            return
        if self._motion is None or self._motion.shape != hazard.shape:
            self._motion = ImageMotion(hazard.shape)
        commanded = (math.radians(self.turn_rate) * self.period
                     * sum(self._turns[-self.lag:]))
        # ImageMotion correlates either as floats: the masks, or the frames' values
        before, now = ((self._frames[0], frame) if self.correlate_values
                       else (earlier, hazard))
        steps = range(-self.rotation_steps, self.rotation_steps + 1)
        best = max((self._motion.displacement(before, now,
                                              commanded + math.radians(self.rotation_step) * k)
                    for k in steps), key=lambda m: m[2])
        ahead, right, quality = best
        if quality < self.min_quality:
            return
        scale = h / (focal_length(hazard.shape[0], self.fovy) * self.lag * self.period)
        sample = np.array([ahead, right]) * scale - self._air_velocity()
        if math.hypot(*sample) > self.max_wind:
            return
        # blended in from zero, the first sample too: a single match can be metres per second
        # off (taking it whole made the policy hover in 80 of 100 calm tuning episodes)
        self._samples += 1
        weight = min(1.0, self.period / self.tau)
        if self.running_start:
            weight = max(weight, 1.0 / self._samples)
        previous = np.zeros(2) if self.wind is None else self.wind
        self.wind = (1 - weight) * previous + weight * sample

    def air(self, u: float, s: float) -> np.ndarray:
        """The modelled air velocity (ahead, right) [m/s] of turn command u and symmetric
        brake s, in the heading frame of the moment it is flown (class docstring)."""
        return np.array([self.airspeed - self.sym_slowdown * s - self.turn_slowdown * abs(u),
                         self.slip * u])

    def _air_velocity(self) -> np.ndarray:
        """The modelled mean air velocity over the baseline, in the heading frame now."""
        if not self.arc_air:
            return self.air(float(np.mean(self._turns[-self.memory:])),
                             float(np.mean(self._symmetric[-self.memory:])))
        rate = math.radians(self.turn_rate) * self.period
        turns, symmetric = self._turns[-self.lag:], self._symmetric[-self.lag:]
        total, after = np.zeros(2), 0.0
        for u, s in zip(reversed(turns), reversed(symmetric)):
            delta = rate * (after + 0.5 * u)     # heading change since this command's midpoint
            ahead, right = self.air(u, s)
            c, sn = math.cos(delta), math.sin(delta)
            total += (c * ahead - sn * right, sn * ahead + c * right)
            after += u
        return total / len(turns)


class DriftHeuristicPolicy(ImageHeuristicPolicy):
    """The image heuristic, holding into the wind instead of circling once it sees a wind.

    Sees only the latest frame of ``obs``, its own earlier frames and its own commands: its
    height and wind come from ``DriftEstimate`` (``estimate``; ``height``, ``wind``,
    ``period`` and ``lag`` are that estimate's).

    Steering.  While the estimated wind is below ``hover_wind`` (hysteresis of +-
    ``hover_band``), and always below ``min_height`` in whichever mode it was, it is
    ``ImageHeuristicPolicy`` (avoidance, loiter circle, search turn).  Otherwise it *hovers*:
    symmetric brake ``hover_brake`` with the turn

        u = clip(vane_gain e, -vane_max, vane_max) + gain (m_R - m_L)   (deadband as the image
            heuristic's),   e = atan2(w_right, -w_ahead) [rad] (> 0: the wind comes from the left)

    flown as the brakes (left, right) = (s + (1 - s) u, s (1 - u)) for u >= 0 and mirrored for
    u < 0, s = ``hover_brake`` (at s = 1: the right brake eased off turns it left).

    Arguments (defaults chosen on 100 windy and 100 calm episodes of the analytic backend,
    seeds 20000-20099; ``training/EXPERIMENTS.md``), besides ``ImageHeuristicPolicy``'s and
    ``DriftEstimate``'s (``baseline``, ``tau``, ``min_quality``, ``rotation_step``,
    ``min_height``, ``max_wind`` and the flight model's figures):
        hover_wind      estimated wind speed from which it hovers [m/s]
        hover_band      half-width of the hysteresis around ``hover_wind`` [m/s]
        hover_brake     symmetric brake while hovering [-]
        vane_gain       turn per radian of heading error from upwind [1/rad]
        vane_max        largest turn of that term [-]
    """

    name = "drift-heuristic"

    def __init__(self, seed: int = 0, *, hover_wind: float = 2.0, hover_band: float = 0.5,
                 hover_brake: float = 1.0, vane_gain: float = 1.0, vane_max: float = 0.6,
                 **others):
        estimate = {k: others.pop(k) for k in list(others) if k in DriftEstimate.parameters()}
        super().__init__(seed, **others)
        self.estimate = DriftEstimate(**estimate)
        steering = dict(hover_wind=hover_wind, hover_band=hover_band, hover_brake=hover_brake,
                        vane_gain=vane_gain, vane_max=vane_max)
        for key, value in steering.items():
            setattr(self, key, finite_parameter(key, value))
        if self.hover_brake > 1.0 or self.vane_max > 1.0:
            raise ValueError(f"hover_brake and vane_max must lie in [0, 1], got "
                             f"{self.hover_brake!r} and {self.vane_max!r}")
        self.reset(None)

    def __getattr__(self, name):
        # the estimate's figures and parameters read as the policy's (policy.wind, .min_height)
        if name != "estimate" and "estimate" in self.__dict__:
            return getattr(self.__dict__["estimate"], name)
        raise AttributeError(name)

    @property
    def wind(self):
        return self.estimate.wind

    @wind.setter
    def wind(self, value):
        self.estimate.wind = value

    def reset(self, env, repeat: int | None = None) -> None:
        """Read the camera and task constants of ``env`` (without one: the default
        ``TaskConfig``'s) and the decision period (``Policy.reset``); forget the episode."""
        cfg, period = task_and_period(env, repeat)
        self.estimate.reset(cfg, period)
        self.hovering = False

    def steering_wind(self) -> np.ndarray | None:
        """The wind (ahead, right) [m/s] it steers by: its estimate's (None before a sample)."""
        return self.estimate.wind

    def _update_mode(self) -> None:
        """Hover or not, by the steering wind's speed (class docstring's hysteresis), decided
        only above the estimate's ``min_height``."""
        wind = self.steering_wind()
        speed = 0.0 if wind is None else math.hypot(*wind)
        if float(self.estimate.height) >= self.estimate.min_height:
            if speed >= self.hover_wind + self.hover_band:
                self.hovering = True
            elif speed < self.hover_wind - self.hover_band:
                self.hovering = False

    def hover_brakes(self, u: float) -> np.ndarray:
        """The brakes (left, right) of turn command u in [-1, 1] on the hover brake s."""
        s = self.hover_brake
        return np.array([s - s * max(-u, 0.0) + (1.0 - s) * max(u, 0.0),
                         s - s * max(u, 0.0) + (1.0 - s) * max(-u, 0.0)], dtype=np.float32)

    def hover_action(self, hazard: np.ndarray) -> np.ndarray:
        """The hover's brakes: the vane into the wind plus the side difference."""
        ahead, right = self.steering_wind()
        u = float(np.clip(self.vane_gain * math.atan2(right, -ahead),
                          -self.vane_max, self.vane_max))
        diff = self.side_difference(hazard)
        if abs(diff) >= self.deadband:
            u += self.gain * diff
        return self.hover_brakes(float(np.clip(u, -1.0, 1.0)))

    def calm_action(self, obs, env=None) -> np.ndarray:
        """Not hovering: the image heuristic's brakes."""
        return ImageHeuristicPolicy.act(self, obs, env)

    def act(self, obs, env=None) -> np.ndarray:
        hazard, _ = self.estimate.update(np.asarray(obs)[-1])
        self._update_mode()
        action = self.hover_action(hazard) if self.hovering else self.calm_action(obs, env)
        self.estimate.record(action)
        return action
