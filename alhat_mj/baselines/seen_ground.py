"""The agent's map of the ground it has seen: ``GroundMap`` places every decision's latest
(pooled) frame on a grid by frames-only dead reckoning, registered on the frames themselves, and
shows the agent one more plane, that grid around its estimated position, heading up, reaching
twice as far as the camera.

Why (training/EXPERIMENTS.md, "Session 25"): the ground a straight glide lands on lies 1.86 h
ahead and the 120 deg camera sees 1.73 h ahead, so the touchdown point is never in the latest
frame; a frames-only vehicle must land on ground it saw earlier and know where that ground now
is.  The privileged ``vector-field-seen-ground`` diagnostic, which does this with the true pose,
lands 15-19 points above ``vector-field-seen``, which aims where no frame has shown.  The agent's
frame history holds the earlier views in the camera frames of their moments; this plane holds
them in the frame of now, with the displacement worked out.

Frames and units.  The map's frame is the episode's release: origin the position of the first
frame, x the heading then, y to its left, metres, heading psi [rad] counter-clockwise from x.
The pose is dead-reckoned from what a frames-only vehicle has, nothing the simulator knows: at
every decision the commanded heading change rate x (left - right brake) x period
(``DriftEstimate.turn_rate``, the convention of ``baselines.drift.ImageMotion``), and the
ground velocity = the modelled air velocity of the command (``DriftEstimate.air``, the glide
table of docs/validation.md) + the wind estimate (heading frame, ahead and right), flown along
the heading at the decision's midpoint.  Height: the estimate's (eq. 16's hazard values and the
modelled sink).  Frame pixel (i, j) of a V x U frame lies (ahead, right) = (V/2 - i - 1/2,
j + 1/2 - U/2) h / f [m] from the vehicle (f = ``focal_length(V, fovy)`` [px]; the camera is
taken as pointing straight down: attitude is not estimated).  Before a frame is written the
pose is registered on it (``GroundMap.register``): the map's prediction of the frame is matched
with the frame's hazard mask, which takes out most of the dead reckoning's drift wherever the
footprint shows hazard edges it saw before (measured: ``training/diagnostics/ground_map_truth.py``,
docs/task.md).

Cells are ``CLEAR`` or ``HAZARD`` as the latest frame that covered them showed them (a pooled
pixel holding any hazard, value > 1, is hazard; with the task's ``edge_visible`` the ground
beyond the world edge shows as hazard too) and ``UNSEEN`` until a frame covers them.  The plane
samples the grid at the V x U points (ahead, right) = ``reach`` x the pixel offsets above, so its
central half is the latest frame's footprint.
"""

from __future__ import annotations

import math

import numpy as np

from ..checks import finite_parameter, integer_parameter
from ..task.observation import focal_length
from .drift import ImageMotion

__all__ = ["GroundMap", "map_vector"]


def map_vector(ahead, right, heading: float):
    """(x, y) in the map's frame of a vector (ahead, right) in the heading frame of the map
    heading ``heading`` [rad, counter-clockwise from x] (any unit; scalars or arrays)."""
    c, s = math.cos(heading), math.sin(heading)
    return ahead * c + right * s, ahead * s - right * c


class GroundMap:
    """The map of seen ground: the plane of an agent with a wind estimate
    (``TrainConfig.ground_map``) and the map the ``map-heuristic`` steers on.

    ``estimate``: the ``baselines.drift.DriftEstimate`` of the agent's wind planes or of the
    heuristic (reset and updated by its owner; this map only reads it). ``cell``: grid spacing
    [m]; ``half_extent``: the grid covers [-E, E]^2 around the release [m] (ground beyond stays
    ``UNSEEN``); ``reach``: the plane's extent as a multiple of the camera's; ``registration``
    (on by default), ``rotation_steps``, ``rotation_step`` [deg], ``min_seen``, ``min_quality``,
    ``max_shift`` [px], ``gain``, ``velocity_gain``: the registration's (``register``; defaults
    chosen with ``training/diagnostics/ground_map_truth.py``, EXPERIMENTS session 25). Use:
    ``reset()`` at an episode's start (after the estimate's), ``plane(frame)`` (or
    ``take(frame)`` without the plane) at each decision once the estimate has taken the frame,
    ``record(action)`` with the command flown (after the estimate's)."""

    PLANES = 1
    #: plane values
    UNSEEN, CLEAR, HAZARD = 0, 64, 255

    #: the arguments, with their defaults: those that must be > 0, those that must be >= 0
    POSITIVE = dict(cell=2.0, half_extent=1000.0, reach=2.0, max_shift=3.0)
    NON_NEGATIVE = dict(min_seen=0.5, min_quality=0.5, rotation_step=1.5, gain=1.0,
                        velocity_gain=0.0)

    def __init__(self, estimate, registration: bool = True, rotation_steps: int = 2,
                 **params):
        unknown = sorted(set(params) - {*self.POSITIVE, *self.NON_NEGATIVE})
        if unknown:
            raise TypeError(f"GroundMap: unknown argument(s) {unknown}")
        for key, default in {**self.POSITIVE, **self.NON_NEGATIVE}.items():
            setattr(self, key, finite_parameter(f"GroundMap {key}", params.get(key, default),
                                                key in self.POSITIVE))
        self.rotation_steps = integer_parameter("GroundMap rotation_steps", rotation_steps)
        self.estimate = estimate
        self.registration = bool(registration)
        self._motion: ImageMotion | None = None
        n = int(math.ceil(2.0 * self.half_extent / self.cell))
        self.grid = np.zeros((n, n), np.uint8)       # [row: y, column: x], UNSEEN
        self.reset()

    def reset(self) -> None:
        """Forget the episode: nothing seen, at the origin, heading 0.  The map places frames
        by eq. 16's nadir geometry: a tilted camera's estimate is refused."""
        if getattr(self.estimate, "pitch", 0.0):
            raise ValueError(f"GroundMap: camera_pitch must be 0 (the map assumes a nadir "
                             f"camera), got {self.estimate.pitch!r}")
        self.grid.fill(self.UNSEEN)
        self.position = np.zeros(2)
        self.heading = 0.0
        self.bias = np.zeros(2)          # velocity correction of the registration [m/s]

    def _pixel_scale(self, shape) -> float:
        """Metres over the ground per pixel of a frame of ``shape`` at the estimated height."""
        h = max(1.0, float(self.estimate.height or 0.0))
        return h / focal_length(shape[0], self.estimate.fovy)

    def _to_map(self, ahead, right):
        """(x, y) [m] of points (ahead, right) [m] from the vehicle, in the map's frame."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        return (self.position[0] + ahead * c + right * s,
                self.position[1] + ahead * s - right * c)

    def cells(self, x, y):
        """(row, column, inside the grid) of map points (x, y) [m]."""
        col = np.floor((x + self.half_extent) / self.cell).astype(int)
        row = np.floor((y + self.half_extent) / self.cell).astype(int)
        n = self.grid.shape[0]
        inside = (row >= 0) & (row < n) & (col >= 0) & (col < n)
        return np.clip(row, 0, n - 1), np.clip(col, 0, n - 1), inside

    def write(self, frame: np.ndarray) -> None:
        """Mark the cells the frame (uint8 (V, U)) covers, as it shows them (module docstring).
        Every cell whose centre falls in the footprint is set (inverse mapping, so no cell in
        it is skipped however high the vehicle is)."""
        rows, cols = frame.shape
        scale = self._pixel_scale(frame.shape)
        reach = 0.5 * math.hypot(rows, cols) * scale            # the footprint's radius [m]
        n = self.grid.shape[0]
        lo = np.floor((self.position + self.half_extent - reach) / self.cell).astype(int)
        hi = np.ceil((self.position + self.half_extent + reach) / self.cell).astype(int)
        (c0, r0), (c1, r1) = np.clip(lo, 0, n), np.clip(hi, 0, n)
        if c1 <= c0 or r1 <= r0:
            return
        x = (np.arange(c0, c1) + 0.5) * self.cell - self.half_extent - self.position[0]
        y = (np.arange(r0, r1) + 0.5) * self.cell - self.half_extent - self.position[1]
        dx, dy = x[None, :], y[:, None]                         # [row: y, column: x]
        c, s = math.cos(self.heading), math.sin(self.heading)
        ahead, right = dx * c + dy * s, dx * s - dy * c
        i = np.floor(rows / 2.0 - ahead / scale).astype(int)
        j = np.floor(right / scale + cols / 2.0).astype(int)
        seen = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
        hazard = frame.ravel()[i[seen] * cols + j[seen]] > 1
        block = self.grid[r0:r1, c0:c1]
        block[seen] = np.where(hazard, self.HAZARD, self.CLEAR)

    def view(self, shape, reach: float | None = None) -> np.ndarray:
        """The plane: the grid at ``reach`` (default: the map's) x the pixel offsets of a frame
        of ``shape``, uint8 (V, U) (module docstring)."""
        rows, cols = shape
        step = (self.reach if reach is None else reach) * self._pixel_scale(shape)
        ahead = (rows / 2.0 - np.arange(rows) - 0.5)[:, None] * step
        right = (np.arange(cols) + 0.5 - cols / 2.0)[None, :] * step
        x, y = self._to_map(ahead, right)
        row, col, inside = self.cells(x, y)
        return np.where(inside, self.grid[row, col], self.UNSEEN).astype(np.uint8)

    def register(self, frame: np.ndarray) -> None:
        """Correct the pose by the frame: the map's prediction of it (``view`` at reach 1) is
        matched with the frame's hazard mask (``ImageMotion``: the translation, and a heading
        change of k ``rotation_step``, k in -n..n, of the best correlation); a match of quality
        >= ``min_quality`` and at most ``max_shift`` pixels moves the pose by ``gain`` x the
        camera displacement it finds, and the dead reckoning's velocity by ``velocity_gain`` x
        that correction per decision period.  Needs a prediction ``min_seen`` seen and
        both masks showing hazard and clear ground."""
        predicted = self.view(frame.shape, 1.0)
        seen = predicted != self.UNSEEN
        hazard = frame > 1
        if seen.mean() < self.min_seen or not (0.01 <= hazard.mean() <= 0.99):
            return
        was = predicted == self.HAZARD
        share = was[seen].mean()
        if not 0.01 <= share <= 0.99:
            return
        if self._motion is None or self._motion.shape != frame.shape:
            self._motion = ImageMotion(frame.shape)
        earlier = np.where(seen, was, share)                # unseen: no contrast
        step = math.radians(self.rotation_step)
        ahead, right, quality, k = max(
            ((*self._motion.displacement(earlier, hazard, k * step), k)
             for k in range(-self.rotation_steps, self.rotation_steps + 1)),
            key=lambda m: m[2])
        if quality < self.min_quality or math.hypot(ahead, right) > self.max_shift:
            return
        self.heading += self.gain * k * step
        scale = self._pixel_scale(frame.shape)
        shift = self.gain * scale * np.array(map_vector(ahead, right, self.heading))
        self.position = self.position + shift
        self.bias = self.bias + self.velocity_gain * shift / self.estimate.period

    def take(self, frame: np.ndarray) -> None:
        """The decision's latest frame (uint8 (V, U)): register the pose on it (with
        ``registration``), then write it."""
        frame = np.asarray(frame)
        if self.registration:
            self.register(frame)
        self.write(frame)

    def plane(self, frame: np.ndarray) -> np.ndarray:
        """(1, V, U) uint8: the map after taking the decision's latest frame ``frame``."""
        frame = np.asarray(frame)
        self.take(frame)
        return self.view(frame.shape)[None]

    def record(self, action) -> None:
        """Fly the brakes (left, right) for one decision period: the dead reckoning of the
        module docstring."""
        est = self.estimate
        u = float(action[0]) - float(action[1])
        turn = math.radians(est.turn_rate) * u * est.period
        ground = est.air(u, float(min(action[0], action[1])))
        if est.wind is not None:
            ground = ground + est.wind
        ahead, right = ground * est.period          # along the heading at the period's midpoint
        self.position = (self.position + map_vector(ahead, right, self.heading + 0.5 * turn)
                         + self.bias * est.period)
        self.heading += turn
