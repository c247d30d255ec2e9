"""The agent's view of the env: the one observation pipeline of training, of the shipped agent
and of policy loading.

The env gives uint8 frame stacks (n_o, V, U) every 0.1 s control step (eq. 17).  The agent
(``AgentView``, built from a ``TrainConfig`` by ``agent_view``):

1. remembers its own earlier frames: the frames seen ``history`` env steps before the latest
   one are put in front of the stack, oldest first (``FrameHistory``; still frames only, the
   agent's memory, not vehicle state);
2. decides every ``action_repeat`` env steps, holding its action in between (rewards summed);
3. sees the frames average-pooled by ``pool`` (``pool_frames``; uint8 stays uint8);
4. with ``wind_estimate``, also sees its own wind estimate in front of the frames: two constant
   planes (ahead, right in the heading frame) of ``baselines.drift.DriftEstimate`` — the
   drift heuristic's estimate from the ground's motion between its own (pooled) frames and
   its own commands, nothing else (``WindPlanes``; the view is told each decision's command
   by ``record``);
5. with ``ground_map`` (which needs ``wind_estimate``), also sees, in front of those, its map of
   the ground its frames have shown, placed by dead reckoning on that estimate and its own
   commands (``baselines.seen_ground.GroundMap``: one plane, heading up, twice the camera's
   reach);
6. with ``critic_wind``, the critics (never the actor: ``networks.FrameEncoder``'s ``drop``)
   also see the true wind at the canopy in front of everything (``TrueWindPlanes``): read from
   the simulator where a training env's ``AgentObservation`` gives the view its env, zeros
   where a saved policy flies.

``make_train_env`` wraps the registered env in ``AgentObservation`` (the view as a Gymnasium
wrapper); ``agent.SACAgent`` drives the same ``AgentView`` step by step inside evaluation; and
``policies.load_policy`` compares a saved model's observation space with
``AgentView.observation_space``.
"""

from __future__ import annotations

import collections

import gymnasium as gym
import numpy as np

from ..baselines.drift import DriftEstimate, true_wind
from ..baselines.seen_ground import GroundMap
from ..checks import integer_parameter
from ..task import ENV_ID
from ..task.config import TaskConfig
from ..task.observation import pool_frames

__all__ = ["pool_frames", "FrameHistory", "WindPlanes", "TrueWindPlanes", "AgentView", "agent_view",
           "frame_space", "AgentObservation", "make_train_env"]


class FrameHistory:
    """The agent's memory of its own latest frames: ``observation(obs)`` puts the frames seen
    ``lags`` env steps before the latest one in front of the stack ``obs`` (oldest first, so
    ``obs[-1]`` stays the latest frame).  ``reset(obs)`` fills the memory with the first frame,
    as eq. 17's stack is filled at reset; ``push(obs)`` records every env step's frame."""

    def __init__(self, lags):
        self.lags = tuple(sorted(lags, reverse=True))
        self._frames = collections.deque(maxlen=(max(lags) + 1) if lags else 1)

    def reset(self, obs: np.ndarray) -> None:
        self._frames.clear()
        for _ in range(self._frames.maxlen):
            self._frames.append(obs[-1])

    def push(self, obs: np.ndarray) -> None:
        self._frames.append(obs[-1])

    def observation(self, obs: np.ndarray) -> np.ndarray:
        if not self.lags:
            return obs
        older = np.stack([self._frames[-1 - lag] for lag in self.lags])
        return np.concatenate([older, obs])


class WindPlanes:
    """The agent's own wind estimate as two constant uint8 planes: ``DriftEstimate`` (the drift
    heuristic's: the ground's motion between the latest frames of its decisions, its height read
    from eq. 16's hazard values, its own commands) updated once per decision with the decision's
    latest pooled frame, then told the command flown (``record``).  Plane values
    ``clip(128 + SCALE w, 0, 255)`` rounded, w = (ahead, right) [m/s] in the heading frame
    (0 before the estimate's first sample): +-7.9 m/s fit, the estimate drops samples above
    8 m/s.  ``params``: the estimate's arguments (``TrainConfig.wind_estimate_params``)."""

    #: plane value per m/s of estimated wind
    SCALE = 16.0
    PLANES = 2

    def __init__(self, action_repeat: int, task=None, params: dict | None = None):
        self.action_repeat = int(action_repeat)
        self.estimate = DriftEstimate(**(params or {}))
        self.task = task
        self._fresh = False

    def reset(self) -> None:
        """Forget the episode; the decision period is ``task``'s control step x the repeat."""
        task = self.task or TaskConfig()
        self.estimate.reset(task, task.control_timestep * self.action_repeat)
        self._fresh = True

    def push(self) -> None:
        self._fresh = True

    def planes(self, frame: np.ndarray) -> np.ndarray:
        """(2, V, U) uint8 of the estimate after the decision's latest frame ``frame``
        (updated once per new frame: a second call without ``push`` changes nothing)."""
        if self._fresh:
            self.estimate.update(frame)
            self._fresh = False
        wind = np.zeros(2) if self.estimate.wind is None else self.estimate.wind
        return self.encode(wind, frame.shape)

    @classmethod
    def encode(cls, wind, shape) -> np.ndarray:
        """(2, V, U) uint8 constant planes of a wind (ahead, right) [m/s] for frames of
        ``shape`` (V, U): ``clip(128 + SCALE w, 0, 255)`` rounded."""
        values = np.clip(np.rint(128.0 + cls.SCALE * np.asarray(wind, float)), 0, 255)
        return np.broadcast_to(values.astype(np.uint8)[:, None, None],
                               (cls.PLANES, *shape)).copy()

    def record(self, action) -> None:
        self.estimate.record(np.clip(np.asarray(action, dtype=float), 0.0, 1.0))


class TrueWindPlanes:
    """The privileged planes of asymmetric critics (``TrainConfig.critic_wind``): the true wind
    at the canopy's confluence point C now (``FlightModel.wind_at``, shear and turbulence
    included), w = (ahead, right) [m/s] in the heading frame (``drift.heading_frame``), as two
    constant planes valued as ``WindPlanes``' (128 + 16 w).  ``source``: the env whose
    simulator is read (an ``AgentObservation`` sets it); without one (a saved policy flying)
    the planes are zeros — the actor never reads them, so nothing privileged reaches a
    policy."""

    PLANES = 2

    def __init__(self):
        self.source = None

    def planes(self, shape) -> np.ndarray:
        """(2, V, U) uint8 for frames of ``shape`` (V, U)."""
        if self.source is None:
            return np.zeros((self.PLANES, *shape), np.uint8)
        return WindPlanes.encode(true_wind(self.source.unwrapped.physics), shape)


class AgentView:
    """What the agent sees of env frame stacks from ``frame_space``: ``reset(obs)`` after each
    env reset, ``push(obs)`` after every env step, ``observation(obs)`` at a decision (the
    memory's frames in front of ``obs``, pooled; with ``wind_estimate`` the two planes of
    ``WindPlanes`` in front of those; with ``ground_map`` the plane of ``GroundMap`` in front of
    all), ``record(action)`` with the command the decision flies (read only by the wind
    estimate and the map); with ``critic_wind`` the two planes of ``TrueWindPlanes`` in front
    of all (the critics'; ``truth``).  ``observation_space``: the agent's; ``frame_space``: the
    env's it takes.  ``task``: the ``TaskConfig`` whose camera the estimate reads (None: the
    default's; ``set_task`` changes it); ``estimate_params``: the wind estimate's arguments."""

    def __init__(self, frame_space: gym.spaces.Box, history=(), pool: int = 1,
                 action_repeat: int = 1, wind_estimate: bool = False, task=None,
                 estimate_params: dict | None = None, ground_map: bool = False,
                 critic_wind: bool = False):
        c, h, w = frame_space.shape
        if h % pool or w % pool:
            raise ValueError(f"pool factor {pool} must divide the image size {h} x {w}")
        self.frame_space = frame_space
        self.history = FrameHistory(history)
        self.pool = int(pool)
        self.action_repeat = int(action_repeat)
        self.wind = None
        self.ground, self._map = None, None
        if wind_estimate:
            self.wind = WindPlanes(self.action_repeat, task, estimate_params)
        if ground_map:
            if self.wind is None:
                raise ValueError("ground_map needs wind_estimate (the map is placed by the "
                                 "wind estimate's dead reckoning)")
            self.ground = GroundMap(self.wind.estimate)
        self.truth = TrueWindPlanes() if critic_wind else None
        extra = ((WindPlanes.PLANES if self.wind else 0)
                 + (GroundMap.PLANES if self.ground else 0)
                 + (TrueWindPlanes.PLANES if self.truth else 0))
        self.observation_space = gym.spaces.Box(
            0, 255, (extra + c + len(self.history.lags), h // pool, w // pool), np.uint8)

    def set_decision_period(self, action_repeat: int) -> None:
        """Decide every ``action_repeat`` env steps from now on (an integer >= 1, else a
        ValueError naming it), the wind estimate's period with it.  The frame stack and the
        history lags count env steps, so nothing else the network sees changes: a network
        trained at one period can be flown, or trained on, at another (session 37 measured the
        shipped one flown untrained every step: level with its own period, EXPERIMENTS.md).
        Call it between episodes: the wind estimate takes its period at the view's reset."""
        self.action_repeat = integer_parameter("action_repeat", action_repeat, 1)
        if self.wind is not None:
            self.wind.action_repeat = self.action_repeat

    def set_task(self, task) -> None:
        """The task (``TaskConfig``) of the env the view now sees."""
        if self.wind is not None:
            self.wind.task = task

    def reset(self, obs: np.ndarray) -> None:
        self.history.reset(obs)
        if self.wind is not None:
            self.wind.reset()
        if self.ground is not None:
            self.ground.reset()
        self._map = None

    def push(self, obs: np.ndarray) -> None:
        self.history.push(obs)
        if self.wind is not None:
            self.wind.push()
        self._map = None

    def observation(self, obs: np.ndarray) -> np.ndarray:
        frames = pool_frames(self.history.observation(obs), self.pool)
        planes = [frames]
        if self.wind is not None:
            planes.insert(0, self.wind.planes(frames[-1]))
        if self.ground is not None:
            if self._map is None:           # once per new frame, as the wind planes
                self._map = self.ground.plane(frames[-1])
            planes.insert(0, self._map)
        if self.truth is not None:
            planes.insert(0, self.truth.planes(frames.shape[1:]))
        return planes[0] if len(planes) == 1 else np.concatenate(planes)

    def record(self, action) -> None:
        if self.wind is not None:
            self.wind.record(action)
        if self.ground is not None:
            self.ground.record(np.clip(np.asarray(action, dtype=float), 0.0, 1.0))


def frame_space(env_kwargs: dict | None = None) -> gym.spaces.Box:
    """The env's observation space for the task parameters ``env_kwargs`` (validated)."""
    cfg = TaskConfig.from_kwargs(**(env_kwargs or {}))
    return gym.spaces.Box(0, 255, (cfg.frame_stack, *cfg.image_size), np.uint8)


def agent_view(config, space: gym.spaces.Box | None = None) -> AgentView:
    """The ``AgentView`` of ``config`` (a ``TrainConfig``) on frames from ``space`` (default:
    the frames of ``config.env``)."""
    space = frame_space(config.env) if space is None else space
    task = TaskConfig.from_kwargs(**config.env) if config.wind_estimate else None
    return AgentView(space, config.history, config.pool, config.action_repeat,
                     config.wind_estimate, task, config.wind_estimate_params,
                     config.ground_map, config.critic_wind)


class AgentObservation(gym.Wrapper):
    """``AgentView`` as a wrapper: a step holds the action for ``view.action_repeat`` env steps
    (summing the rewards, stopping at the episode's end), every frame goes into the view's
    memory, and the agent observes the view of the decision's last frame.  ``frames``: the env
    frame stacks of the last reset or step (read by a saved policy flying demonstrations,
    which keeps its own view of every env step).  ``repeat`` is read
    by baselines that count time in decisions (``CircleHeuristicPolicy.reset``)."""

    def __init__(self, env: gym.Env, view: AgentView):
        super().__init__(env)
        self.view = view
        if view.truth is not None:          # the critics' true wind: this env's simulator
            view.truth.source = env
        self.repeat = view.action_repeat
        self.observation_space = view.observation_space

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        task = getattr(self.env.unwrapped, "task", None)
        if task is not None:
            self.view.set_task(task.config)
        self.view.reset(obs)
        self.frames = [obs]
        return self.view.observation(obs), info

    def task_random(self) -> tuple:
        """The random state the task draws its episodes from (``RandomState.get_state()``);
        a method, so that a vector env's ``env_method`` reaches it in a subprocess."""
        return self.env.unwrapped.task.random.get_state()

    def set_task_random(self, state: tuple) -> None:
        """Put back a random state of ``task_random``."""
        self.env.unwrapped.task.random.set_state(state)

    def step(self, action):
        total = 0.0
        self.view.record(action)
        self.frames = []
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            self.view.push(obs)
            self.frames.append(obs)
            total += reward
            if terminated or truncated:
                break
        return self.view.observation(obs), total, terminated, truncated, info


def make_train_env(config, **overrides) -> gym.Env:
    """The training env: the registered env with ``config.env`` task parameters (and
    ``overrides``) seen through ``agent_view(config)``."""
    env = gym.make(ENV_ID, **{**config.env, **overrides})
    return AgentObservation(env, agent_view(config, env.observation_space))


def make_train_vec_env(config):
    """The training env of ``config`` as the vector env SAC steps: ``make_train_env`` itself
    for ``n_envs`` 1 (SB3 wraps it in a ``DummyVecEnv``), else a stable-baselines3
    ``SubprocVecEnv`` of ``n_envs`` of them, one process each (forkserver; each process
    renders with its own EGL context and computes with one torch thread).  SAC seeds env i
    with ``config.seed + i``.  With ``geometry_weight > 0`` each env puts the
    ``auxiliary.touchdown_geometry`` labels in its infos."""
    if config.n_envs == 1:
        return _stepped(config)
    from functools import partial

    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import SubprocVecEnv
    return SubprocVecEnv([partial(_monitored, config, Monitor)] * config.n_envs,
                         start_method="forkserver")


def _monitored(config, monitor):
    import torch as th
    th.set_num_threads(1)
    return monitor(_stepped(config))


def _stepped(config) -> gym.Env:
    """``make_train_env``, with the touchdown-geometry labels in its infos where the recipe's
    auxiliary loss needs them (``geometry_weight > 0``: ``auxiliary.GeometryLabels``)."""
    env = make_train_env(config)
    if config.geometry_weight > 0:
        from .auxiliary import GeometryLabels
        env = GeometryLabels(env)
    return env
