"""An ensemble policy: several trained frames-only agents fly one command, the mean of theirs.

``EnsembleAgent`` asks each of its members (``agent.SACAgent``s deciding every
``action_repeat`` env steps on frames of the same shape) for its deterministic brake command
at every decision and flies their mean, in the env's [0, 1]^2 brake box.  Every member is fed
every env frame and told the command actually flown (its view's memory and wind estimate
record it), so each decides on exactly the history it would have had if the ensemble's command
were its own.  The members see only their frames, so the ensemble is frames-only like them.

Why: an average of several independently trained (or differently trained) policies'
actions is the simplest ensemble of control policies; where the members err in different
episodes the mean can land where each alone does not (and where they disagree on the side to
turn, the mean may fly between them: it is measured, not assumed, ``training/EXPERIMENTS.md``,
session 21).  It costs one network forward pass per member per decision.

``TakeoverAgent`` is the same riding-along with another rule for the command: one member's
until a given decision, the other's from there (the takeover rescues of ``rescues``).

An ensemble policy is a folder holding ``ensemble.json``::

    {"members": ["../sac_default", "member_1"], "name": "ensemble"}

(``members``: two or more policy folders or run models as ``policies.load_policy`` takes them,
relative to the folder, none of them itself an ensemble or gated; optional ``name``).
``policies.load_policy`` loads it like any other policy, and ``policies.policy_camera`` gives
its members' camera (they must share one).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..checks import integer_parameter
from .gated import is_gated, read_spec

__all__ = ["ENSEMBLE_FILE", "EnsembleAgent", "TakeoverAgent", "load_ensemble", "is_ensemble",
           "ensemble_members"]

#: the file that makes a folder an ensemble policy
ENSEMBLE_FILE = "ensemble.json"


class EnsembleAgent:
    """The mean of ``members``' commands at every decision (module docstring)."""

    def __init__(self, members, name: str = "ensemble"):
        members = list(members)
        if len(members) < 2:
            raise ValueError(f"ensemble policy: members must hold at least two policies, got "
                             f"{len(members)}")
        for i, agent in enumerate(members):
            if not hasattr(agent, "decide"):
                raise ValueError(f"ensemble policy: member {i} must be a trained SAC policy, "
                                 f"got {getattr(agent, 'name', agent)!r}")
        first = members[0]
        for i, agent in enumerate(members[1:], start=1):
            if agent.action_repeat != first.action_repeat:
                raise ValueError(f"ensemble policy: member {i} decides every "
                                 f"{agent.action_repeat} env steps, member 0 every "
                                 f"{first.action_repeat} (action_repeat must match)")
            if agent.view.frame_space.shape != first.view.frame_space.shape:
                raise ValueError(f"ensemble policy: member {i} takes frames "
                                 f"{agent.view.frame_space.shape}, member 0 "
                                 f"{first.view.frame_space.shape}")
        self.members = members
        self.name = name
        self._action = None

    @property
    def action_repeat(self) -> int:
        return self.members[0].action_repeat

    def reset(self, env=None, repeat: int | None = None) -> None:
        """Forget the episode (every member's)."""
        for agent in self.members:
            agent.reset(env)
        self._action = None

    def act(self, obs, env=None) -> np.ndarray:
        obs = np.asarray(obs)
        due = [agent.observe(obs) for agent in self.members][0]
        if due:
            commands = np.stack([agent.decide(obs) for agent in self.members])
            self._action = self._combine(commands)
            for agent in self.members:
                agent.fly(self._action)
        return self._action

    def _combine(self, commands: np.ndarray) -> np.ndarray:
        """The command flown, from the members' (members, 2): their mean."""
        return np.clip(commands.mean(axis=0), 0.0, 1.0).astype(np.float32)


class TakeoverAgent(EnsembleAgent):
    """``first`` flies until its decision ``at`` (0-based), ``second`` from there on (a takeover
    rescue, ``rescues``).  As an ensemble's members, both are fed every env frame, both decide
    at every decision (a view updates its wind estimate when it is read) and both are told the
    command flown, so ``second`` takes over with the memory and wind estimate it would have had
    riding along."""

    def __init__(self, first, second, at: int, name: str = "takeover"):
        self.at = integer_parameter("takeover: at", at)   # a decision
        super().__init__([first, second], name=name)
        self._decisions = 0

    def reset(self, env=None, repeat: int | None = None) -> None:
        super().reset(env, repeat)
        self._decisions = 0

    def _combine(self, commands: np.ndarray) -> np.ndarray:
        """``first``'s command before decision ``at``, ``second``'s from it on."""
        chosen = commands[0 if self._decisions < self.at else 1]
        self._decisions += 1
        return np.asarray(chosen, dtype=np.float32)


def is_ensemble(folder) -> bool:
    """Whether ``folder`` is an ensemble policy's folder (it holds ``ensemble.json``)."""
    return (Path(folder) / ENSEMBLE_FILE).is_file()


def ensemble_members(folder) -> tuple[list[Path], dict]:
    """(the member paths, relative ones resolved against it, and the spec) of the ensemble
    policy folder ``folder``; a bad ``ensemble.json`` is a ``PolicyLoadError`` naming the
    field."""
    from .policies import PolicyLoadError
    folder = Path(folder)
    spec = read_spec(folder, ENSEMBLE_FILE, required=("members",), optional=("name",))
    members = spec["members"]
    if not isinstance(members, list) or len(members) < 2 or not all(
            isinstance(m, str) and m for m in members):
        raise PolicyLoadError(f"policy {folder}: {ENSEMBLE_FILE} members must be a list of "
                              f"two or more policy paths, got {members!r}")
    paths = [folder / m for m in members]
    for member, path in zip(members, paths):
        if is_ensemble(path) or is_gated(path):
            raise PolicyLoadError(f"policy {folder}: member {member!r} is itself an ensemble "
                                  f"or gated policy")
    return paths, spec


def load_ensemble(folder, env_kwargs: dict | None = None, device: str = "cpu") -> EnsembleAgent:
    """The ``EnsembleAgent`` of the ensemble policy folder ``folder`` (module docstring) for
    the env of task parameters ``env_kwargs``; a bad ``ensemble.json`` or member is a
    ``PolicyLoadError``."""
    from .policies import PolicyLoadError, load_policy
    folder = Path(folder)
    paths, spec = ensemble_members(folder)
    agents = [load_policy(path, env_kwargs, device=device) for path in paths]
    try:
        return EnsembleAgent(agents, name=str(spec.get("name", folder.name)))
    except (ValueError, TypeError) as exc:
        raise PolicyLoadError(f"policy {folder}: {exc}") from None
