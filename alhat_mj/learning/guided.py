"""A critic-guided policy: a trained SAC agent whose own critics choose among actions its actor
proposes, at every decision.

SAC trains two critics Q1, Q2(o, a) (the expected discounted return of command ``a`` after the
agent's observation ``o``) besides the actor pi(a | o), a tanh-squashed Gaussian (Haarnoja et
al. 2018, eqs. 5-7).  Flown deterministically, a SAC policy flies the squashed mean of pi.
``CriticGuidedAgent`` instead proposes that mean and ``samples`` draws from pi (in SAC's
[-1, 1]^2 action space, before the rescaling into the env's [0, 1]^2 brake box) and flies the
one the pessimistic value min(Q1, Q2) rates highest — the critic used as a one-step planner at
decision time, as QT-Opt (Kalashnikov et al. 2018) acts by maximising its learnt Q over sampled
actions.  The critics see only what the actor sees (the agent's frames, memory and wind
planes: this package's critics read no privileged numbers), so the guided policy is
frames-only like the agent.

The draws are seeded (``seed``; reset at every episode), so an episode is the same every time
it is flown.  With ``samples`` 0 the agent is the plain agent (the mean is the only proposal).
It costs one critic forward pass on ``samples + 1`` actions per decision.

A critic-guided policy is a folder holding ``guided.json``::

    {"policy": "../sac_default", "samples": 16, "seed": 0, "name": "sac_guided"}

(``policy``: a policy folder or run model as ``policies.load_policy`` takes it, relative to the
folder, not itself composite; ``samples``: an integer >= 0; optional ``seed`` (default 0) and
``name``).  ``policies.load_policy`` loads it like any other policy, and
``policies.policy_camera`` gives its policy's camera.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch as th

from ..checks import integer_parameter
from .agent import SACAgent

__all__ = ["GUIDED_FILE", "CriticGuidedAgent", "load_guided", "is_guided", "guided_policy"]

#: the file that makes a folder a critic-guided policy
GUIDED_FILE = "guided.json"


class CriticGuidedAgent(SACAgent):
    """``agent`` (an ``agent.SACAgent``) flying, at every decision, the best of its actor's
    mean and ``samples`` seeded draws by its critics' min(Q1, Q2) (module docstring)."""

    def __init__(self, agent: SACAgent, samples: int, seed: int = 0, name: str = "guided"):
        for field, value in (("samples", samples), ("seed", seed)):
            integer_parameter(f"critic-guided policy: {field}", value, 0)
        if not isinstance(agent, SACAgent) or not hasattr(agent.model, "critic"):
            raise ValueError(f"critic-guided policy: policy must be a trained SAC policy with "
                             f"its critics, got {getattr(agent, 'name', agent)!r}")
        if agent.view.truth is not None:
            raise ValueError("critic-guided policy: policy was trained with critic_wind = true: "
                             "its critics rate actions by the true wind, which a flying policy "
                             "does not have")
        super().__init__(agent.model, agent.view, name=name)
        self.samples = int(samples)
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)

    def reset(self, env=None, repeat: int | None = None) -> None:
        super().reset(env, repeat)
        self._rng = np.random.default_rng(self.seed)

    def decide(self, obs) -> np.ndarray:
        """The brakes in [0, 1]^2 of the proposal its critics rate highest."""
        policy = self.model
        seen = self.view.observation(np.asarray(obs))
        noise = self._rng.standard_normal((self.samples, 2))
        with th.no_grad():
            tensor, _ = policy.obs_to_tensor(seen)
            mean, log_std, _ = policy.actor.get_action_dist_params(tensor)
            noise = th.as_tensor(noise, dtype=mean.dtype, device=mean.device)
            proposals = th.tanh(th.cat([mean, mean + log_std.exp() * noise]))   # in [-1, 1]
            batch = tensor.expand(len(proposals), *tensor.shape[1:])
            value = th.min(th.cat(policy.critic(batch, proposals), dim=1), dim=1).values
            best = proposals[int(th.argmax(value))].cpu().numpy()
        return np.clip(np.asarray(policy.unscale_action(best), dtype=np.float32), 0.0, 1.0)


def is_guided(folder) -> bool:
    """Whether ``folder`` is a critic-guided policy's folder (it holds ``guided.json``)."""
    return (Path(folder) / GUIDED_FILE).is_file()


def guided_policy(folder) -> tuple[Path, dict]:
    """(the path of the policy it guides, its spec) of the critic-guided folder ``folder``; a
    bad ``guided.json`` is a ``PolicyLoadError`` naming the field."""
    from .gated import wrapped_policy
    return wrapped_policy(Path(folder), GUIDED_FILE, required=("samples",),
                          optional=("seed", "name"))


def load_guided(folder, env_kwargs: dict | None = None, device: str = "cpu") -> CriticGuidedAgent:
    """The ``CriticGuidedAgent`` of the folder ``folder`` (module docstring) for the env of
    task parameters ``env_kwargs``; a bad ``guided.json`` or policy is a ``PolicyLoadError``."""
    from .gated import load_wrapped
    return load_wrapped(folder, env_kwargs, device, guided_policy,
                        lambda agent, spec, name: CriticGuidedAgent(
                            agent, spec["samples"], spec.get("seed", 0), name=name))
