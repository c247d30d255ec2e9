"""The SAC agent: the stable-baselines3 model of a ``TrainConfig`` (``build_model``,
``load_model``) and the trained model acting as a policy (``SACAgent``, the baselines'
protocol) through the same ``view.AgentView`` as in training.

Actions: the SB3 model acts in the env's [0, 1]^2 brake box (SAC's tanh-squashed [-1, 1]
rescaled); the agent sees only the frames, never the vehicle state.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th

from ..baselines.base import unwrapped
from .networks import policy_class, policy_kwargs
from .replay import ShiftAugmentedReplayBuffer, buffer_kwargs
from .view import AgentView, agent_view

__all__ = ["SACAgent", "agent_for", "build_model", "load_model", "resolve_device",
           "INFERENCE_THREADS"]

#: torch threads for acting: one 1 x 8 x 32 x 32 forward pass took ~29 ms with torch's default
#: thread count while another process ran on this 2-core machine, ~1 ms with one thread
#: (``docs/platform.md``); an agent lowers torch's thread count to this when it is higher
INFERENCE_THREADS = 1


class SACAgent:
    """A trained SAC policy acting in the default env: ``view`` (an ``AgentView``) keeps the
    earlier frames, pools the frame stack and holds each decision for ``action_repeat`` env
    steps, exactly as in training (``act`` must be called every env step, as ``evaluate``
    does).  ``model``: anything with SB3's ``predict`` (a ``SACPolicy`` or a ``SAC`` model).
    Creating an agent lowers torch's thread count to ``INFERENCE_THREADS`` if it is higher."""

    def __init__(self, model, view: AgentView, name: str = "sac"):
        if th.get_num_threads() > INFERENCE_THREADS:
            th.set_num_threads(INFERENCE_THREADS)
        self.model = model
        self.view = view
        self.name = name
        self._count = 0
        self._action = None

    def wrap(self, env: gym.Env) -> gym.Env:
        """``env`` (the registered env, or one made with the same task parameters) as the
        network sees it: ``view.AgentObservation`` with a fresh copy of this agent's view, so
        that stock stable-baselines3 code works on it::

            camera = policy_camera()          # the camera it was trained with
            agent = load_policy(None, camera)
            env = agent.wrap(gym.make("alhat_mj/ParafoilALHAT-v0", **camera))
            obs, _ = env.reset(seed=1000)
            action, _ = agent.model.predict(obs, deterministic=True)   # brakes in [0, 1]
            obs, reward, terminated, truncated, info = env.step(action)  # held 0.2 s
        """
        import copy

        from .view import AgentObservation
        view = copy.deepcopy(self.view)
        if tuple(env.observation_space.shape) != tuple(view.frame_space.shape):
            raise ValueError(f"wrap: the env gives observations of shape "
                             f"{tuple(env.observation_space.shape)}, the agent was trained on "
                             f"{tuple(view.frame_space.shape)}")
        return AgentObservation(env, view)

    @property
    def action_repeat(self) -> int:
        """Env steps each decision holds."""
        return self.view.action_repeat

    def reset(self, env=None, repeat: int | None = None) -> None:
        """Forget the episode; ``env``'s task (its camera) is given to the view's wind
        estimate, if it has one (``repeat`` is not read: the view counts)."""
        self._count = 0
        self._action = None
        task = getattr(unwrapped(env), "task", None)
        if task is not None:
            self.view.set_task(task.config)

    def act(self, obs, env=None) -> np.ndarray:
        if self.observe(obs):
            self.fly(self.decide(obs))
        return self._action

    def observe(self, obs) -> bool:
        """Take an env step's frame stack into the view; True where a decision is due (``act``
        is ``observe``, then ``fly(decide(obs))`` where due; a ``gated.GatedAgent`` calls the
        three itself, so that its agents' views all record the command actually flown)."""
        obs = np.asarray(obs)
        if self._count == 0:
            self.view.reset(obs)
        else:
            self.view.push(obs)
        due = self._count % self.view.action_repeat == 0
        self._count += 1
        return due

    def decide(self, obs) -> np.ndarray:
        """The network's brakes in [0, 1]^2 for the view of the latest frame stack ``obs``."""
        action, _ = self.model.predict(self.view.observation(np.asarray(obs)),
                                       deterministic=True)
        return np.clip(np.asarray(action, dtype=np.float32), 0.0, 1.0)

    def fly(self, action) -> None:
        """Hold ``action`` until the next decision and tell the view it was flown."""
        self._action = np.asarray(action, dtype=np.float32)
        self.view.record(self._action)


def agent_for(model, config, name: str = "sac", space: gym.spaces.Box | None = None) -> SACAgent:
    """``model`` acting as trained with ``config`` (a ``TrainConfig``) on env frames from
    ``space`` (default: those of ``config.env``)."""
    return SACAgent(model, agent_view(config, space), name=name)


def resolve_device(name: str) -> str:
    """The torch device of ``TrainConfig.device``: "auto" is "cuda" where torch sees a GPU,
    else "cpu"; "cuda"/"cuda:N" without one is a ValueError saying so."""
    if name == "auto":
        return "cuda" if th.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not th.cuda.is_available():
        raise ValueError(f"training parameter device is {name!r}, but torch {th.__version__} "
                         f"sees no CUDA GPU (use \"auto\" or \"cpu\")")
    return name


def build_model(config, env: gym.Env, tensorboard_log: str | None = None):
    """A new stable-baselines3 SAC model for ``config`` on ``env`` (a gymnasium env or an SB3
    vector env of ``config.n_envs`` envs, ``view.make_train_env``)."""
    from stable_baselines3 import SAC
    th.set_num_threads(config.torch_threads)
    model = SAC(
        policy_class(config), env,
        learning_rate=config.learning_rate, buffer_size=config.buffer_size,
        learning_starts=config.learning_starts, batch_size=config.batch_size, tau=config.tau,
        gamma=config.gamma, train_freq=config.train_freq,
        gradient_steps=config.gradient_steps * config.n_envs, ent_coef=config.ent_coef,
        replay_buffer_class=ShiftAugmentedReplayBuffer, replay_buffer_kwargs=buffer_kwargs(config),
        policy_kwargs=policy_kwargs(config), tensorboard_log=tensorboard_log, seed=config.seed,
        device=resolve_device(config.device), verbose=0)
    if config.geometry_weight > 0:           # labels for the auxiliary loss (learning.auxiliary)
        model.replay_buffer.keep_geometry()
    return model


def load_model(path: str | Path, config, env: gym.Env | None = None, device: str | None = None):
    """A saved SAC model (``model.save``) trained with ``config``, on ``device`` (default:
    ``config.device``).  The entries of the archive
    that name this package's classes (policy and buffer settings) are rebuilt from ``config``
    instead of being unpickled, so a model saved under an earlier module layout still loads.
    The archive's other entries are cloudpickled: trusted input only (your own runs); shipped
    policies use ``policy_file`` instead."""
    from stable_baselines3 import SAC
    custom = dict(policy_class=policy_class(config), policy_kwargs=policy_kwargs(config),
                  replay_buffer_class=ShiftAugmentedReplayBuffer,
                  replay_buffer_kwargs=buffer_kwargs(config),
                  gradient_steps=config.gradient_steps * config.n_envs)
    return SAC.load(path, env=env, device=resolve_device(device or config.device),
                    custom_objects=custom)
