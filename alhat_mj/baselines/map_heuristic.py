"""The frames-only map heuristic: ``map-heuristic`` steers its straight-glide touchdown point
onto ground its own frames have shown clear, placed by its own dead reckoning
(``seen_ground.GroundMap``), the way the privileged ``vector-field-seen-ground`` diagnostic does
with the true pose.

Why: a straight glide lands 1.86 h ahead and the camera never shows that ground (the 120 deg
camera reaches 1.73 h ahead, the paper's 60 deg 0.58 h); a vehicle that knows where the ground
it saw lies can turn onto ground it saw clear instead.  Conventions: ``alhat_mj.baselines.base``.
"""

from __future__ import annotations

import math

import numpy as np

from ..checks import finite_parameter, integer_parameter
from ..task.observation import pool_frames
from .base import differential_brakes, task_and_period, wrap_angle
from .drift import DriftEstimate
from .seen_ground import GroundMap, map_vector

__all__ = ["MapHeuristicPolicy"]


class MapHeuristicPolicy:
    """Reads nothing but its frames and its own commands.

    It decides every ``decision_period`` [s] (holding its brakes in between) on the latest
    frame average-pooled to ``frame_size`` pixels a side — by default what the learnt agent
    has: a 32 x 32 frame every 0.2 s, whether it is called every control step with the
    env's 64 x 64 frames or once per decision with the agent's pooled ones (a training
    env's demonstrations).  Every decision it gives that frame to its ``DriftEstimate``
    (height from eq. 16's hazard values, wind from the ground's motion) and to its
    ``GroundMap`` (pose registered on the frame, then the frame written into the map; the
    map's frame: the release, x the heading then, y to its left [m]).  Then, with h the
    estimated height [m], psi the map heading [rad] and w the wind estimate turned into the
    map frame [m/s]:

    1. the straight-glide touchdown point after a heading change delta [rad] (> 0 left) is
       p(delta) = P + (h / v_s) (V_a (cos(psi + delta), sin(psi + delta)) + w), P the map
       position, V_a the estimate's ``airspeed`` and v_s its ``sink`` (the straight glide's,
       docs/validation.md);
    2. p is *clear* when every map cell within ``margin`` [m] of it has been seen clear (unseen
       ground counts as blocked, as in ``vector-field-seen-ground``; with the task's
       ``edge_visible`` the ground beyond the world edge is seen as hazard);
    3. delta = 0 while p(0) is clear; otherwise the smallest |delta| in steps of ``turn_step``
       [deg] up to 180 deg whose p is clear, staying on the side chosen first unless the other
       side is ``hysteresis`` [deg] closer; 0 when none is clear or below ``low`` [m] (where the
       footprint is a few metres wide and the dead reckoning least right);
    4. turn command u = clip(``heading_gain`` delta - ``rate_gain`` omega, -1, 1), omega the map
       heading's rate [rad/s], flown on one brake (``differential_brakes``).

    Arguments (defaults chosen on tuning episodes of the analytic backend, seeds 30720-30799;
    ``training/EXPERIMENTS.md``, session 25): ``margin``, ``turn_step``, ``hysteresis``,
    ``low``, ``heading_gain`` [1/rad], ``rate_gain`` [s/rad], ``decision_period``,
    ``frame_size``; the estimate's and the map's arguments stay their defaults.
    """

    name = "map-heuristic"

    def __init__(self, seed: int = 0, *, margin: float = 8.0, turn_step: float = 10.0,
                 hysteresis: float = 30.0, low: float = 8.0, heading_gain: float = 1.5,
                 rate_gain: float = 0.5, decision_period: float = 0.2, frame_size: int = 32):
        del seed
        self.frame_size = integer_parameter("frame_size", frame_size, 1)
        self.decision_period = finite_parameter("decision_period", decision_period, positive=True)
        self.margin = finite_parameter("margin", margin)
        self.turn_step = finite_parameter("turn_step", turn_step, positive=True)
        self.hysteresis = math.radians(finite_parameter("hysteresis", hysteresis))
        self.low = finite_parameter("low", low)
        self.heading_gain = finite_parameter("heading_gain", heading_gain)
        self.rate_gain = finite_parameter("rate_gain", rate_gain)
        turns = np.radians(np.arange(self.turn_step, 180.0 + 1e-9, self.turn_step))
        self._turns = np.concatenate([[0.0], turns, -turns])
        self.estimate = DriftEstimate()
        self.map = GroundMap(self.estimate)
        r = int(math.ceil(self.margin / self.map.cell))
        di, dj = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
        disc = (di ** 2 + dj ** 2) * self.map.cell ** 2 <= self.margin ** 2
        self._disc = (di[disc], dj[disc])
        self.reset(None)

    def reset(self, env, repeat: int | None = None) -> None:
        """Read the camera and task constants of ``env`` and the decision period
        (``Policy.reset``); forget the episode."""
        cfg, period = task_and_period(env, repeat)
        self.every = max(1, int(round(self.decision_period / period)))
        self.estimate.reset(cfg, period * self.every)
        self.map.reset()
        self._count = 0
        self._action = np.zeros(2, np.float32)
        self._side: float | None = None
        self._prev: float | None = None
        self.last_turn = 0.0

    def touchdowns(self, turns: np.ndarray) -> np.ndarray:
        """Step 1: map points (M, 2) [m] of the straight glides after each of ``turns``."""
        est, ground = self.estimate, self.map
        t = max(0.0, float(est.height or 0.0)) / est.sink
        psi = ground.heading
        ahead, right = (0.0, 0.0) if est.wind is None else est.wind
        wind = np.array(map_vector(ahead, right, psi))
        angles = psi + turns
        air = est.airspeed * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        return ground.position[None] + t * (air + wind)

    def clear(self, points: np.ndarray) -> np.ndarray:
        """Step 2: whether every cell within ``margin`` of each map point has been seen clear."""
        row, col, inside = self.map.cells(points[:, 0], points[:, 1])
        n = self.map.grid.shape[0]
        di, dj = self._disc
        rows = np.clip(row[:, None] + di[None], 0, n - 1)
        cols = np.clip(col[:, None] + dj[None], 0, n - 1)
        return inside & (self.map.grid[rows, cols] == GroundMap.CLEAR).all(axis=1)

    def turn(self) -> float:
        """Step 3: delta [rad]."""
        if float(self.estimate.height or 0.0) <= self.low:
            return 0.0
        ok = self.clear(self.touchdowns(self._turns))
        if ok[0]:
            self._side = None
            return 0.0
        n = (len(self._turns) - 1) // 2
        best = {}
        for side, part in ((1.0, ok[1:n + 1]), (-1.0, ok[n + 1:])):
            idx = np.flatnonzero(part)
            if idx.size:
                best[side] = float(self._turns[1 + idx[0]])
        if not best:
            return 0.0
        side = min(best, key=best.get)
        if self._side in best and best[self._side] <= best[side] + self.hysteresis:
            side = self._side
        self._side = side
        return side * best[side]

    def act(self, obs, env=None) -> np.ndarray:
        due = self._count % self.every == 0
        self._count += 1
        if not due:
            return self._action
        latest = np.asarray(obs)[-1:]
        pool = latest.shape[1] // self.frame_size
        if pool < 1 or latest.shape[1] % self.frame_size or latest.shape[2] % self.frame_size:
            raise ValueError(f"frame_size {self.frame_size} must divide the frames' size "
                             f"{latest.shape[1]} x {latest.shape[2]}")
        frame = pool_frames(latest, pool)[0]
        self.estimate.update(frame)
        self.map.take(frame)
        self.last_turn = self.turn()
        psi = self.map.heading
        omega = 0.0 if self._prev is None else wrap_angle(psi - self._prev) / self.estimate.period
        self._prev = psi
        action = differential_brakes(self.heading_gain * self.last_turn - self.rate_gain * omega)
        self.estimate.record(action)
        self.map.record(action)
        self._action = action
        return action
