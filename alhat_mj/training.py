"""SAC from stacked frames (paper sections III.C and IV) with stable-baselines3.

The recipe (``TrainConfig``; the shipped one is ``training/configs/default.toml``):

* observation: the env's uint8 (4, 64, 64) frame stack, average-pooled by ``pool`` (2 -> 32 x 32)
  before it is stored (``PooledObservation``); no vehicle state, as in the paper;
* optional memory of earlier frames (``history``, env steps back from the latest frame, e.g.
  (10, 30) = 1 s and 3 s ago; ``FrameHistory``): those frames are put in front of the stack, so
  the agent remembers what it saw, still frames only (the env's eq. 17 stack is unchanged;
  the agent keeps the older frames, in training and in evaluation alike);
* optional sight of its own last command (``last_action``; ``LastActionObservation``): two
  constant planes holding the brakes (dL, dR) the agent commanded at its previous decision
  (rint(255 d), zero at reset) are put in front of the frames, so a commitment made seconds
  earlier (a teacher's full-brake circle) is visible in the input; not vehicle state, the
  agent's own output;
* optional residual policy learning (``residual``, ``residual_scale``; Silver et al. 2018,
  Johannink et al. 2019): a frames-only baseline (``RESIDUAL_BASES``) flies the vehicle and the
  agent's action r in [-1, 1]^2 corrects its command b: the env receives
  clip(b + ``residual_scale`` r, 0, 1) (``ResidualAction``).  b is put in front of the
  observation as two constant planes (``action_planes``), so the agent sees what it corrects;
  the baseline sees the same frames and nothing else (its ``act`` gets no env), so the policy
  is still frames only.  Demonstrations are stored as the residual that reproduces the
  teacher's command (zero when the teacher is the base);
* optional asymmetric critic (``critic_state``; Pinto et al. 2018): the critics also see a
  privileged state (``alhat_mj.privileged``: clearances of the glide's end points, height,
  range, turn rate), packed into one extra plane in front of the observation; the actor's
  encoder drops that plane and the shipped agent feeds zeros there, so the policy still sees
  frames only (needs ``drq = false``: with DrQ the actor would read the critic's encoder);
* action repeat ``action_repeat`` (each decision holds for that many 0.1 s env steps, rewards
  summed);
* encoder (``FrameEncoder``): 3 convolutions (16-32-32 channels, the first two strided, the
  paper's Fig. 4 "convolutions with pooling" made strided for speed: PLATFORM.md measured
  8 vs 2.1 updates/s), flattened, then Linear -> LayerNorm -> tanh to ``features_dim`` (50);
  MLP heads ``net_arch`` for actor and critics, ending in the flat layer of two outputs;
* with ``drq = true``, DrQ-style training (``DrQSACPolicy``): the encoder belongs to the critic
  and is trained by the critic loss only; the actor sees detached features; the target critic
  has its own encoder copy (Polyak-averaged).  With ``drq = false`` (the shipped recipe: its
  behaviour-cloning term then shapes the actor's features) actor and critic each train their
  own encoder;
* random-shift augmentation of sampled observations and next observations (pad ``shift`` px
  by edge replication, random crop back; ``ShiftAugmentedReplayBuffer``);
* n-step returns (``n_steps``), initial temperature ``ent_coef`` = "auto_0.1";
* optional demonstrations (``demo_policy``, ``demo_episodes``, ``demo_fraction``): before
  training, a baseline flies ``demo_episodes`` episodes of the training env (seeds
  ``demo_seed``, ... disjoint from the validation and test seeds); their transitions are kept in
  a separate buffer that is never overwritten, and every sampled batch takes the fraction
  ``demo_fraction`` from it (symmetric sampling as in RLPD, Ball et al. 2023, and the
  demonstration buffer of SACfD / DDPGfD, Vecerik et al. 2017).  The agent still sees only the
  frames; the demonstrations are data, not an input;
* optional behaviour-cloning term (``bc_weight`` > 0, needs demonstrations): the actor loss of
  every update gains ``bc_weight * mean|Q| * mean((mu(s) - a)^2)`` over the batch's
  demonstration part, mu the actor's deterministic action and a the teacher's (both in the
  [-1, 1] box), mean|Q| the critic's mean magnitude there — the normalisation of TD3+BC
  (Fujimoto & Gu 2021; their alpha = 2.5 is bc_weight = 0.4).  It is added through a step
  pre-hook on the actor's optimizer (``BehaviourCloning``), so stable-baselines3's SAC update
  is used unchanged.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import shutil
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.buffers import NStepReplayBuffer
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import SACPolicy

from .privileged import N_FEATURES, StatePlane, read_state_plane, state_plane

__all__ = ["TrainConfig", "FrameEncoder", "DrQSACPolicy", "AsymmetricSACPolicy",
           "ShiftAugmentedReplayBuffer", "PooledObservation", "FrameHistory", "HistoryObservation",
           "ActionRepeat", "LastActionObservation", "action_planes", "ResidualAction",
           "RESIDUAL_BASES", "residual_command", "make_train_env", "agent_for",
           "collect_demonstrations", "add_demonstrations", "BehaviourCloning"]


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of a training run (validated; see the module docstring)."""

    #: agent decisions (after action repeat) to train for
    total_steps: int = 60_000
    seed: int = 0
    #: task parameters of the training env (the analytic backend is the fast equivalent of the
    #: camera: >= 98% identical pixels, tests/test_task.py)
    env: dict = field(default_factory=lambda: {"observation_backend": "analytic"})
    action_repeat: int = 2
    pool: int = 2
    #: earlier frames the agent keeps in front of the stack: env steps back from the latest
    #: frame, increasing (() = none, the paper's observation)
    history: tuple[int, ...] = ()
    #: show the agent the brake command of its previous decision (2 constant planes in front)
    last_action: bool = False
    #: asymmetric critic: the critics also see ``privileged.privileged_state`` (not the actor)
    critic_state: bool = False
    #: residual policy learning: the frames-only baseline (one of ``RESIDUAL_BASES``) whose
    #: command the agent corrects ("" = none: the agent commands the brakes itself)
    residual: str = ""
    #: brake correction per unit of the agent's action in ``residual`` mode, in (0, 1]
    residual_scale: float = 0.5
    buffer_size: int = 100_000
    batch_size: int = 128
    learning_rate: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.01
    train_freq: int = 2
    gradient_steps: int = 1
    learning_starts: int = 2_000
    n_steps: int = 3
    ent_coef: str = "auto_0.1"
    channels: tuple[int, int, int] = (16, 32, 32)
    features_dim: int = 50
    net_arch: tuple[int, ...] = (256, 256)
    shift: int = 2
    drq: bool = True
    torch_threads: int = 2
    #: evaluation on validation seeds eval_seed, eval_seed + 1, ... (disjoint from the test
    #: seeds 1000-1199) every eval_every decisions
    eval_every: int = 5_000
    eval_episodes: int = 30
    eval_seed: int = 5_000
    checkpoint_every: int = 10_000
    #: baseline that flies the demonstration episodes ("" = none; a name of baselines.BASELINES)
    demo_policy: str = ""
    demo_episodes: int = 0
    #: demonstration episodes are seeded demo_seed, demo_seed + 1, ...
    demo_seed: int = 100_000
    #: fraction of every sampled batch drawn from the demonstrations, in [0, 1)
    demo_fraction: float = 0.5
    #: weight of the behaviour-cloning term on the demonstration part of each batch (0 = none)
    bc_weight: float = 0.0

    def __post_init__(self):
        positive = ("total_steps", "action_repeat", "pool", "buffer_size", "batch_size",
                    "train_freq", "gradient_steps", "n_steps", "features_dim", "torch_threads",
                    "eval_every", "eval_episodes", "checkpoint_every")
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"training parameter {name} must be an integer >= 1, got {v!r}")
        for name in ("learning_starts", "shift", "seed", "eval_seed", "demo_episodes", "demo_seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"training parameter {name} must be an integer >= 0, got {v!r}")
        for name in ("learning_rate", "tau"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"training parameter {name} must be > 0, got {v!r}")
        if not 0 < self.gamma <= 1:
            raise ValueError(f"training parameter gamma must be in (0, 1], got {self.gamma!r}")
        if self.eval_seed <= 1199 and self.eval_seed + self.eval_episodes > 1000:
            raise ValueError(f"training parameter eval_seed {self.eval_seed} overlaps the test "
                             f"seeds 1000-1199")
        if self.demo_policy:
            from .baselines import BASELINES
            if self.demo_policy not in BASELINES:
                raise ValueError(f"training parameter demo_policy must be one of "
                                 f"{sorted(BASELINES)} or \"\", got {self.demo_policy!r}")
            if self.demo_episodes < 1:
                raise ValueError(f"training parameter demo_episodes must be >= 1 with "
                                 f"demo_policy {self.demo_policy!r}, got {self.demo_episodes!r}")
        if not (isinstance(self.demo_fraction, (int, float)) and 0 <= self.demo_fraction < 1):
            raise ValueError(f"training parameter demo_fraction must be in [0, 1), got "
                             f"{self.demo_fraction!r}")
        if not (isinstance(self.bc_weight, (int, float)) and math.isfinite(self.bc_weight)
                and self.bc_weight >= 0):
            raise ValueError(f"training parameter bc_weight must be a number >= 0, got "
                             f"{self.bc_weight!r}")
        if self.bc_weight > 0 and not (self.demo_policy and self.demo_fraction > 0):
            raise ValueError(f"training parameter bc_weight {self.bc_weight!r} needs "
                             f"demonstrations (demo_policy and demo_fraction > 0)")
        seeds = range(self.demo_seed, self.demo_seed + self.demo_episodes)
        for lo, hi, what in ((1000, 1199, "test seeds 1000-1199"),
                             (self.eval_seed, self.eval_seed + self.eval_episodes - 1,
                              "validation seeds")):
            if self.demo_episodes and seeds.start <= hi and seeds.stop - 1 >= lo:
                raise ValueError(f"training parameter demo_seed {self.demo_seed} (with "
                                 f"demo_episodes {self.demo_episodes}) overlaps the {what}")
        history = tuple(self.history) if isinstance(self.history, (list, tuple)) else None
        if history is None or any(isinstance(k, bool) or not isinstance(k, int) or k < 1
                                  for k in history) or list(history) != sorted(set(history)):
            raise ValueError(f"training parameter history must be increasing integers >= 1 "
                             f"(env steps back), got {self.history!r}")
        object.__setattr__(self, "history", history)
        for name in ("last_action", "critic_state", "drq"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"training parameter {name} must be true or false, got "
                                 f"{getattr(self, name)!r}")
        if self.residual not in ("", *RESIDUAL_BASES):
            raise ValueError(f"training parameter residual must be \"\" or one of the frames-only "
                             f"baselines {list(RESIDUAL_BASES)}, got {self.residual!r}")
        if not (isinstance(self.residual_scale, (int, float)) and not isinstance(self.residual_scale, bool)
                and 0 < self.residual_scale <= 1):
            raise ValueError(f"training parameter residual_scale must be in (0, 1], got "
                             f"{self.residual_scale!r}")
        if self.residual and self.last_action:
            raise ValueError("training parameter residual needs last_action = false (the last "
                             "action would be a correction, not a brake command)")
        if self.critic_state and self.drq:
            raise ValueError("training parameter critic_state = true needs drq = false (with "
                             "DrQ the actor reads the critic's encoder, and so the state)")
        object.__setattr__(self, "channels", tuple(self.channels))
        object.__setattr__(self, "net_arch", tuple(self.net_arch))
        if len(self.channels) != 3:
            raise ValueError(f"training parameter channels must have 3 entries, got {self.channels!r}")
        if not isinstance(self.env, dict):
            raise ValueError(f"training parameter env must be a table of task parameters, got {self.env!r}")

    @classmethod
    def from_file(cls, path: str | Path) -> "TrainConfig":
        """Read a TOML config; unknown keys are a ValueError naming them."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"config file {path} does not exist")
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"config file {path} is not valid TOML: {exc}") from None
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"config file {path}: unknown parameter(s) {unknown}")
        return cls(**data)

    def replace(self, **changes) -> "TrainConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["channels"] = list(self.channels)
        d["net_arch"] = list(self.net_arch)
        d["history"] = list(self.history)
        return d


# -- env wrappers ------------------------------------------------------------------------------
class PooledObservation(gym.ObservationWrapper):
    """Average-pool each frame of the stack by ``factor`` (uint8 stays uint8)."""

    def __init__(self, env: gym.Env, factor: int):
        super().__init__(env)
        self.factor = factor
        c, h, w = env.observation_space.shape
        if h % factor or w % factor:
            raise ValueError(f"pool factor {factor} must divide the image size {h} x {w}")
        self.observation_space = gym.spaces.Box(0, 255, (c, h // factor, w // factor), np.uint8)

    def observation(self, obs):
        return pool_frames(obs, self.factor)


def pool_frames(obs: np.ndarray, factor: int) -> np.ndarray:
    """(c, h, w) uint8 -> (c, h/f, w/f) uint8 by block means (rounded)."""
    if factor == 1:
        return obs
    c, h, w = obs.shape
    blocks = obs.reshape(c, h // factor, factor, w // factor, factor).astype(np.float32)
    return np.rint(blocks.mean(axis=(2, 4))).astype(np.uint8)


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


class HistoryObservation(gym.Wrapper):
    """``FrameHistory`` as a wrapper of the env (inside ``ActionRepeat``: it sees every step)."""

    def __init__(self, env: gym.Env, lags):
        super().__init__(env)
        self.history = FrameHistory(lags)
        c, h, w = env.observation_space.shape
        self.observation_space = gym.spaces.Box(0, 255, (c + len(self.history.lags), h, w), np.uint8)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.history.reset(obs)
        return self.history.observation(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.history.push(obs)
        return self.history.observation(obs), reward, terminated, truncated, info


class ActionRepeat(gym.Wrapper):
    """Hold each action for ``repeat`` env steps, summing the rewards."""

    def __init__(self, env: gym.Env, repeat: int):
        super().__init__(env)
        self.repeat = repeat

    def step(self, action):
        total = 0.0
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += reward
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


def action_planes(action, shape) -> np.ndarray:
    """(2, h, w) uint8 planes holding the brake command ``action`` = (dL, dR) in [0, 1] as
    rint(255 d) (None: zeros, brakes off)."""
    planes = np.zeros((2, *shape), np.uint8)
    if action is not None:
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), 0.0, 1.0)
        planes[:] = np.rint(255.0 * a).astype(np.uint8)[:, None, None]
    return planes


class LastActionObservation(gym.Wrapper):
    """Put the brake command of the previous decision in front of the observation as two
    constant planes (``action_planes``; zeros after reset).  Outermost wrapper (outside
    ``ActionRepeat``), so "previous" is the previous decision; ``obs[-1]`` stays the latest
    frame."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        c, h, w = env.observation_space.shape
        self.observation_space = gym.spaces.Box(0, 255, (c + 2, h, w), np.uint8)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return np.concatenate([action_planes(None, obs.shape[1:]), obs]), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return (np.concatenate([action_planes(action, obs.shape[1:]), obs]), reward,
                terminated, truncated, info)


#: the baselines that see only the frames (and so may fly under a residual agent)
RESIDUAL_BASES = ("straight", "image-heuristic", "circle-heuristic")


def residual_command(base, residual, scale: float) -> np.ndarray:
    """The brakes clip(b + scale r, 0, 1) (float32) for the base command b and the agent's
    correction r (clipped to [-1, 1])."""
    r = np.clip(np.asarray(residual, dtype=np.float32).reshape(2), -1.0, 1.0)
    return np.clip(np.asarray(base, dtype=np.float32) + np.float32(scale) * r, 0.0, 1.0)


def residual_base(config: TrainConfig):
    """A new instance of ``config.residual``'s baseline (seeded with ``config.seed``), or None."""
    if not config.residual:
        return None
    from .baselines import make_baseline
    return make_baseline(config.residual, seed=config.seed)


class ResidualAction(gym.Wrapper):
    """Residual policy learning: the frames-only baseline ``base`` decides b from the same
    observation, the agent's action r in [-1, 1]^2 corrects it (``residual_command``), and b is
    shown in front of the observation as two constant planes (``action_planes``).  Outside
    ``ActionRepeat``: the base decides once per decision, with its decision period read from
    the wrappers inside (as a demonstration teacher does in the training env).  The base's
    ``act`` gets no env: it cannot read the state."""

    def __init__(self, env: gym.Env, base, scale: float):
        super().__init__(env)
        self.base, self.scale = base, float(scale)
        c, h, w = env.observation_space.shape
        self.observation_space = gym.spaces.Box(0, 255, (c + 2, h, w), np.uint8)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        #: the observation the base saw last (the frames at full resolution) and its command
        #: for the next step
        self.base_obs = None
        self.base_action = np.zeros(2, np.float32)

    def _show(self, obs):
        self.base_obs = obs
        self.base_action = np.asarray(self.base.act(obs, None), dtype=np.float32)
        return np.concatenate([action_planes(self.base_action, obs.shape[1:]), obs])

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.base.reset(self.env)
        return self._show(obs), info

    def step(self, action):
        command = residual_command(self.base_action, action, self.scale)
        obs, reward, terminated, truncated, info = self.env.step(command)
        return self._show(obs), reward, terminated, truncated, info


def make_train_env(config: TrainConfig, **overrides) -> gym.Env:
    """The training env: the registered env with ``config.env`` task parameters, pooled
    observations and action repeat (and the frame memory, residual base, last command and
    state plane, if configured)."""
    from . import ENV_ID  # noqa: F401  (registration)
    kwargs = dict(config.env)
    kwargs.update(overrides)
    env = gym.make(ENV_ID, **kwargs)
    if config.history:
        env = HistoryObservation(env, config.history)
    env = ActionRepeat(env, config.action_repeat)
    if config.residual:          # the base sees the frames at full resolution
        env = ResidualAction(env, residual_base(config), config.residual_scale)
    env = PooledObservation(env, config.pool)   # of the last frame of each decision
    if config.last_action:
        env = LastActionObservation(env)
    if config.critic_state:
        env = StatePlane(env, period=env.unwrapped.task.config.control_timestep
                         * config.action_repeat)
    return env


# -- network ------------------------------------------------------------------------------------
class FrameEncoder(BaseFeaturesExtractor):
    """3 convolutions (the first two strided) -> Linear -> LayerNorm -> tanh.

    With ``state_features`` > 0 channel 0 is the privileged state plane
    (``alhat_mj.privileged``): the convolutions see only the channels after it; with
    ``sees_state`` (the critics' encoders) the ``state_features`` numbers are appended to the
    features, without it (the actor's) the plane is ignored."""

    def __init__(self, observation_space: gym.spaces.Box, channels=(16, 32, 32), features_dim: int = 50,
                 state_features: int = 0, sees_state: bool = False):
        self.skip = 1 if state_features else 0
        self.state_features = int(state_features) if sees_state else 0
        super().__init__(observation_space, features_dim + self.state_features)
        c = observation_space.shape[0] - self.skip
        c1, c2, c3 = channels
        self.convs = th.nn.Sequential(
            th.nn.Conv2d(c, c1, 3, stride=2, padding=1), th.nn.ReLU(),
            th.nn.Conv2d(c1, c2, 3, stride=2, padding=1), th.nn.ReLU(),
            th.nn.Conv2d(c2, c3, 3, stride=1, padding=1), th.nn.ReLU(),
            th.nn.Flatten())
        with th.no_grad():
            n = self.convs(th.zeros(1, c, *observation_space.shape[1:])).shape[1]
        self.head = th.nn.Sequential(th.nn.Linear(n, features_dim), th.nn.LayerNorm(features_dim),
                                     th.nn.Tanh())

    def forward(self, obs: th.Tensor) -> th.Tensor:
        # SB3 already scales uint8 image observations to [0, 1]
        features = self.head(self.convs(obs[:, self.skip:]))
        if self.state_features:
            features = th.cat([features, read_state_plane(obs, self.state_features)], dim=1)
        return features


class _Detached(th.nn.Module):
    """The critic's encoder, seen by the actor without gradient (DrQ)."""

    def __init__(self, encoder: BaseFeaturesExtractor):
        super().__init__()
        self.encoder = [encoder]         # a list: not registered as a submodule of the actor
        self.features_dim = encoder.features_dim

    def forward(self, obs):
        return self.encoder[0](obs).detach()


class DrQSACPolicy(SACPolicy):
    """SAC policy whose encoder is trained by the critic only (actor features detached)."""

    def _build(self, lr_schedule) -> None:
        self.critic = self.make_critic(features_extractor=None)
        self.critic.optimizer = self.optimizer_class(self.critic.parameters(), lr=lr_schedule(1),
                                                     **self.optimizer_kwargs)
        self.actor = self.make_actor(features_extractor=_Detached(self.critic.features_extractor))
        self.actor.optimizer = self.optimizer_class(self.actor.parameters(), lr=lr_schedule(1),
                                                    **self.optimizer_kwargs)
        self.critic_target = self.make_critic(features_extractor=None)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.set_training_mode(False)


class AsymmetricSACPolicy(SACPolicy):
    """SAC policy whose critics (and target critics) see the privileged state plane
    (``FrameEncoder`` with ``sees_state``) while the actor's encoder ignores it."""

    def make_critic(self, features_extractor=None):
        if features_extractor is None:
            features_extractor = self.features_extractor_class(
                self.observation_space, **self.features_extractor_kwargs, sees_state=True)
        return super().make_critic(features_extractor)


class ShiftAugmentedReplayBuffer(NStepReplayBuffer):
    """Random-shift augmentation (pad ``shift`` px by edge replication, random crop) of the
    sampled observations and next observations (DrQ; Kostrikov et al. 2020), on top of
    stable-baselines3's n-step returns.  The first ``fixed_channels`` channels (the privileged
    state plane) are not shifted."""

    def __init__(self, *args, shift: int = 2, fixed_channels: int = 0, **kwargs):
        super().__init__(*args, **kwargs)
        self.shift = shift
        self.fixed_channels = int(fixed_channels)
        self.demos: NStepReplayBuffer | None = None
        self.demo_fraction = 0.0

    def attach_demonstrations(self, demos: NStepReplayBuffer, fraction: float) -> None:
        """Draw ``fraction`` of every batch from ``demos`` (kept apart: never overwritten)."""
        if not 0 <= fraction < 1:
            raise ValueError(f"demo_fraction must be in [0, 1), got {fraction!r}")
        self.demos, self.demo_fraction = demos, float(fraction)

    def _augment(self, x: th.Tensor) -> th.Tensor:
        if self.shift == 0:
            return x
        k = getattr(self, "fixed_channels", 0)    # buffers pickled before it existed: 0
        if k:
            return th.cat([x[:, :k], self._shift(x[:, k:])], dim=1)
        return self._shift(x)

    def _shift(self, x: th.Tensor) -> th.Tensor:
        n, c, h, w = x.shape
        s = self.shift
        padded = th.nn.functional.pad(x.float(), (s, s, s, s), mode="replicate")
        dx = th.randint(0, 2 * s + 1, (n,), device=x.device)
        dy = th.randint(0, 2 * s + 1, (n,), device=x.device)
        rows = (dy[:, None] + th.arange(h, device=x.device)[None, :])          # (n, h)
        cols = (dx[:, None] + th.arange(w, device=x.device)[None, :])          # (n, w)
        idx_n = th.arange(n, device=x.device)[:, None, None]
        out = padded.permute(0, 2, 3, 1)[idx_n, rows[:, :, None], cols[:, None, :]]
        return out.permute(0, 3, 1, 2).to(x.dtype)

    def sample(self, batch_size, env=None):
        n_demo = 0
        demos = getattr(self, "demos", None)      # buffers pickled before demonstrations existed
        if demos is not None and demos.size() > 0:
            n_demo = int(round(batch_size * self.demo_fraction))
        batch = super().sample(batch_size - n_demo, env)
        if n_demo:
            demo = demos.sample(n_demo, env)
            batch = type(batch)(*(None if a is None else th.cat([a, b])
                                  for a, b in zip(batch, demo)))
        batch = batch._replace(observations=self._augment(batch.observations),
                               next_observations=self._augment(batch.next_observations))
        #: the demonstration rows of the last batch (observations, actions), for BehaviourCloning
        self.last_demo = ((batch.observations[-n_demo:], batch.actions[-n_demo:]) if n_demo
                          else None)
        return batch

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("last_demo", None)          # a batch, not part of the buffer
        return state


class BehaviourCloning:
    """The behaviour-cloning term of the actor loss (module docstring), added to the actor's
    gradients by a step pre-hook on its optimizer: SB3's SAC update calls zero_grad, the SAC
    actor loss's backward, then step; the hook runs just before step and backpropagates
    ``weight * mean|Q| * mean((mu(s) - a)^2)`` on the demonstration rows of the batch that
    update sampled (``ShiftAugmentedReplayBuffer.last_demo``)."""

    def __init__(self, model, weight: float):
        self.model, self.weight = model, float(weight)
        self.last_loss = float("nan")
        model.actor.optimizer.register_step_pre_hook(self)

    def __call__(self, optimizer, args, kwargs):
        demo = getattr(self.model.replay_buffer, "last_demo", None)
        if demo is None:
            return
        obs, actions = demo
        mu = self.model.actor(obs, deterministic=True)
        with th.no_grad():
            q = th.cat(self.model.critic(obs, mu), dim=1).min(dim=1).values
            scale = q.abs().mean()
        loss = self.weight * scale * th.mean((mu - actions) ** 2)
        loss.backward()
        self.last_loss = float(loss.detach())


def build_model(config: TrainConfig, env: gym.Env, tensorboard_log: str | None = None):
    """A stable-baselines3 SAC model for ``config`` on ``env``."""
    from stable_baselines3 import SAC
    th.set_num_threads(config.torch_threads)
    extractor = dict(channels=config.channels, features_dim=config.features_dim)
    if config.critic_state:
        extractor["state_features"] = N_FEATURES
    policy_kwargs = dict(
        features_extractor_class=FrameEncoder,
        features_extractor_kwargs=extractor,
        net_arch=list(config.net_arch),
        share_features_extractor=False,
        normalize_images=True,
    )
    return SAC(
        (DrQSACPolicy if config.drq else AsymmetricSACPolicy if config.critic_state
         else "CnnPolicy"), env,
        learning_rate=config.learning_rate, buffer_size=config.buffer_size,
        learning_starts=config.learning_starts, batch_size=config.batch_size, tau=config.tau,
        gamma=config.gamma, train_freq=config.train_freq, gradient_steps=config.gradient_steps,
        ent_coef=config.ent_coef,
        replay_buffer_class=ShiftAugmentedReplayBuffer,
        replay_buffer_kwargs=dict(shift=config.shift, n_steps=config.n_steps, gamma=config.gamma,
                                  fixed_channels=int(config.critic_state)),
        policy_kwargs=policy_kwargs, tensorboard_log=tensorboard_log, seed=config.seed,
        device="cpu", verbose=0)


def collect_demonstrations(config: TrainConfig, model, progress: bool = True):
    """Fly ``config.demo_episodes`` episodes of the training env (seeds ``config.demo_seed``,
    ...) with the baseline ``config.demo_policy``; returns (an n-step buffer holding exactly
    their transitions, the list of outcomes).  Actions are stored scaled to the policy's
    [-1, 1] box, as SAC stores its own.  With ``residual`` the teacher sees what the base sees
    (the full-resolution frames) and the correction of the base's command that gives the
    teacher's is stored (zero when the teacher is the base)."""
    from .baselines import make_baseline

    teacher = make_baseline(config.demo_policy, seed=config.demo_seed)
    env = make_train_env(config)
    residual = _find_wrapper(env, ResidualAction) if config.residual else None
    rows, outcomes = [], []
    episodes = range(config.demo_episodes)
    if progress:
        from tqdm import tqdm
        episodes = tqdm(episodes, desc=f"demonstrations ({config.demo_policy})", unit="episode")
    for i in episodes:
        obs, _ = env.reset(seed=config.demo_seed + i)
        teacher.reset(env)
        done = False
        while not done:
            if residual is None:
                action = np.asarray(teacher.act(obs, env), dtype=np.float32)
            else:    # the teacher sees what the base sees; stored: the correction to its command
                action = np.asarray(teacher.act(residual.base_obs, env), dtype=np.float32)
                action = np.clip((action - residual.base_action) / residual.scale, -1.0, 1.0)
            next_obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            rows.append((obs, next_obs, model.policy.scale_action(action), reward, done,
                         truncated and not terminated))
            obs = next_obs
        outcomes.append(info.get("outcome"))
    env.close()
    buffer = NStepReplayBuffer(len(rows), model.observation_space, model.action_space,
                               device="cpu", n_steps=config.n_steps, gamma=config.gamma)
    for o, no, a, r, d, timeout in rows:
        buffer.add(o[None], no[None], a[None], np.array([r]), np.array([d]),
                   [{"TimeLimit.truncated": timeout}])
    return buffer, outcomes


def _find_wrapper(env, kind):
    while not isinstance(env, kind):
        env = env.env
    return env


def add_demonstrations(config: TrainConfig, model, progress: bool = True) -> dict:
    """Collect ``config``'s demonstrations and attach them to ``model``'s replay buffer with
    ``config.demo_fraction``; returns what they were (policy, episodes, transitions, safe rate)."""
    demos, outcomes = collect_demonstrations(config, model, progress)
    model.replay_buffer.attach_demonstrations(demos, config.demo_fraction)
    return dict(policy=config.demo_policy, episodes=config.demo_episodes,
                transitions=int(demos.size()),
                safe_landing=sum(o == "safe_landing" for o in outcomes) / len(outcomes))


# -- the trained agent as a policy (same interface as the baselines) -----------------------------
class SACAgent:
    """A trained SAC model acting in the default env: keeps the earlier frames of ``history``
    (and, with ``last_action``, shows the model its previous command),
    pools the frame stack and holds each decision for ``action_repeat`` env steps, exactly as in
    training (``act`` must be called every env step, as ``evaluate`` does)."""

    def __init__(self, model, pool: int, action_repeat: int, name: str = "sac", history=(),
                 last_action: bool = False, state_plane: bool = False, residual=None,
                 residual_scale: float = 0.5):
        self.model = model
        #: residual mode: the frames-only base policy whose command the model corrects
        #: (``ResidualAction``), and the correction's scale
        self.residual = residual
        self.residual_scale = float(residual_scale)
        self.last_action = bool(last_action)
        #: the model was trained with an asymmetric critic: feed a zero state plane, which its
        #: actor ignores (``FrameEncoder``)
        self.state_plane = bool(state_plane)
        self.pool = pool
        self.action_repeat = action_repeat
        self.name = name
        self.history = FrameHistory(history)
        self._count = 0
        self._action = None

    def reset(self, env=None) -> None:
        self._count = 0
        self._action = None
        if self.residual is not None:
            # the base decides once per decision, as in training (``ResidualAction``)
            self.residual.reset(env, repeat=self.action_repeat)

    def act(self, obs, env=None) -> np.ndarray:
        obs = np.asarray(obs)
        if self._count == 0:
            self.history.reset(obs)
        else:
            self.history.push(obs)
        if self._count % self.action_repeat == 0:
            full = self.history.observation(obs)
            if self.residual is not None:
                base = np.asarray(self.residual.act(full, None), dtype=np.float32)
                full = np.concatenate([action_planes(base, full.shape[1:]), full])
            pooled = pool_frames(full, self.pool)
            if self.last_action:
                pooled = np.concatenate([action_planes(self._action, pooled.shape[1:]), pooled])
            if self.state_plane:
                pooled = np.concatenate([state_plane(None, pooled.shape[1:]), pooled])
            action, _ = self.model.predict(pooled, deterministic=True)
            if self.residual is not None:
                action = residual_command(base, action, self.residual_scale)
            self._action = np.clip(np.asarray(action, dtype=np.float32), 0.0, 1.0)
        self._count += 1
        return self._action


def agent_for(model, config: TrainConfig, name: str = "sac") -> SACAgent:
    """``model`` acting as trained with ``config`` (memory, planes, residual base)."""
    return SACAgent(model, config.pool, config.action_repeat, name=name, history=config.history,
                    last_action=config.last_action, state_plane=config.critic_state,
                    residual=residual_base(config), residual_scale=config.residual_scale)


# -- training loop -------------------------------------------------------------------------------
def _callbacks(config: TrainConfig, out: Path, state: dict, progress: bool):
    from stable_baselines3.common.callbacks import BaseCallback

    from .evaluation import evaluate

    class Monitor(BaseCallback):
        """Progress bar (steps/s, recent safe-landing rate), outcome rates to TensorBoard,
        periodic validation (best model kept) and checkpoints (model + replay buffer)."""

        def _on_training_start(self) -> None:
            self.recent: list[str] = state.setdefault("recent", [])
            self.t0 = time.time()
            self.n0 = self.num_timesteps
            self.bar = None
            if progress:
                from tqdm import tqdm
                self.bar = tqdm(total=config.total_steps, initial=self.num_timesteps,
                                unit="step", dynamic_ncols=True)

        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"]):
                if done and info.get("outcome"):
                    self.recent.append(info["outcome"])
                    del self.recent[:-50]
                    self.logger.record("outcome/safe_landing",
                                       float(info["outcome"] == "safe_landing"))
            n = self.num_timesteps
            if self.bar is not None:
                self.bar.update(n - self.bar.n)
                if n % 50 == 0:
                    rate = (n - self.n0) / max(1e-9, time.time() - self.t0)
                    safe = (sum(o == "safe_landing" for o in self.recent) / len(self.recent)
                            if self.recent else float("nan"))
                    self.bar.set_postfix(steps_per_s=f"{rate:.1f}",
                                         safe_last50=f"{safe:.0%}" if self.recent else "-")
            if n % config.eval_every == 0:
                self._validate(n)
            if n % config.checkpoint_every == 0:
                save_checkpoint(self.model, out, state)
            return True

        def _validate(self, n: int) -> None:
            agent = agent_for(self.model, config)
            result = evaluate(agent, episodes=config.eval_episodes, seed=config.eval_seed,
                              env_kwargs=dict(config.env))
            s = result.summary()
            row = dict(decisions=n, env_steps=n * config.action_repeat,
                       wall_s=state.get("wall_s", 0.0) + time.time() - self.t0,
                       safe_landing=s["safe_landing"], safe_low=s["safe_landing_ci95"][0],
                       safe_high=s["safe_landing_ci95"][1], mean_return=s["mean_return"])
            state.setdefault("curve", []).append(row)
            # every validated model is kept, so that a run's models can be compared on further
            # validation seeds (50 episodes tell 90 % from 98 % only roughly); ~7 MB each
            self.model.save(out / f"model_{n}.zip")
            self.logger.record("eval/safe_landing", s["safe_landing"])
            self.logger.record("eval/mean_return", s["mean_return"])
            best = state.get("best")
            if best is None or (s["safe_landing"], s["mean_return"]) > (best["safe_landing"], best["mean_return"]):
                state["best"] = row
                shutil.copyfile(out / f"model_{n}.zip", out / "best_model.zip")   # the same bytes
            write_curve(state["curve"], out / "curve.csv")
            if self.bar is not None:
                self.bar.write(f"validation at {n} decisions: safe {s['safe_landing']:.0%} "
                               f"[{s['safe_landing_ci95'][0]:.0%}, {s['safe_landing_ci95'][1]:.0%}], "
                               f"return {s['mean_return']:.0f}")

        def _on_training_end(self) -> None:
            state["wall_s"] = state.get("wall_s", 0.0) + time.time() - self.t0
            if self.bar is not None:
                self.bar.close()

    return Monitor()


def provenance() -> dict:
    """Where a run comes from: git commit (and whether the tree was dirty), env id, versions."""
    import platform
    import subprocess

    import mujoco
    import stable_baselines3

    from . import ENV_ID, __version__
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                                text=True, check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                    cwd=root, capture_output=True, text=True).stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        commit, dirty = None, None
    return dict(commit=commit, dirty=dirty, env_id=ENV_ID, alhat_mj=__version__,
                mujoco=mujoco.__version__, stable_baselines3=stable_baselines3.__version__,
                torch=th.__version__, python=platform.python_version())


def write_curve(rows: list[dict], path: Path) -> None:
    import csv
    if not rows:
        return
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def save_checkpoint(model, out: Path, state: dict) -> None:
    """Model, replay buffer and loop state, each written to a temporary name then renamed so a
    stop mid-write leaves the previous checkpoint intact."""
    tmp = out / "checkpoint.tmp.zip"
    model.save(tmp)
    tmp.replace(out / "checkpoint.zip")
    tmp_buf = out / "replay_buffer.tmp.pkl"
    model.save_replay_buffer(tmp_buf)
    tmp_buf.replace(out / "replay_buffer.pkl")
    state["num_timesteps"] = int(model.num_timesteps)
    (out / "state.tmp.json").write_text(json.dumps(state, indent=1, default=str))
    (out / "state.tmp.json").replace(out / "state.json")


def train(config: TrainConfig, out: str | Path, resume: bool = False, progress: bool = True):
    """Train (or, with ``resume``, continue the run in ``out``); returns the model.

    ``out`` receives: config.json, tensorboard/, checkpoint.zip + replay_buffer.pkl +
    state.json (every ``checkpoint_every`` decisions and at the end), model_N.zip (the model
    validated at N decisions, one per point of the curve), best_model.zip (best validation
    safe-landing rate, ties broken by mean return), curve.csv (validation curve),
    final_model.zip.
    """
    from stable_baselines3 import SAC

    out = Path(out)
    state: dict = {}
    env = make_train_env(config)
    env.reset(seed=config.seed)
    if resume:
        if not (out / "checkpoint.zip").is_file():
            raise ValueError(f"--resume: no checkpoint.zip in {out}")
        # keys a run predates take their defaults (runs of older versions still resume)
        saved = {**json.loads(json.dumps(TrainConfig().to_dict())),
                 **json.loads((out / "config.json").read_text())}
        wanted = json.loads(json.dumps(config.to_dict()))
        changed = sorted(k for k in set(saved) | set(wanted)
                         if k != "total_steps" and saved.get(k) != wanted.get(k))
        if changed:
            raise ValueError(f"--resume: the run in {out} was started with other values of "
                             f"{changed}; only total_steps (--steps) may change on resume")
        (out / "config.json").write_text(json.dumps(config.to_dict(), indent=1))
        state = json.loads((out / "state.json").read_text())
        th.set_num_threads(config.torch_threads)
        model = SAC.load(out / "checkpoint.zip", env=env, device="cpu",
                         custom_objects=dict(replay_buffer_class=ShiftAugmentedReplayBuffer))
        model.load_replay_buffer(out / "replay_buffer.pkl")     # demonstrations included
        state.setdefault("resumed", []).append(dict(at_decisions=int(model.num_timesteps),
                                                    provenance=provenance()))
    else:
        if (out / "checkpoint.zip").exists():
            raise ValueError(f"{out} already holds a run; use --resume or another --out")
        out.mkdir(parents=True, exist_ok=True)
        state["provenance"] = provenance()
        (out / "config.json").write_text(json.dumps(config.to_dict(), indent=1))
        model = build_model(config, env, tensorboard_log=str(out / "tensorboard"))
        if config.demo_policy:
            state["demonstrations"] = add_demonstrations(config, model, progress)
            if progress:
                d = state["demonstrations"]
                print(f"demonstrations: {d['episodes']} episodes of {d['policy']}, "
                      f"{d['transitions']} transitions, safe landings {d['safe_landing']:.0%}")
    if config.bc_weight > 0:                 # a hook on the optimizer: not saved, so set each time
        BehaviourCloning(model, config.bc_weight)
    remaining = config.total_steps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=_callbacks(config, out, state, progress),
                    reset_num_timesteps=False, tb_log_name="sac")
    import resource
    state["peak_rss_mb"] = max(state.get("peak_rss_mb", 0.0),
                               resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
    save_checkpoint(model, out, state)
    model.save(out / "final_model.zip")
    return model
