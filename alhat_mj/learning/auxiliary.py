"""An auxiliary loss on the actor's encoder: predict the touchdown geometry the simulator knows.

Behaviour cloning and the SAC actor loss train the actor's encoder only through the commands
they ask for; what the frames say about where the glide will end must be inferred from those.
This term gives the encoder that signal directly (auxiliary tasks for representation
learning, e.g. UNREAL, Jaderberg et al. 2017; privileged targets used at training time only,
like the asymmetric critic of Pinto et al. 2018): a small head on the actor's features
(``GeometryHead``) regresses ``N_LABELS`` numbers computed from the simulator's state and
hazard map (``touchdown_geometry``), and the actor loss of every update gains

    geometry_weight * mean|Q| * mean((head(phi(s)) - y(s))^2)

over the batch's own (not demonstration) rows, phi the actor's encoder and y the labels of
that observation, mean|Q| the critics' mean magnitude there (the normalisation of the
behaviour-cloning term, ``replay.BehaviourCloning``).  The head is used only in training: the
policy still sees frames only, and a saved policy holds no head.

Labels (world frame, x, y horizontal, z up; each scaled to about [-1, 1] and clipped):

====  ======================================================================  =============
k     label                                                                   scaling
====  ======================================================================  =============
0     height of the payload's lowest point z_b [m]                             z_b / 75 - 1
1-2   wind at C in the heading frame (along the heading, to its left) [m/s]   w / 5
3-8   hazard clearance [m] (signed distance to the nearest boundary, < 0       d / 30
      inside; +30 with no hazard) of the touchdown point after a turn of
      delta = 0, +45, -45, +90, -90, 180 deg, wind drift included
9-14  distance [m] of those points inside the world edge, W - max(|x|, |y|)    d / 30
====  ======================================================================  =============

The touchdown point after a turn delta: ``p = P_xy + T (V_a (cos, sin)(psi + delta) + w_xy)``,
P_xy the payload's ground point, psi the canopy heading, V_a = |v_xy - w_xy| the horizontal air
speed of C, w_xy the wind at C now, T = z_b / max(-v_z, 0.5) the time to the ground at the
current sink rate [s] (``VectorFieldPolicy.glide_range``'s, with the glide made air-relative and
the drift added).  A first-order prediction (the turn itself, the shear below and the gusts
ahead are ignored): what the encoder is asked for is the sign and a rough size.

The labels travel with the training env's ``info`` (``GeometryLabels``, outermost wrapper;
``info[GEOMETRY_KEY]`` holds the labels of the observation the step's action was chosen on)
into the replay buffer (``replay.ShiftAugmentedReplayBuffer.keep_geometry``), which keeps them
beside its transitions; the head and its optimiser are kept in the replay buffer too, so a
checkpoint holds them and ``--resume`` goes on with them.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import torch as th

from ..baselines.vector_field import hazard_clearance

__all__ = ["N_LABELS", "GEOMETRY_KEY", "TURNS_DEG", "touchdown_geometry", "GeometryLabels",
           "GeometryHead", "GeometryLoss"]

#: the turns [deg] whose touchdown points the labels describe (labels 3-8 and 9-14)
TURNS_DEG = (0.0, 45.0, -45.0, 90.0, -90.0, 180.0)
N_LABELS = 3 + 2 * len(TURNS_DEG)
#: the info key of the labels (``GeometryLabels``)
GEOMETRY_KEY = "touchdown_geometry"
_TURNS = np.radians(TURNS_DEG)
_MIN_SINK = 0.5          # [m/s], the sink rate below which T is not extrapolated further


def touchdown_geometry(env) -> np.ndarray:
    """The ``N_LABELS`` labels of the module docstring (float32) for the current state of
    ``env`` (this package's env, wrapped or not)."""
    base = getattr(env, "unwrapped", env)
    physics, task = base.physics, base.task
    h = np.asarray(physics.heading(), dtype=float)
    psi = math.atan2(h[1], h[0])
    c = physics.confluence_position()
    v = physics.confluence_velocity()
    w = physics.flight.wind_at(c)
    z_b = max(physics.payload_bottom(), 0.0)
    t_ground = z_b / max(-float(v[2]), _MIN_SINK)
    air_speed = math.hypot(v[0] - w[0], v[1] - w[1])
    ang = psi + _TURNS
    points = physics.payload_position()[None, :2] + t_ground * (
        air_speed * np.stack([np.cos(ang), np.sin(ang)], axis=1) + w[None, :2])
    clearance = hazard_clearance(task.hazards, points, none=30.0)
    edge = task.config.world_half_extent - np.max(np.abs(points), axis=1)
    along, left = w[0] * h[0] + w[1] * h[1], -w[0] * h[1] + w[1] * h[0]
    labels = np.concatenate([[z_b / 75.0 - 1.0, along / 5.0, left / 5.0],
                             clearance / 30.0, edge / 30.0])
    return np.clip(labels, -1.0, 1.0).astype(np.float32)


class GeometryLabels(gym.Wrapper):
    """Put the ``touchdown_geometry`` labels of the observation each action was chosen on into
    the step's ``info[GEOMETRY_KEY]`` (outermost wrapper of the training env: its observation is
    the agent's, once per decision).  Observation and reward are left as they are."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._labels = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._labels = touchdown_geometry(self.env)
        return obs, info

    def step(self, action):
        if self._labels is None:
            raise RuntimeError("GeometryLabels.step before reset")
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info, **{GEOMETRY_KEY: self._labels})
        self._labels = touchdown_geometry(self.env)
        return obs, reward, terminated, truncated, info


class GeometryHead(th.nn.Module):
    """features_dim -> hidden -> ReLU -> N_LABELS: the auxiliary head on the actor's features."""

    def __init__(self, features_dim: int, hidden: int = 64):
        super().__init__()
        self.net = th.nn.Sequential(th.nn.Linear(features_dim, hidden), th.nn.ReLU(),
                                    th.nn.Linear(hidden, N_LABELS))

    def forward(self, features: th.Tensor) -> th.Tensor:
        return self.net(features)


class GeometryLoss:
    """The auxiliary term of the module docstring, added to the actor's gradients by a step
    pre-hook on its optimizer (as ``replay.BehaviourCloning``: SB3's SAC update runs
    unchanged); the hook also steps the head's own Adam optimiser.  Head and optimiser live in
    the replay buffer (``buffer.geometry_head``, ``buffer.geometry_optimizer``): made here the
    first time, taken up from a resumed buffer after.  The head's mean squared error goes to
    the run's TensorBoard log as ``train/geometry_error``."""

    def __init__(self, model, weight: float, learning_rate: float):
        self.model, self.weight = model, float(weight)
        buffer = model.replay_buffer
        if getattr(buffer, "geometry", None) is None:
            raise ValueError("geometry_weight > 0 needs a replay buffer that keeps the labels "
                             "(ShiftAugmentedReplayBuffer.keep_geometry)")
        if getattr(buffer, "geometry_head", None) is None:
            head = GeometryHead(model.actor.features_dim).to(model.device)
            buffer.geometry_head = head
            buffer.geometry_optimizer = th.optim.Adam(head.parameters(), lr=learning_rate)
        self.head, self.optimizer = buffer.geometry_head, buffer.geometry_optimizer
        self.last_loss = self.last_error = float("nan")
        model.actor.optimizer.register_step_pre_hook(self)

    def __call__(self, optimizer, args, kwargs):
        rows = getattr(self.model.replay_buffer, "last_geometry", None)
        if rows is None:
            return
        obs, actions, labels = rows
        actor = self.model.actor
        features = actor.extract_features(obs, actor.features_extractor)
        error = th.mean((self.head(features) - labels) ** 2)
        with th.no_grad():
            q = th.cat(self.model.critic(obs, actions), dim=1).min(dim=1).values
            scale = q.abs().mean()
        self.optimizer.zero_grad()
        loss = self.weight * scale * error
        loss.backward()
        self.optimizer.step()
        self.last_loss, self.last_error = float(loss.detach()), float(error.detach())
        self.model.logger.record_mean("train/geometry_error", self.last_error)
