"""The frames-only touchdown heuristic: ``touchdown-heuristic`` is the drift heuristic whose
hover, instead of pointing into the wind and sidestepping the side with more hazard, turns to
the heading whose predicted drifting touchdown point the latest frame shows clear.

Why (training/EXPERIMENTS.md, session 38): the vector-field law told where a turned glide
drifts to — with the frames-only wind estimate — lands 2.4-2.8 windy points more than without
it; the learnt policy, level with the wind-blind law, lacks that planning.  The map heuristic
plans so on a dead-reckoned map of earlier frames, which a student network does not read
(session 25).  Hovering into a wind w on full brakes the canopy lands (V_a - w) / v_s h ahead
(1.92 h in calm air, 0.97 h at 3 m/s), inside the 120 deg camera's 1.73 h: in a wind the
touchdown point of the hover and of headings near it lies in the *latest* frame, so this
planner needs nothing but that frame, the height and the wind estimate — what a frames-only
agent with wind planes sees.  Conventions: ``alhat_mj.baselines.base``.
"""

from __future__ import annotations

import math

import numpy as np

from ..checks import finite_parameter
from ..task.geometry import focal_length
from .base import unwrapped
from .drift import DriftHeuristicPolicy, true_wind

__all__ = ["TouchdownHeuristicPolicy"]


class TouchdownHeuristicPolicy(DriftHeuristicPolicy):
    """``DriftHeuristicPolicy`` with a planned hover (reads the same frames and commands).

    Below the hover wind, and below the estimate's ``min_height`` in whichever mode it was, it
    is the drift heuristic.  Hovering, with h the estimated height [m], (w_a, w_r) the wind
    estimate in the heading frame (ahead, right) [m/s] and s = ``hover_brake``:

    1. a heading change delta [rad] (> 0 left) lands at (ahead, right) =
       t (V (cos delta, -sin delta) + (w_a, w_r)) [m] from the vehicle, t = h / v_s, V and v_s
       the estimate's modelled air speed and sink rate on symmetric brake s
       (``DriftEstimate.air``, ``sink_rate``; docs/validation.md's glide table), the turn
       itself neglected;
    2. that point is *clear* when every pixel of the latest frame (its nadir view, pixel size
       h / f [m], f the focal length [px]) within ``margin`` [m] of it is in the frame and
       shows no hazard;
    3. candidates are the upwind heading e = atan2(w_r, -w_a) plus k ``turn_step`` [deg],
       |k| = 0, 1, ... up to 180 deg, the smaller |k| first (the left one first at a tie); the
       first clear one is the target; none clear: the drift heuristic's hover (vane into the
       wind and side difference);
    4. turn command u = clip(``heading_gain`` delta, -1, 1), flown on the hover brake as the
       drift heuristic flies its turns; no planning below ``low`` [m] (the drift heuristic's
       hover there).

    Arguments (``DriftHeuristicPolicy``'s, and; defaults chosen on 200 windy tuning episodes,
    analytic backend, 120 deg camera, visible edge, seeds 77900-78099, training/EXPERIMENTS.md
    session 39): ``margin`` [m], ``margin_rate`` [m/s] (the margin grows by it per second of
    t), ``widest`` (the candidate with the most clearance instead of the first clear one),
    ``turn_step`` [deg], ``heading_gain`` [1/rad], ``low`` [m].  ``wind``: "estimate" (the
    baseline: frames only) or "true" — a diagnostic, not a contender: it steers (hover or not,
    plan, vane) by the simulator's wind at the canopy now instead, its estimate running
    alongside untouched (``training/diagnostics/wind_knowledge.py``).
    """

    name = "touchdown-heuristic"

    WIND_SOURCES = ("estimate", "true")

    def __init__(self, seed: int = 0, *, margin: float = 10.0, turn_step: float = 10.0,
                 heading_gain: float = 1.0, low: float = 8.0, widest: bool = True,
                 margin_rate: float = 0.0, wind: str = "estimate", **others):
        if wind not in self.WIND_SOURCES:
            raise ValueError(f"touchdown-heuristic: wind must be one of {self.WIND_SOURCES}, "
                             f"got {wind!r}")
        self.wind_source = wind
        self._env = None
        self.margin_rate = finite_parameter("margin_rate", margin_rate)
        if not isinstance(widest, (bool, np.bool_)):
            raise ValueError(f"widest must be true or false, got {widest!r}")
        self.widest = bool(widest)
        self.margin = finite_parameter("margin", margin)
        self.turn_step = finite_parameter("turn_step", turn_step, positive=True)
        self.heading_gain = finite_parameter("heading_gain", heading_gain)
        self.low = finite_parameter("low", low)
        steps = np.arange(1, int(180.0 // self.turn_step) + 1) * math.radians(self.turn_step)
        self._offsets = np.concatenate([[0.0], np.stack([steps, -steps], 1).ravel()])
        super().__init__(seed, **others)
        self.last_target: float | None = None

    def fall_time(self, h: float) -> float:
        """t = h / v_s [s]: the time to the ground from height ``h`` [m] on the hover brake."""
        return max(0.0, h) / self.estimate.sink_rate(np.full(2, self.hover_brake))

    def touchdowns(self, deltas: np.ndarray, h: float) -> np.ndarray:
        """Step 1: (M, 2) touchdown points (ahead, right) [m] of heading changes ``deltas``."""
        t = self.fall_time(h)
        speed = float(self.estimate.air(0.0, self.hover_brake)[0])
        ahead, right = self.steering_wind()
        return t * np.stack([speed * np.cos(deltas) + ahead, -speed * np.sin(deltas) + right], 1)

    def clearances(self, points: np.ndarray, hazard: np.ndarray, h: float) -> np.ndarray:
        """Step 2: each point's distance [m] to the nearest hazard pixel or frame edge of the
        latest frame (its nadir view, pixel size h / f [m]); 0 outside the frame."""
        rows, cols = hazard.shape
        scale = max(h, 1e-6) / focal_length(rows, self.estimate.fovy)     # [m / px]
        i = rows / 2.0 - 0.5 - points[:, 0] / scale
        j = cols / 2.0 - 0.5 + points[:, 1] / scale
        edge = np.minimum.reduce([i + 0.5, rows - 0.5 - i, j + 0.5, cols - 0.5 - j])
        pi, pj = np.nonzero(hazard)
        if pi.size:
            d2 = (pi[None] - i[:, None]) ** 2 + (pj[None] - j[:, None]) ** 2
            edge = np.minimum(edge, np.sqrt(d2.min(axis=1)) - 0.5)
        return np.maximum(edge, 0.0) * scale

    def target(self, hazard: np.ndarray, h: float) -> float | None:
        """Step 3: the heading change [rad] to the chosen clear candidate, or None."""
        ahead, right = self.steering_wind()
        deltas = math.atan2(right, -ahead) + self._offsets
        room = self.clearances(self.touchdowns(deltas, h), hazard, h)
        idx = np.flatnonzero(room >= self.margin + self.margin_rate * self.fall_time(h))
        if not idx.size:
            return None
        if self.widest:
            idx = idx[np.argmax(room[idx]):][:1]
        return float(deltas[idx[0]])

    def steering_wind(self) -> np.ndarray | None:
        if self.wind_source == "estimate":
            return self.estimate.wind
        if self._env is None:
            raise ValueError("touchdown-heuristic with wind 'true' needs the env (a diagnostic "
                             "that reads the simulator)")
        return true_wind(self._env.physics)

    def act(self, obs, env=None) -> np.ndarray:
        self._env = None if env is None else unwrapped(env)
        frame = np.asarray(obs)[-1]
        hazard, h = self.estimate.update(frame)
        self._update_mode()
        self.last_target = None
        if self.hovering and h > self.low:
            self.last_target = self.target(hazard, h)
        if self.last_target is not None:
            u = float(np.clip(self.heading_gain * math.atan2(math.sin(self.last_target),
                                                             math.cos(self.last_target)),
                              -1.0, 1.0))
            action = self.hover_brakes(u)
        elif self.hovering:
            action = self.hover_action(hazard)
        else:
            action = self.calm_action(obs, env)
        self.estimate.record(action)
        return action
