"""The replay buffer of the recipe and the behaviour-cloning term of its actor loss.

* Random-shift augmentation of sampled observations and next observations (pad ``shift`` px by
  edge replication, random crop back; DrQ, Kostrikov et al. 2020) on top of
  stable-baselines3's n-step returns (``ShiftAugmentedReplayBuffer``).
* Demonstrations kept in their own buffer that is never overwritten; every sampled batch takes
  the fraction ``demo_fraction`` from it (symmetric sampling as in RLPD, Ball et al. 2023; the
  demonstration buffer of SACfD / DDPGfD, Vecerik et al. 2017).
* Optionally, the ``auxiliary.touchdown_geometry`` labels of every stored observation, taken
  from the step's info (``keep_geometry``), for the auxiliary loss of ``auxiliary.GeometryLoss``.
* The behaviour-cloning term (``BehaviourCloning``): the actor loss of every update gains
  ``bc_weight * mean|Q| * mean((mu(s) - a)^2)`` over the batch's demonstration rows, mu the
  actor's deterministic action and a the teacher's (both in the [-1, 1] box), mean|Q| the
  critic's mean magnitude there — the normalisation of TD3+BC (Fujimoto & Gu 2021; their
  alpha = 2.5 is bc_weight = 0.4).  Added through a step pre-hook on the actor's optimizer, so
  stable-baselines3's SAC update runs unchanged.
"""

from __future__ import annotations

import numpy as np
import torch as th
from stable_baselines3.common.buffers import NStepReplayBuffer

from .auxiliary import GEOMETRY_KEY, N_LABELS

__all__ = ["ShiftAugmentedReplayBuffer", "BehaviourCloning", "buffer_kwargs"]


class ShiftAugmentedReplayBuffer(NStepReplayBuffer):
    """Random-shift augmentation (pad ``shift`` px by edge replication, random crop) of the
    sampled observations and next observations (DrQ; Kostrikov et al. 2020), on top of
    stable-baselines3's n-step returns; optionally a fraction of every batch from a separate
    demonstration buffer (``attach_demonstrations``)."""

    #: class defaults, so that buffers pickled before these existed load: the labels kept
    #: (``keep_geometry``), the last batch's, and the auxiliary head (``auxiliary.GeometryLoss``)
    geometry: np.ndarray | None = None
    _sampled = None
    geometry_head = geometry_optimizer = None

    def __init__(self, *args, shift: int = 2, **kwargs):
        super().__init__(*args, **kwargs)
        self.shift = shift
        self.demos: NStepReplayBuffer | None = None
        self.demo_fraction = 0.0

    def keep_geometry(self) -> None:
        """Keep the ``auxiliary.touchdown_geometry`` labels of every observation stored from now
        on (``info[auxiliary.GEOMETRY_KEY]`` of its step: ``auxiliary.GeometryLabels``), and
        put those of each batch's own rows in ``last_geometry``."""
        if self.geometry is None:
            self.geometry = np.zeros((self.buffer_size, self.n_envs, N_LABELS), np.float32)

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        if self.geometry is not None:
            try:
                self.geometry[self.pos] = [info[GEOMETRY_KEY] for info in infos]
            except KeyError:
                raise ValueError(f"the replay buffer keeps touchdown-geometry labels, but a "
                                 f"step's info has no {GEOMETRY_KEY!r} (the training env "
                                 f"needs the auxiliary.GeometryLabels wrapper)") from None
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds, env=None):
        if self.geometry is not None:      # the env indices NStepReplayBuffer will draw
            state = np.random.get_state()
            env_indices = np.random.randint(0, self.n_envs, size=batch_inds.shape)
            np.random.set_state(state)
            self._sampled = self.geometry[batch_inds, env_indices]
        return super()._get_samples(batch_inds, env)

    def attach_demonstrations(self, demos: NStepReplayBuffer, fraction: float) -> None:
        """Draw ``fraction`` of every batch from ``demos`` (kept apart: never overwritten)."""
        if not 0 <= fraction < 1:
            raise ValueError(f"demo_fraction must be in [0, 1), got {fraction!r}")
        self.demos, self.demo_fraction = demos, float(fraction)

    def _augment(self, x: th.Tensor) -> th.Tensor:
        """Every image shifted by its own random offset in [-shift, shift]^2 pixels."""
        if self.shift == 0:
            return x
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
        demos = self.demos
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
        #: the own rows of the last batch (observations, actions, geometry labels), for
        #: auxiliary.GeometryLoss
        n_own = batch_size - n_demo
        self.last_geometry = None if self.geometry is None or n_own == 0 else (
            batch.observations[:n_own], batch.actions[:n_own], self.to_torch(self._sampled))
        return batch

    def __getstate__(self):
        state = dict(self.__dict__)
        state.pop("last_demo", None)          # batches, not part of the buffer
        state.pop("last_geometry", None)
        state["_sampled"] = None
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



def buffer_kwargs(config) -> dict:
    """SB3 ``replay_buffer_kwargs`` of a ``TrainConfig``."""
    return dict(shift=config.shift, n_steps=config.n_steps, gamma=config.gamma)
