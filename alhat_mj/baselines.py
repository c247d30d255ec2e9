"""Non-learned baseline policies of the landing task, behind one small policy protocol.

Protocol (``Policy``): a policy has a ``name``, ``reset(env, repeat=None)`` — called after every
``env.reset`` with the *unwrapped* ``ParafoilALHATEnv`` (``repeat``: see ``Policy.reset``) — and
``act(obs, env)``, which maps
the frame stack ``obs`` (uint8 (n_o, V, U), ``alhat_mj.envs``) to the brake commands
``np.float32 [left, right]`` in [0, 1].  Evaluation (``alhat_mj.evaluation``) and rendering
drive every policy through it.

Conventions (``alhat_mj.flight``, ``alhat_mj.observation``): world x, y horizontal [m], z up;
heading angles psi [rad] counter-clockwise from +x; a right brake above the left turns the
canopy right (clockwise seen from above, psi decreasing), a left brake left.  In a frame, row 0
is ahead of the canopy and column 0 its left; free ground is 1, hazard > 1.

Policies
--------
* ``StraightPolicy`` ("straight"): no brakes, a straight glide to wherever it lands.
* ``RandomPolicy`` ("random"): uniform random brakes, re-seeded per episode.
* ``VectorFieldPolicy`` ("vector-field"): after the rule-based law of Park & Bang (journal):
  hazards are repulsive sources acting on the desired heading; it reads the true hazard map
  and the vehicle state (a privileged, map-aware reference, not a vision policy).
* ``ImageHeuristicPolicy`` ("image-heuristic"): sees only the frames: turns away from the
  side of the latest frame holding more hazard and circles over clear ground (memoryless).
* ``CircleHeuristicPolicy`` ("circle-heuristic"): sees only the frames, remembers a little:
  flies the image heuristic until the latest frame shows, clear and whole, the disc that a
  full-brake circle started now would sweep, then circles there until touchdown.

``BASELINES`` maps each name to a factory ``f(seed=0)``; ``make_baseline(name, seed)`` builds
one.
"""

from __future__ import annotations

import math
import zlib
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from .observation import footprint_candidates, ground_footprint, ground_points
from .task import TaskConfig

__all__ = ["Policy", "StraightPolicy", "RandomPolicy", "VectorFieldPolicy",
           "SeenMapVectorFieldPolicy", "SeenGroundVectorFieldPolicy", "ImageHeuristicPolicy",
           "CircleHeuristicPolicy",
           "BASELINES", "make_baseline", "differential_brakes"]


@runtime_checkable
class Policy(Protocol):
    """What evaluation and rendering need of a policy."""

    name: str

    def reset(self, env, repeat: int | None = None) -> None:
        """Called after each ``env.reset``; ``env`` is the unwrapped ``ParafoilALHATEnv``.
        ``repeat``: the policy is asked once per decision of ``repeat`` control steps (an agent
        trained with action repeat drives a residual base so); None: every control step, or as
        often as the ``ActionRepeat`` wrappers around ``env`` say.  Only policies that count
        time (the circle heuristic) use it."""

    def act(self, obs: np.ndarray, env) -> np.ndarray:
        """Brake commands (left, right), float32 shape (2,), in [0, 1]."""


def _unwrapped(env):
    return getattr(env, "unwrapped", env)


def differential_brakes(turn: float) -> np.ndarray:
    """Brakes for a turn command ``turn`` in [-1, 1]: > 0 turns left (left brake = turn),
    < 0 turns right (right brake = -turn); the other brake stays at zero (no symmetric
    brake)."""
    u = float(np.clip(turn, -1.0, 1.0))
    return np.array([max(u, 0.0), max(-u, 0.0)], dtype=np.float32)


def _wrap(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class StraightPolicy:
    """Zero brakes throughout: the trim glide along the initial heading (towards the world
    centre), i.e. the "do nothing" reference."""

    name = "straight"

    def __init__(self, seed: int = 0):
        del seed

    def reset(self, env, repeat: int | None = None) -> None:
        pass

    def act(self, obs, env) -> np.ndarray:
        return np.zeros(2, dtype=np.float32)


class RandomPolicy:
    """Brakes ~ U(0, 1)^2 every step.

    The generator is re-seeded in ``reset`` from ``seed`` and a CRC-32 of the episode's hazard
    centres (which the episode seed determines), so an evaluation is reproducible episode by
    episode, independent of the order or number of episodes run before.
    """

    name = "random"

    def __init__(self, seed: int = 0):
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)

    def reset(self, env, repeat: int | None = None) -> None:
        env = _unwrapped(env)
        centres = np.ascontiguousarray(env.task.hazards.centers, dtype=np.float64)
        key = zlib.crc32(centres.tobytes()) ^ zlib.crc32(
            np.float64(env.task.initial_height).tobytes())
        self.rng = np.random.default_rng([self.seed, key])

    def act(self, obs, env) -> np.ndarray:
        return self.rng.uniform(0.0, 1.0, size=2).astype(np.float32)


def _ellipse_geometry(hazards, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance [m] (< 0 inside) of every point to every ellipse boundary and the unit
    outward normal of the ellipse's level set through the point: ``dist`` (M, N), ``nx``,
    ``ny`` (M, N), world frame.

    With x', y' the point in the ellipse's axes and rho^2 = (x'/a)^2 + (y'/b)^2, the normal is
    the direction of grad (rho^2 / 2) = (x'/a^2, y'/b^2) (pointing away from the ellipse inside
    and outside it) and the distance the first-order estimate (rho - 1) rho / |grad (rho^2/2)|,
    exact on the ellipse's axes and on its boundary.  At the very centre the normal is the
    minor axis and the distance minus the minor semi-axis.
    """
    xl, yl = hazards.local_coordinates(points)
    c, s = np.cos(hazards.angles), np.sin(hazards.angles)
    a, b = hazards.semi_axes[:, 0], hazards.semi_axes[:, 1]
    rho = np.hypot(xl / a, yl / b)
    gx, gy = xl / a ** 2, yl / b ** 2
    gnorm = np.hypot(gx, gy)
    centre = gnorm < 1e-9
    safe = np.where(centre, 1.0, gnorm)
    dist = np.where(centre, -np.minimum(a, b), (rho - 1.0) * rho / safe)
    minor_x = np.where(a <= b, 1.0, 0.0)
    gx = np.where(centre, minor_x, gx / safe)
    gy = np.where(centre, 1.0 - minor_x, gy / safe)
    return dist, c * gx - s * gy, s * gx + c * gy


def _clearance(hazards, points, none: float = math.inf) -> np.ndarray:
    """Signed distance [m] (< 0 inside) of each point (M, 2) to the nearest hazard boundary
    (``_ellipse_geometry``); ``none`` where there is no hazard."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(hazards) == 0:
        return np.full(len(points), float(none))
    return _ellipse_geometry(hazards, points)[0].min(axis=1)


class VectorFieldPolicy:
    """Hazards as repulsive sources on the desired heading (after Park & Bang, journal
    version); map-aware: reads ``env.task.hazards``, ``env.task.config`` and ``env.physics``
    (a privileged reference, not a vision policy).

    Each control step:

    1. Predicted touchdown point of a straight glide:
       ``p = P_xy + L h``, ``L = T v_h``, ``T = z_b / max(-v_z, v_min)``, with P_xy the payload
       position [m], h the unit heading, v_h = |v_xy| and v_z the velocity of C [m/s], z_b the
       height of the payload's lowest point [m]; L is the remaining glide range [m].
    2. Repulsion of every hazard i whose boundary is closer to p than ``influence``:

           Delta_i = k_h [ s_i (d_0 / (d_0 + max(d_i, 0)))^n + max(-d_i, 0) ] n_i      [m]

       with s_i = sqrt(a_i b_i) the ellipse's mean radius [m], d_i the signed distance of p to
       its boundary [m] (< 0 inside) and n_i the unit outward normal (``_ellipse_geometry``).
       Inside, the depth term asks for at least the way out.
    3. World edge (half-extent W, band m = ``edge_margin``): each coordinate c of p and of the
       current position beyond W - m adds ``-k_e sign(c) (|c| - W + m)`` [m] on that axis.
    4. The push Delta = sum of the above loses its component along h when that is forward: a
       longer glide is out of reach (a backward push is kept: turning shortens the glide).
       Desired direction: towards the displaced touchdown point, ``D = max(L, L_min) h +
       Delta``; heading error ``e = atan2(h x D, h . D)`` [rad] (> 0: D lies to the left).
    5. Escape (our addition, not in the source): while p lies inside a hazard the field alone
       can settle on an unreachable forward exit (and chatters between the sides of a narrow
       hazard); then the error is instead the smallest turn delta [rad] that puts the
       straight-glide touchdown point P_xy + L (cos(psi + delta), sin(psi + delta)) at least
       ``escape_margin`` clear of every hazard and inside the edge band (candidates every
       5 deg up to +-180 deg), staying on the side chosen first while p remains inside, unless
       the other side is ``escape_hysteresis`` closer.  (Ground that ``ground_known`` refuses
       counts as inside a hazard: never here, unobserved ground for a seen-map diagnostic.)
       Without the escape the field lands safely in about 93% of the episodes instead of 100%
       (60 episodes).
    6. Turn law: ``u = clip(K_p e - K_d omega, -1, 1)`` with omega the heading rate [rad/s]
       (> 0 turning left; finite difference over one control step).  u > 0 is the left brake
       ``u``, u < 0 the right brake ``-u``; no symmetric brake.

    Arguments (defaults tuned on 40 episodes of the analytic backend, Table 1 task):
        gain               k_h, repulsion gain [-] (metres of push per metre of size/depth)
        exponent           n, distance fall-off exponent [-]
        standoff           d_0, distance softening [m]
        influence          only hazards with d_i < influence repel [m]
        edge_gain          k_e, world-edge push per metre inside the band [-]
        edge_margin        m, width of the edge band [m]
        heading_gain       K_p, brake per heading error [1/rad]
        rate_gain          K_d, brake per heading rate [s/rad]
        min_range          L_min, floor of the glide range in D [m]
        min_sink           v_min, floor of the sink rate in T [m/s]
        escape_margin      clearance asked of an escape heading's touchdown point [m]
        escape_hysteresis  advantage the other side needs to switch the escape side [deg]
    """

    name = "vector-field"
    _ESCAPE = np.radians(np.arange(5.0, 181.0, 5.0))

    def __init__(self, seed: int = 0, *, gain: float = 1.0, exponent: float = 1.0,
                 standoff: float = 5.0, influence: float = 30.0, edge_gain: float = 1.0,
                 edge_margin: float = 40.0, heading_gain: float = 3.0, rate_gain: float = 1.0,
                 min_range: float = 20.0, min_sink: float = 1.0, escape_margin: float = 5.0,
                 escape_hysteresis: float = 30.0):
        del seed
        self.gain = float(gain)
        self.exponent = float(exponent)
        self.standoff = float(standoff)
        self.influence = float(influence)
        self.edge_gain = float(edge_gain)
        self.edge_margin = float(edge_margin)
        self.heading_gain = float(heading_gain)
        self.rate_gain = float(rate_gain)
        self.min_range = float(min_range)
        self.min_sink = float(min_sink)
        self.escape_margin = float(escape_margin)
        self.escape_hysteresis = math.radians(escape_hysteresis)
        self._prev_psi: float | None = None
        self._side: float | None = None
        self.last_target: np.ndarray | None = None    # p of step 1 (diagnostics)

    def reset(self, env, repeat: int | None = None) -> None:
        self._prev_psi = None
        self._side = None
        self.last_target = None

    # -- pieces of the law ----------------------------------------------------------------
    def known_hazards(self, env):
        """The hazards the law steers around: the true map ``env.task.hazards``."""
        return env.task.hazards

    def ground_known(self, points) -> np.ndarray:
        """Whether the law may aim at each world (x, y) point (M, 2): always, knowing the map."""
        return np.ones(len(points), dtype=bool)

    def glide_range(self, physics) -> float:
        """L of step 1 [m]."""
        v = physics.confluence_velocity()
        t_ground = max(physics.payload_bottom(), 0.0) / max(-v[2], self.min_sink)
        return t_ground * math.hypot(v[0], v[1])

    def predicted_touchdown(self, physics) -> np.ndarray:
        """p of step 1, world (x, y) [m]."""
        h = np.asarray(physics.heading(), dtype=float)
        return physics.payload_position()[:2] + self.glide_range(physics) * h

    def hazard_repulsion(self, hazards, point) -> np.ndarray:
        """Sum of the hazard pushes Delta_i at ``point`` (step 2), world (x, y) [m]."""
        if len(hazards) == 0:
            return np.zeros(2)
        dist, nx, ny = (v[0] for v in _ellipse_geometry(hazards, point))
        size = np.sqrt(hazards.semi_axes[:, 0] * hazards.semi_axes[:, 1])
        push = self.gain * (size * (self.standoff / (self.standoff + np.maximum(dist, 0.0)))
                            ** self.exponent + np.maximum(-dist, 0.0))
        push = np.where(dist < self.influence, push, 0.0)
        return np.array([np.sum(push * nx), np.sum(push * ny)])

    def edge_repulsion(self, point, half_extent: float) -> np.ndarray:
        """World-edge push at ``point`` (step 3), world (x, y) [m]."""
        p = np.asarray(point, dtype=float)
        excess = np.maximum(np.abs(p) - (half_extent - self.edge_margin), 0.0)
        return -self.edge_gain * np.sign(p) * excess

    def escape_turn(self, hazards, position, psi: float, glide: float, half_extent: float):
        """Step 5: the turn [rad] (> 0 left) to the nearest clear straight-glide touchdown
        point, or None if every candidate is blocked."""
        turns = np.concatenate([self._ESCAPE, -self._ESCAPE])
        ang = psi + turns
        pts = np.asarray(position, dtype=float)[None, :] + glide * np.stack(
            [np.cos(ang), np.sin(ang)], axis=1)
        dist = _clearance(hazards, pts)
        ok = (dist >= self.escape_margin) & np.all(
            np.abs(pts) <= half_extent - self.edge_margin, axis=1) & self.ground_known(pts)
        if not ok.any():
            return None
        n = len(self._ESCAPE)
        best = {}
        for side, sl in ((1.0, slice(0, n)), (-1.0, slice(n, 2 * n))):
            idx = np.flatnonzero(ok[sl])
            if idx.size:
                best[side] = float(self._ESCAPE[idx[0]])
        side = min(best, key=best.get)
        if self._side in best and best[self._side] <= best[side] + self.escape_hysteresis:
            side = self._side
        self._side = side
        return side * best[side]

    def heading_error(self, env) -> float:
        """e of steps 4-5 [rad] (> 0: turn left)."""
        env = _unwrapped(env)
        physics = env.physics
        hazards = self.known_hazards(env)
        h = np.asarray(physics.heading(), dtype=float)
        glide = self.glide_range(physics)
        position = physics.payload_position()[:2]
        target = position + glide * h
        self.last_target = target
        w = env.task.config.world_half_extent
        if hazards.contains(target[None])[0] or not self.ground_known(target[None])[0]:
            turn = self.escape_turn(hazards, position, math.atan2(h[1], h[0]), glide, w)
            if turn is not None:
                return turn
        else:
            self._side = None
        push = (self.hazard_repulsion(hazards, target) + self.edge_repulsion(target, w)
                + self.edge_repulsion(physics.confluence_position()[:2], w))
        along = float(push @ h)
        if along > 0.0:
            push = push - along * h
        d = max(glide, self.min_range) * h + push
        return math.atan2(h[0] * d[1] - h[1] * d[0], h @ d)

    def act(self, obs, env) -> np.ndarray:
        env = _unwrapped(env)
        hx, hy = env.physics.heading()
        psi = math.atan2(hy, hx)
        dt = env.task.config.control_timestep
        omega = 0.0 if self._prev_psi is None else _wrap(psi - self._prev_psi) / dt
        self._prev_psi = psi
        error = self.heading_error(env)
        return differential_brakes(self.heading_gain * error - self.rate_gain * omega)


class SeenMapVectorFieldPolicy(VectorFieldPolicy):
    """The vector-field law knowing only what the agent's camera has shown so far in the
    episode: a diagnostic of how much of the law's record rests on what no frame ever held
    (privileged still: it reads the state, to place what it saw without error — perfect memory
    and self-localisation).

    Each ``act`` (to be called after every observation, as ``evaluate`` does) first takes in the
    frame just observed, with its pose (eq. 16 at the task's ``image_size`` and ``fovy``):

    * a hazard is *seen* once the ground point of a pixel centre lies inside it (the analytic
      backend's test, ``AnalyticCamera``); the law steers around the seen hazards only;
    * a ground cell (``ground_cell`` [m] square, world grid over [-W, W]^2) is *observed* once
      its centre lies inside a frame's ground footprint (``ground_footprint``).

    ``unseen_ground_blocked`` = False ("vector-field-seen"): otherwise the vector-field law, which
    aims at its straight-glide touchdown point although no frame has shown it (1.86 h ahead,
    the frame reaching 0.58 h).  True ("vector-field-seen-ground"): an unobserved touchdown point
    counts as blocked, like one in a hazard (step 5 of ``VectorFieldPolicy``): the law turns to
    the smallest heading change whose touchdown point is observed and clear: in practice it turns
    back onto ground it saw earlier (seed 1003: near where it started).
    Gains: ``VectorFieldPolicy``'s.
    """

    name = "vector-field-seen"

    def __init__(self, seed: int = 0, *, unseen_ground_blocked: bool = False,
                 ground_cell: float = 1.0, **vector_field):
        super().__init__(seed, **vector_field)
        if not ground_cell > 0:
            raise ValueError(f"ground_cell must be > 0 [m], got {ground_cell!r}")
        self.unseen_ground_blocked = bool(unseen_ground_blocked)
        self.ground_cell = float(ground_cell)
        self.reset(None)

    def reset(self, env, repeat: int | None = None) -> None:
        super().reset(env, repeat)
        self.seen: np.ndarray | None = None       # (N,) bool: hazard i shown by some frame
        self.observed: np.ndarray | None = None   # (n, n) bool: ground cell (i, j) observed
        self._half_extent = 0.0

    def observe(self, env) -> None:
        """Take in the frame of the current pose: seen hazards and observed ground cells."""
        hazards, cfg, physics = env.task.hazards, env.task.config, env.physics
        if self.seen is None:
            self.seen = np.zeros(len(hazards), dtype=bool)
            self._half_extent = w = float(cfg.world_half_extent)
            n = int(math.ceil(2.0 * w / self.ground_cell))
            self.observed = np.zeros((n, n), dtype=bool)
        c = physics.confluence_position()
        heading = physics.heading()
        near = np.flatnonzero(~self.seen & footprint_candidates(hazards, cfg.image_size,
                                                                cfg.fovy, c))
        if near.size:
            points = ground_points(cfg.image_size, cfg.fovy, c, heading).reshape(-1, 2)
            self.seen[near[hazards.subset(near).membership(points).any(axis=0)]] = True
        # observed ground: the cells whose centre lies in the footprint, within its bounding box
        ax, ay = heading
        half_ahead, half_right = ground_footprint(cfg.image_size, cfg.fovy, c[2])
        r = math.hypot(half_ahead, half_right)
        n, w, cell = len(self.observed), self._half_extent, self.ground_cell
        lo = np.clip(np.floor((c[:2] - r + w) / cell), 0, n)
        hi = np.clip(np.ceil((c[:2] + r + w) / cell), 0, n)
        (i0, j0), (i1, j1) = lo.astype(int), hi.astype(int)
        if i1 > i0 and j1 > j0:
            x = -w + (np.arange(i0, i1) + 0.5) * cell - c[0]       # cell centres relative to C
            y = -w + (np.arange(j0, j1) + 0.5) * cell - c[1]
            along = x[:, None] * ax + y[None, :] * ay
            across = x[:, None] * ay - y[None, :] * ax        # to the right of the heading
            self.observed[i0:i1, j0:j1] |= ((np.abs(along) <= half_ahead)
                                            & (np.abs(across) <= half_right))

    def known_hazards(self, env):
        return env.task.hazards.subset(self.seen)

    def ground_known(self, points) -> np.ndarray:
        if not self.unseen_ground_blocked:
            return super().ground_known(points)
        idx = np.floor((np.asarray(points, dtype=float) + self._half_extent)
                       / self.ground_cell).astype(int)
        inside = np.all((idx >= 0) & (idx < len(self.observed)), axis=1)
        known = np.zeros(len(idx), dtype=bool)
        known[inside] = self.observed[idx[inside, 0], idx[inside, 1]]
        return known

    def act(self, obs, env) -> np.ndarray:
        self.observe(_unwrapped(env))
        return super().act(obs, env)


class SeenGroundVectorFieldPolicy(SeenMapVectorFieldPolicy):
    """``SeenMapVectorFieldPolicy`` with ``unseen_ground_blocked`` = True."""

    name = "vector-field-seen-ground"

    def __init__(self, seed: int = 0, **options):
        options.setdefault("unseen_ground_blocked", True)
        super().__init__(seed, **options)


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

    def act(self, obs, env=None) -> np.ndarray:
        frame = np.asarray(obs)[-1]
        hazard = frame > 1
        left, right, disc = self._weights(frame.shape)
        if self.loiter_brake > 0.0 and hazard[disc].mean() <= self.loiter_clear:
            return differential_brakes(self.loiter_side * self.loiter_brake)
        diff = float(np.sum(right * hazard) - np.sum(left * hazard))
        if abs(diff) < self.deadband:
            rows, cols = frame.shape
            if hazard[rows // 2, cols // 2]:
                return differential_brakes(self.loiter_side * self.search_brake)
            return np.zeros(2, dtype=np.float32)
        return differential_brakes(self.gain * diff)


class CircleHeuristicPolicy(ImageHeuristicPolicy):
    """The image heuristic, plus a commitment to a circle whose ground it has seen clear.

    A steady full one-sided brake flies a stationary circle (no wind): measured with the
    Table 1 vehicle from trim (``tests/test_baselines_eval.py`` re-measures it), the circle's
    centre lies ``circle_ahead`` = 7.8 m ahead of and ``circle_side`` = 13.9 m beside the point
    C where the brake is pulled (on the braked side), and C and the payload then stay within
    ``circle_reach`` = 15.6 m of that centre (roll-in included) until touchdown.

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
    and S(t) >= ``min_sink`` t for one-sided brakes (measured: >= 3.76 m/s from 0.5 s on, for
    straight, image- and circle-heuristic and vector-field flights).  Hence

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
        max_sink    upper bound on the sink rate [m/s] (measured 4.5 at full brake)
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
                             f"least the centre's distance {math.hypot(circle_ahead, circle_side):.2f} m")
        self.min_sink = float(min_sink)
        self.max_sink = float(max_sink)
        self.min_pixels = int(min_pixels)
        self.reset(None)

    def reset(self, env, repeat: int | None = None) -> None:
        """Read the camera and task constants of ``env`` (without one: the default
        ``TaskConfig``'s) and the decision period (``Policy.reset``); forget the commitment."""
        cfg = TaskConfig() if env is None else _unwrapped(env).task.config
        self.fovy, self.eta = float(cfg.fovy), float(cfg.eta)
        self.h0_min = float(cfg.spawn_height[0])
        if repeat is None:
            repeat, e = 1, env
            while e is not None:
                repeat *= int(getattr(e, "repeat", 1))
                e = getattr(e, "env", None)
        elif int(repeat) != repeat or repeat < 1:
            raise ValueError(f"repeat must be a positive whole number of control steps, "
                             f"got {repeat!r}")
        self.period = float(cfg.control_timestep) * int(repeat)
        self.committed = 0
        self._h_lo = None
        self._calls = 0

    def height_lower_bound(self, frame: np.ndarray) -> float | None:
        """h_lo [m] from the latest frame (or the last one decayed by ``max_sink``); None if no
        frame has shown a hazard yet."""
        top = int(frame.max())
        if top > 1 and np.count_nonzero(frame == top) >= self.min_pixels and self.eta > 0:
            b = min(1.0, max(0.0, 1.0 - top / 255.0) / self.eta)
            lost = self.min_sink * self._calls * self.period
            h0 = self.h0_min if b >= 1.0 else max(self.h0_min, lost / (1.0 - b))
            self._h_lo = h0 * b
        elif self._h_lo is not None:
            self._h_lo = max(0.0, self._h_lo - self.max_sink * self.period)
        return self._h_lo

    def _pixel_offsets(self, shape):
        """Per metre of height: (ahead, right) ground offsets of every pixel centre from C
        (eq. 16, ``observation.ground_points`` with C at 1 m heading +x, so right = -y), and
        the frame's half extents (ahead, right)."""
        from .observation import focal_length, ground_points
        key = ("offsets", shape, self.fovy)
        if key not in self._cache:
            rows, cols = shape
            points = ground_points(shape, self.fovy, (0.0, 0.0, 1.0), (1.0, 0.0))
            f = focal_length(rows, self.fovy)
            self._cache[key] = ((points[..., 0], -points[..., 1]),
                                (rows / 2.0 / f, cols / 2.0 / f))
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
            return differential_brakes(float(self.committed))     # full brake: the measured circle
        return super().act(obs, env)


BASELINES: dict[str, Callable[..., Policy]] = {
    StraightPolicy.name: StraightPolicy,
    RandomPolicy.name: RandomPolicy,
    VectorFieldPolicy.name: VectorFieldPolicy,
    SeenMapVectorFieldPolicy.name: SeenMapVectorFieldPolicy,
    SeenGroundVectorFieldPolicy.name: SeenGroundVectorFieldPolicy,
    ImageHeuristicPolicy.name: ImageHeuristicPolicy,
    CircleHeuristicPolicy.name: CircleHeuristicPolicy,
}


def make_baseline(name: str, seed: int = 0) -> Policy:
    """The baseline ``name`` (a key of ``BASELINES``) built with ``seed``."""
    try:
        factory = BASELINES[name]
    except KeyError:
        raise ValueError(f"unknown baseline {name!r}; known: {sorted(BASELINES)}") from None
    return factory(seed=seed)
