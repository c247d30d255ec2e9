"""A gain-scheduled policy: two trained frames-only agents and a frames-only switch between them.

``GatedAgent`` flies its ``calm`` agent until its own wind estimate first reaches ``threshold``
[m/s], then its ``windy`` agent for the rest of the episode (the switch latches: a windy agent
that has begun to hover into the wind is not handed back mid-plan).  The estimate is
``baselines.drift.DriftEstimate`` — the drift heuristic's, read from the ground's motion between
the latest (pooled) frames of its decisions and the commands flown — the same estimate that a
``TrainConfig.wind_estimate`` agent sees as its two extra planes, so nothing but the frames and
the vehicle's own commands reaches the switch: the gated policy is frames-only like its agents.
Both agents are fed every env frame and told every command flown, whichever of them chose it,
so the one switched to sees exactly the history it would have had flying alone.

This is gain scheduling on the estimated wind, the classical guidance answer to an operating
point that changes (here: calm air, where the shipped policy is best, and wind, where a student
shown its wind estimate is best; ``training/EXPERIMENTS.md``, sessions 14-15).

A gated policy is a folder holding ``gated.json``::

    {"calm": "../sac_default", "windy": "windy", "threshold": 1.0}

(``calm``, ``windy``: policy folders or run models as ``policies.load_policy`` takes them,
relative to the folder; ``threshold``: the switching wind speed [m/s], finite and >= 0;
optional ``name``).  ``policies.load_policy`` loads it like any other policy.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..baselines.base import unwrapped
from ..baselines.drift import DriftEstimate
from ..task.config import TaskConfig
from .view import pool_frames

__all__ = ["GATE_FILE", "GatedAgent", "load_gated", "is_gated", "read_spec", "wrapped_policy",
           "load_wrapped"]

#: the file that makes a folder a gated policy
GATE_FILE = "gated.json"


class GatedAgent:
    """``calm`` until the wind estimate first reaches ``threshold`` [m/s], then ``windy``
    (module docstring).  Both are ``agent.SACAgent``s deciding every ``action_repeat`` env
    steps on frames of the same shape.  After an episode, ``switched_at`` is the decision
    index at which it switched (None: it flew ``calm`` throughout) and ``peak`` the highest
    estimated wind speed [m/s] of the episode (``episode_info`` reports both)."""

    def __init__(self, calm, windy, threshold: float, name: str = "gated"):
        value = threshold
        try:
            threshold = float(threshold)
        except (TypeError, ValueError):
            threshold = math.nan
        if not math.isfinite(threshold) or threshold < 0:
            raise ValueError(f"gated policy: threshold must be a finite wind speed >= 0 m/s, "
                             f"got {value!r}")
        for field, agent in (("calm", calm), ("windy", windy)):
            if not hasattr(agent, "decide"):
                raise ValueError(f"gated policy: {field} must be a trained SAC policy, got "
                                 f"{getattr(agent, 'name', agent)!r}")
        if calm.action_repeat != windy.action_repeat:
            raise ValueError(f"gated policy: calm decides every {calm.action_repeat} env steps, "
                             f"windy every {windy.action_repeat} (action_repeat must match)")
        if calm.view.frame_space.shape != windy.view.frame_space.shape:
            raise ValueError(f"gated policy: calm takes frames {calm.view.frame_space.shape}, "
                             f"windy {windy.view.frame_space.shape}")
        self.calm, self.windy = calm, windy
        self.threshold = threshold
        self.name = name
        self.pool = windy.view.pool
        self.estimate = DriftEstimate()
        self.switched_at: int | None = None
        self.peak = 0.0
        self._decisions = 0
        self._action = None

    @property
    def action_repeat(self) -> int:
        return self.calm.action_repeat

    def reset(self, env=None, repeat: int | None = None) -> None:
        """Forget the episode (``env``: its task's camera and control step are the estimate's)."""
        self.calm.reset(env)
        self.windy.reset(env)
        task = getattr(unwrapped(env), "task", None)
        cfg = TaskConfig() if task is None else task.config
        self.estimate.reset(cfg, cfg.control_timestep * self.action_repeat)
        self.switched_at = None
        self.peak = 0.0
        self._decisions = 0

    def act(self, obs, env=None) -> np.ndarray:
        obs = np.asarray(obs)
        due = [agent.observe(obs) for agent in (self.calm, self.windy)][0]
        if due:
            self.estimate.update(pool_frames(obs[-1:], self.pool)[0])
            self.peak = max(self.peak, self.estimate.speed)
            if self.switched_at is None and self.estimate.speed >= self.threshold:
                self.switched_at = self._decisions
            expert, idle = ((self.calm, self.windy) if self.switched_at is None
                            else (self.windy, self.calm))
            if idle.view.wind is not None:  # its view's wind estimate takes the frame too
                idle.view.observation(obs)
            self._action = expert.decide(obs)
            for agent in (self.calm, self.windy):
                agent.fly(self._action)
            self.estimate.record(self._action)
            self._decisions += 1
        return self._action

    def episode_info(self) -> dict:
        """The episode's switch (decision index or None) and peak wind estimate [m/s]."""
        return {"switched_at": self.switched_at, "peak_estimate": round(self.peak, 4)}


def read_spec(folder: Path, file: str, required: tuple, optional: tuple) -> dict:
    """The JSON object in ``folder / file`` (a composite policy's spec: ``gated.json``,
    ``ensemble.json``, ``guided.json``) with exactly the fields ``required`` and some of
    ``optional``; anything else is a ``PolicyLoadError`` naming the file and the fields."""
    from .policies import PolicyLoadError
    try:
        spec = json.loads((folder / file).read_text())
    except (OSError, ValueError) as exc:
        raise PolicyLoadError(f"policy {folder}: {file} is unreadable ({exc})") from None
    if not isinstance(spec, dict):
        raise PolicyLoadError(f"policy {folder}: {file} must hold an object")
    unknown = sorted(set(spec) - set(required) - set(optional))
    missing = sorted(set(required) - set(spec))
    if unknown or missing:
        raise PolicyLoadError(f"policy {folder}: {file} has unknown field(s) {unknown} / "
                              f"lacks {missing} (fields: {', '.join(required + optional)})")
    return spec


def wrapped_policy(folder: Path, file: str, required: tuple, optional: tuple) -> tuple[Path, dict]:
    """(the path of the policy it wraps, resolved against ``folder``, and the spec) of a
    composite policy that wraps one policy (``guided.json``, ``limited.json``: a ``policy``
    field plus ``required`` and some of ``optional``, ``read_spec``); a ``policy`` that is not
    a path, or is itself composite (``policies.COMPOSITES``), is a ``PolicyLoadError``."""
    from .policies import COMPOSITES, PolicyLoadError
    spec = read_spec(folder, file, required=("policy",) + tuple(required),
                     optional=tuple(optional))
    if not isinstance(spec["policy"], str) or not spec["policy"]:
        raise PolicyLoadError(f"policy {folder}: {file} policy must be a policy path, "
                              f"got {spec['policy']!r}")
    path = folder / spec["policy"]
    if any(is_kind(path) for is_kind, _ in COMPOSITES):
        kinds = ", ".join(is_kind.__name__.removeprefix("is_") for is_kind, _ in COMPOSITES)
        raise PolicyLoadError(f"policy {folder}: policy {spec['policy']!r} is itself a "
                              f"composite policy ({kinds})")
    return path, spec


def load_wrapped(folder, env_kwargs: dict | None, device: str, spec_of, build):
    """The agent of a composite folder that wraps one policy: ``spec_of(folder)`` gives (the
    wrapped policy's path, the spec) (``wrapped_policy``), that policy is loaded for the env of
    task parameters ``env_kwargs`` on ``device``, and ``build(agent, spec, name)`` (name: the
    spec's, else the folder's) makes the agent; what it refuses is a ``PolicyLoadError``."""
    from .policies import PolicyLoadError, load_policy
    folder = Path(folder)
    path, spec = spec_of(folder)
    agent = load_policy(path, env_kwargs, device=device)
    try:
        return build(agent, spec, str(spec.get("name", folder.name)))
    except (ValueError, TypeError) as exc:
        raise PolicyLoadError(f"policy {folder}: {exc}") from None


def is_gated(folder) -> bool:
    """Whether ``folder`` is a gated policy's folder (it holds ``gated.json``)."""
    return (Path(folder) / GATE_FILE).is_file()


def load_gated(folder, env_kwargs: dict | None = None, device: str = "cpu") -> GatedAgent:
    """The ``GatedAgent`` of the gated policy folder ``folder`` (module docstring) for the env
    of task parameters ``env_kwargs``; a bad ``gated.json`` is a ``PolicyLoadError`` naming
    the field."""
    from .policies import PolicyLoadError, load_policy
    folder = Path(folder)
    spec = read_spec(folder, GATE_FILE, required=("calm", "windy", "threshold"),
                     optional=("name",))
    agents = {}
    for field in ("calm", "windy"):
        path = folder / str(spec[field])
        if is_gated(path):
            raise PolicyLoadError(f"policy {folder}: {field} {spec[field]!r} is itself gated")
        agents[field] = load_policy(path, env_kwargs, device=device)
    try:
        return GatedAgent(agents["calm"], agents["windy"], spec["threshold"],
                          name=str(spec.get("name", folder.name)))
    except (ValueError, TypeError) as exc:
        raise PolicyLoadError(f"policy {folder}: {exc}") from None
