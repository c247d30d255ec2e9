"""The vector-field law (privileged: it reads the hazard map and the vehicle state) and its
two seen-map diagnostics, which know only what the episode's frames have shown.

Conventions: ``alhat_mj.baselines.base``.
"""

from __future__ import annotations

import math

import numpy as np

from ..task.observation import footprint_candidates, ground_footprint, ground_points
from .base import differential_brakes, unwrapped, wrap_angle

__all__ = ["VectorFieldPolicy", "WindAwareVectorFieldPolicy", "SeenMapVectorFieldPolicy",
           "SeenGroundVectorFieldPolicy", "hazard_clearance"]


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


def hazard_clearance(hazards, points, none: float = math.inf) -> np.ndarray:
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
       Without the escape the field lands safely less often (``docs/task.md``, Baselines).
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

    def time_to_ground(self, physics) -> float:
        """T of step 1 [s]."""
        return max(physics.payload_bottom(), 0.0) / max(-physics.confluence_velocity()[2],
                                                        self.min_sink)

    def glide_range(self, physics) -> float:
        """L of step 1 [m]."""
        v = physics.confluence_velocity()
        return self.time_to_ground(physics) * math.hypot(v[0], v[1])

    def predicted_touchdown(self, physics) -> np.ndarray:
        """p of step 1, world (x, y) [m]."""
        h = self.glide_direction(physics)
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

    def glide_direction(self, physics) -> np.ndarray:
        """The unit direction [world (x, y)] the straight glide of step 1 runs along: the
        heading h (the law as published; ``WindAwareVectorFieldPolicy`` takes the ground
        track)."""
        return np.asarray(physics.heading(), dtype=float)

    def turned_touchdowns(self, physics, position, turns: np.ndarray, glide: float):
        """Step 5's candidates: the straight-glide touchdown point after each turn [rad] (> 0
        left) of the heading, world (x, y) [m], (len(turns), 2)."""
        h = self.glide_direction(physics)
        ang = math.atan2(h[1], h[0]) + turns
        return np.asarray(position, dtype=float)[None, :] + glide * np.stack(
            [np.cos(ang), np.sin(ang)], axis=1)

    def escape_turn(self, hazards, position, physics, glide: float, half_extent: float):
        """Step 5: the turn [rad] (> 0 left) to the nearest clear straight-glide touchdown
        point, or None if every candidate is blocked."""
        turns = np.concatenate([self._ESCAPE, -self._ESCAPE])
        pts = self.turned_touchdowns(physics, position, turns, glide)
        dist = hazard_clearance(hazards, pts)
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
        env = unwrapped(env)
        physics = env.physics
        hazards = self.known_hazards(env)
        h = self.glide_direction(physics)
        glide = self.glide_range(physics)
        position = physics.payload_position()[:2]
        target = position + glide * h
        self.last_target = target
        w = env.task.config.world_half_extent
        if hazards.contains(target[None])[0] or not self.ground_known(target[None])[0]:
            turn = self.escape_turn(hazards, position, physics, glide, w)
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
        env = unwrapped(env)
        hx, hy = env.physics.heading()
        psi = math.atan2(hy, hx)
        dt = env.task.config.control_timestep
        omega = 0.0 if self._prev_psi is None else wrap_angle(psi - self._prev_psi) / dt
        self._prev_psi = psi
        error = self.heading_error(env)
        return differential_brakes(self.heading_gain * error - self.rate_gain * omega)


class WindAwareVectorFieldPolicy(VectorFieldPolicy):
    """The vector-field law told the wind: a diagnostic, not a contender (privileged beyond the
    law: it also reads the true wind at C now, ``FlightModel.wind_at``, turbulence included).
    Its straight glide runs along the ground track instead of the heading h: step 1's touchdown
    point is p = P_xy + T v_g, with v_g the horizontal velocity of C over the ground [m/s,
    world] (the law's P_xy + T |v_g| h misplaces it by the crab angle), and step 5's candidate
    after a turn delta [rad] (> 0 left) is P_xy + T (R(delta) v_a + w), with w the horizontal
    wind and v_a = v_g - w the air velocity [m/s, world]: the turned glide drifts with the same
    wind.  Steps 2-4 and 6 are the law's with the unit ground track in place of h (the push
    along it is dropped where forward; the heading error is measured from it).  The law's gains,
    not tuned for wind.  Where C hardly moves over the ground (< ``MIN_GROUND_SPEED``) it takes h.

    ``wind`` says which w the turned glides drift with: "true" (the registered baseline), "none"
    (w = 0: the ground track alone, the turned glides the ground velocity turned) or "estimate"
    (the frames-only ``drift.DriftEstimate`` the drift heuristic and the agent's wind planes
    use, fed the latest frame of every step and the command flown; its (ahead, right) turned
    into the world by the heading, zero before its first sample) — what knowing the wind, and
    knowing it only from the frames, is worth to the law
    (``training/diagnostics/wind_knowledge.py``)."""

    name = "vector-field-wind"
    WIND_SOURCES = ("true", "none", "estimate")
    #: ground speed [m/s] below which the ground track is not defined and the law's h is taken
    MIN_GROUND_SPEED = 0.1

    def __init__(self, seed: int = 0, *, wind: str = "true", **gains):
        super().__init__(seed, **gains)
        if wind not in self.WIND_SOURCES:
            raise ValueError(f"vector-field-wind: wind must be one of {self.WIND_SOURCES}, "
                             f"got {wind!r}")
        self.wind_source = wind
        if wind == "estimate":
            from .drift import DriftEstimate
            self.estimate = DriftEstimate()

    def reset(self, env, repeat: int | None = None) -> None:
        super().reset(env, repeat)
        if self.wind_source == "estimate":
            from .base import task_and_period
            self.estimate.reset(*task_and_period(env, repeat))

    def act(self, obs, env) -> np.ndarray:
        if self.wind_source != "estimate":
            return super().act(obs, env)
        self.estimate.update(np.asarray(obs)[-1])
        action = super().act(obs, env)
        self.estimate.record(action)
        return action

    def wind_now(self, physics) -> np.ndarray:
        """w [m/s], world (x, y), by ``wind_source`` (class docstring)."""
        if self.wind_source == "true":
            return np.asarray(physics.flight.wind_at(physics.confluence_position()), float)[:2]
        if self.wind_source == "none" or self.estimate.wind is None:
            return np.zeros(2)
        hx, hy = physics.heading()
        ahead, right = self.estimate.wind        # right of the heading: (hy, -hx), z up
        return np.array([ahead * hx + right * hy, ahead * hy - right * hx])

    def glide_direction(self, physics) -> np.ndarray:
        v = physics.confluence_velocity()[:2]
        speed = math.hypot(v[0], v[1])
        return v / speed if speed >= self.MIN_GROUND_SPEED else super().glide_direction(physics)

    def turned_touchdowns(self, physics, position, turns: np.ndarray, glide: float):
        v = physics.confluence_velocity()[:2]
        if math.hypot(v[0], v[1]) < self.MIN_GROUND_SPEED:
            return super().turned_touchdowns(physics, position, turns, glide)
        w = self.wind_now(physics)
        air = v - w
        c, s = np.cos(turns), np.sin(turns)
        ground = np.stack([c * air[0] - s * air[1], s * air[0] + c * air[1]], axis=1) + w
        return np.asarray(position, dtype=float)[None, :] + self.time_to_ground(physics) * ground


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
        if cfg.camera_pitch:
            raise ValueError(f"{self.name}: camera_pitch must be 0 (it keeps the footprint of "
                             f"a nadir camera), got {cfg.camera_pitch!r}")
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
        self.observe(unwrapped(env))
        return super().act(obs, env)


class SeenGroundVectorFieldPolicy(SeenMapVectorFieldPolicy):
    """``SeenMapVectorFieldPolicy`` with ``unseen_ground_blocked`` = True."""

    name = "vector-field-seen-ground"

    def __init__(self, seed: int = 0, **options):
        options.setdefault("unseen_ground_blocked", True)
        super().__init__(seed, **options)
