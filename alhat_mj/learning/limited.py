"""A brake-limited policy: a trained SAC agent whose symmetric brake is capped.

The paper's eq. 8 splits the two brake deflections (0..1) into the differential one, delta_a =
delta_R - delta_L, which turns the canopy, and the symmetric one, delta_s = min(delta_L,
delta_R), which adds lift and drag (the same eq. 8's coefficients: C_L = ... + C_Lds delta_s,
C_D = ... + C_Dds delta_s; ``physics.aerodynamics``) and so slows and steepens the glide.
``BrakeLimitAgent`` flies its agent's command with delta_s capped at ``symmetric_max``: where
min(delta_L, delta_R) exceeds it, both brakes are lowered by the excess, so that delta_a — the
turn — is flown as commanded and only the deep symmetric part is cut.  ``differential_max``
(default 1: none) caps |delta_a| likewise, by lowering the deeper brake (session 32 measured
it; it is not the candidate's).  It reads nothing but the agent's own command, so the limited
policy is frames-only like the agent.

Why (``training/EXPERIMENTS.md``, session 32): in wind the shipped policy can hold both brakes
deep near the ground, hovering into the wind with the canopy pitching by +-20-30 deg, and some
of those descents end in a flip.  Measured: on 1600 fresh windy episodes a cap at 0.7 flew 20
flips against the shipped policy's 26 and as many hazard landings; +0.4 points in every air,
not enough to ship (p = 0.35 over 2400 wind episodes).  A cap of 1 is the agent itself.  This
is flight-envelope protection at the command, the way an autopilot limits its commands rather
than retraining its guidance.

A brake-limited policy is a folder holding ``limited.json``::

    {"policy": "../sac_default", "symmetric_max": 0.7, "name": "sac_limited"}

(``policy``: a policy folder or run model as ``policies.load_policy`` takes it, relative to the
folder, not itself composite; ``symmetric_max``: the cap on delta_s, in (0, 1]; optional
``differential_max``, the cap on |delta_a|, in (0, 1], and ``name``).  ``policies.load_policy``
loads it like any other policy, and ``policies.policy_camera`` gives its policy's camera.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..checks import finite_parameter
from .agent import SACAgent

__all__ = ["LIMIT_FILE", "BrakeLimitAgent", "limit_symmetric", "limit_differential", "load_limited",
           "is_limited",
           "limited_policy"]

#: the file that makes a folder a brake-limited policy
LIMIT_FILE = "limited.json"


def limit_symmetric(brakes, symmetric_max: float) -> np.ndarray:
    """(left, right) brakes in [0, 1] with delta_s = min(left, right) at most
    ``symmetric_max``: both lowered by the excess, delta_a = right - left unchanged."""
    brakes = np.asarray(brakes, dtype=np.float32)
    excess = float(brakes.min()) - symmetric_max
    return brakes - np.float32(excess) if excess > 0 else brakes


def limit_differential(brakes, differential_max: float) -> np.ndarray:
    """(left, right) brakes in [0, 1] with |delta_a| = |right - left| at most
    ``differential_max``: the deeper brake lowered by the excess."""
    brakes = np.array(brakes, dtype=np.float32)
    deeper = int(np.argmax(brakes))
    excess = abs(float(brakes[1] - brakes[0])) - differential_max
    if excess > 0:
        brakes[deeper] -= np.float32(excess)
    return brakes


def _cap(key: str, value) -> float:
    """A cap on a brake deflection: finite, in (0, 1], else a ValueError naming ``key``."""
    cap = finite_parameter(f"brake-limited policy: {key}", value, positive=True)
    if cap > 1.0:
        raise ValueError(f"brake-limited policy: {key} must be in (0, 1], got {value!r}")
    return cap


class BrakeLimitAgent(SACAgent):
    """``agent`` (an ``agent.SACAgent``) flying its commands with delta_s capped at
    ``symmetric_max`` and |delta_a| at ``differential_max`` (module docstring); its view is
    told the command flown."""

    def __init__(self, agent: SACAgent, symmetric_max: float, differential_max: float = 1.0,
                 name: str = "limited"):
        caps = _cap("symmetric_max", symmetric_max), _cap("differential_max", differential_max)
        if not isinstance(agent, SACAgent):
            raise ValueError(f"brake-limited policy: policy must be a trained SAC policy, got "
                             f"{getattr(agent, 'name', agent)!r}")
        super().__init__(agent.model, agent.view, name=name)
        self.agent = agent
        self.symmetric_max, self.differential_max = caps

    def reset(self, env=None, repeat: int | None = None) -> None:
        super().reset(env, repeat)
        self.agent.reset(env, repeat)

    def decide(self, obs) -> np.ndarray:
        """The agent's brakes in [0, 1]^2 with delta_s, then |delta_a|, capped."""
        brakes = limit_symmetric(self.agent.decide(obs), self.symmetric_max)
        if self.differential_max < 1.0:
            brakes = limit_differential(brakes, self.differential_max)
        return brakes


def is_limited(folder) -> bool:
    """Whether ``folder`` is a brake-limited policy's folder (it holds ``limited.json``)."""
    return (Path(folder) / LIMIT_FILE).is_file()


def limited_policy(folder) -> tuple[Path, dict]:
    """(the path of the policy it limits, its spec) of the brake-limited folder ``folder``; a
    bad ``limited.json`` is a ``PolicyLoadError`` naming the field."""
    from .gated import wrapped_policy
    return wrapped_policy(Path(folder), LIMIT_FILE, required=("symmetric_max",),
                          optional=("differential_max", "name"))


def load_limited(folder, env_kwargs: dict | None = None, device: str = "cpu") -> BrakeLimitAgent:
    """The ``BrakeLimitAgent`` of the folder ``folder`` (module docstring) for the env of task
    parameters ``env_kwargs``; a bad ``limited.json`` or policy is a ``PolicyLoadError``."""
    from .gated import load_wrapped
    return load_wrapped(folder, env_kwargs, device, limited_policy,
                        lambda agent, spec, name: BrakeLimitAgent(
                            agent, spec["symmetric_max"], spec.get("differential_max", 1.0),
                            name=name))
