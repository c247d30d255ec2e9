"""Privileged state for an asymmetric critic: what the critics may see and the actor may not.

In asymmetric actor-critic training (Pinto et al. 2018, "Asymmetric Actor Critic for
Image-Based Robot Learning") the critics, used only during training, are given the simulator's
state while the actor, the policy that is shipped, still sees only its observation.  Here the
critics get ``N_FEATURES`` numbers about where the glide will end relative to the hazards,
computed from the env's state and hazard map (``privileged_state``); the actor's encoder drops
them (``training.FrameEncoder`` with ``sees_state = False``) and the shipped agent feeds zeros
in their place, so the policy stays frames-only.

The numbers are packed into one uint8 plane (``StatePlane``), put in front of the
observation: feature k at pixel k of the plane in row-major order, as rint(255 f_k), the rest
zero.  The replay buffer's random shift leaves that channel alone (``fixed_channels``).

Features (world frame, z up; all scaled to [0, 1] and clipped):

====  =====================================================================  ============
k     feature                                                                scaling
====  =====================================================================  ============
0     height of the payload's lowest point z_b [m]                            z_b / 150
1     remaining straight-glide range L [m] (``VectorFieldPolicy`` step 1)     L / 300
2     heading rate omega [rad/s] (> 0 left), over one decision                0.5 + omega
3     clearance of the payload's ground point P_xy [m] (``_ellipse_geometry``  (d + 30) / 60
      signed distance, < 0 inside)
4-9   clearance of the straight-glide touchdown point P_xy + L (cos, sin)     (d + 30) / 60
      (psi + delta) for delta = 0, +45, -45, +90, -90, 180 deg [m]
10    that point's (delta = 0) distance to the world edge W - max|p| [m]      d / 250
11-12 clearance of the disc swept by a full-brake circle to the left /        (d + 30) / 60
      right (centre 7.8 m ahead, 13.9 m to the side of C, reach 15.6 m:
      ``baselines.CircleHeuristicPolicy``): centre clearance - reach [m]
====  =====================================================================  ============

The first-order ellipse distance of ``baselines._ellipse_geometry`` is exact on the axes and on
the boundary, which is what the critic needs (the sign and a rough size).
"""

from __future__ import annotations

import functools
import inspect
import math

import gymnasium as gym
import numpy as np

N_FEATURES = 13
_TURNS = np.radians([0.0, 45.0, -45.0, 90.0, -90.0, 180.0])


def _clearances(hazards, points) -> np.ndarray:
    """Signed distance [m] of each point to the nearest hazard boundary (+30 m if none)."""
    from .baselines import _clearance
    return _clearance(hazards, points, none=30.0)


@functools.cache
def _full_brake_circle() -> tuple[float, float, float]:
    """(centre ahead, centre to the side, reach) [m] of the full-brake circle: the defaults of
    ``CircleHeuristicPolicy``, where they are measured."""
    from .baselines import CircleHeuristicPolicy
    params = inspect.signature(CircleHeuristicPolicy.__init__).parameters
    return tuple(float(params[k].default) for k in ("circle_ahead", "circle_side", "circle_reach"))


def privileged_state(env, prev_psi: float | None, period: float) -> tuple[np.ndarray, float]:
    """(the ``N_FEATURES`` features of the module docstring scaled to [0, 1], heading psi
    [rad]) of the unwrapped env's current state; ``prev_psi`` is the heading at the previous
    decision (None: omega = 0), ``period`` the decision period [s]."""
    from .baselines import VectorFieldPolicy, _wrap
    base = env.unwrapped
    physics, hazards, cfg = base.physics, base.task.hazards, base.task.config
    h = np.asarray(physics.heading(), dtype=float)
    psi = math.atan2(h[1], h[0])
    omega = 0.0 if prev_psi is None else _wrap(psi - prev_psi) / period
    glide = VectorFieldPolicy().glide_range(physics)
    z_b = max(physics.payload_bottom(), 0.0)
    position = physics.payload_position()[:2]
    ang = psi + _TURNS
    ends = position[None, :] + glide * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    ahead, side_offset, reach = _full_brake_circle()
    c = physics.confluence_position()[:2]
    left = np.array([-h[1], h[0]])
    centres = np.stack([c + ahead * h + side * side_offset * left for side in (1.0, -1.0)])
    clear = _clearances(hazards, np.vstack([position[None, :], ends, centres]))
    edge = cfg.world_half_extent - float(np.max(np.abs(ends[0])))
    features = np.concatenate([
        [z_b / 150.0, glide / 300.0, 0.5 + omega],
        (clear[:1 + len(_TURNS)] + 30.0) / 60.0,
        [edge / 250.0],
        (clear[1 + len(_TURNS):] - reach + 30.0) / 60.0])
    return np.clip(features, 0.0, 1.0), psi


def state_plane(features, shape) -> np.ndarray:
    """(1, h, w) uint8 plane holding ``features`` (in [0, 1]) row-major from pixel 0, as
    rint(255 f); None: zeros (what the shipped agent feeds: its actor ignores the plane)."""
    plane = np.zeros((1, *shape), np.uint8)
    if features is not None:
        f = np.clip(np.asarray(features, dtype=np.float64).ravel(), 0.0, 1.0)
        if f.size > shape[0] * shape[1]:
            raise ValueError(f"{f.size} features do not fit a {shape[0]} x {shape[1]} plane")
        plane.reshape(-1)[:f.size] = np.rint(255.0 * f).astype(np.uint8)
    return plane


def read_state_plane(obs, n: int = N_FEATURES):
    """The first ``n`` features of channel 0 of a batch of observations (..., c, h, w),
    in the observation's scale (SB3 has already divided uint8 images by 255)."""
    return obs[..., 0, :, :].reshape(*obs.shape[:-3], -1)[..., :n]


class StatePlane(gym.Wrapper):
    """Put the ``privileged_state`` plane in front of the observation (outermost wrapper:
    computed once per decision, after ``ActionRepeat``; ``period`` the decision period [s])."""

    def __init__(self, env: gym.Env, period: float):
        super().__init__(env)
        c, h, w = env.observation_space.shape
        self.observation_space = gym.spaces.Box(0, 255, (c + 1, h, w), np.uint8)
        self.period = float(period)
        self._psi = None

    def _observe(self, obs):
        features, self._psi = privileged_state(self.env, self._psi, self.period)
        return np.concatenate([state_plane(features, obs.shape[1:]), obs])

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._psi = None
        return self._observe(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._observe(obs), reward, terminated, truncated, info
