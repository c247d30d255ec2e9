"""The networks of the SAC agent: the frame encoder and the DrQ variant of the SAC policy.

Encoder (``FrameEncoder``): 3 convolutions (16-32-32 channels, the first two strided — the
paper's Fig. 4 "convolutions with pooling" made strided for speed, ``docs/platform.md``
"Gymnasium and stable-baselines3"), flattened, then Linear -> LayerNorm -> tanh to
``features_dim``; MLP heads ``net_arch`` for actor and critics end in the two brake outputs.
With ``drq`` (``DrQSACPolicy``) the encoder belongs to the critic and is trained by the critic
loss only, the actor sees detached features; otherwise (the base recipe) actor and critics
each train their own encoder (SB3's ``CnnPolicy`` with ``share_features_extractor=False``).
With ``critic_wind`` (``CriticWindSACPolicy``, asymmetric actor-critic, Pinto et al. 2018) the
critics' encoders read every input plane and the actor's drops the first two, the true wind
(``view.TrueWindPlanes``), so the actor acts on what the policy without them sees.
"""

from __future__ import annotations

import gymnasium as gym
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import CnnPolicy, SACPolicy

__all__ = ["FrameEncoder", "DrQSACPolicy", "CriticWindSACPolicy", "policy_kwargs",
           "policy_class"]


class FrameEncoder(BaseFeaturesExtractor):
    """3 convolutions (the first two strided) -> Linear -> LayerNorm -> tanh.

    ``channels``: output channels of the convolutions (3 x 3 kernels; strides 2, 2, 1);
    ``features_dim``: width of the bottleneck; ``drop``: how many leading input planes it
    ignores (the actor's with ``critic_wind``).  Input: uint8 frames (c, h, w), which SB3 has
    scaled to [0, 1]."""

    def __init__(self, observation_space: gym.spaces.Box, channels=(16, 32, 32),
                 features_dim: int = 50, drop: int = 0):
        super().__init__(observation_space, features_dim)
        self.drop = int(drop)
        c = observation_space.shape[0] - self.drop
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
        return self.head(self.convs(obs[:, self.drop:]))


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


class CriticWindSACPolicy(CnnPolicy):
    """SAC policy whose actor's encoder drops the leading ``TrueWindPlanes.PLANES`` input
    planes, which the critics' encoders read (``TrainConfig.critic_wind``)."""

    def make_actor(self, features_extractor=None):
        if features_extractor is None:
            from .view import TrueWindPlanes
            features_extractor = self.features_extractor_class(
                self.observation_space, drop=TrueWindPlanes.PLANES,
                **self.features_extractor_kwargs)
        return super().make_actor(features_extractor)


def policy_kwargs(config) -> dict:
    """SB3 ``policy_kwargs`` of a ``TrainConfig``: the encoder and the heads."""
    return dict(features_extractor_class=FrameEncoder,
                features_extractor_kwargs=dict(channels=tuple(config.channels),
                                               features_dim=config.features_dim),
                net_arch=list(config.net_arch), share_features_extractor=False,
                normalize_images=True)


def policy_class(config):
    """The SB3 policy class of a ``TrainConfig``: ``DrQSACPolicy``, ``CriticWindSACPolicy``
    or SB3's ``CnnPolicy``."""
    if config.drq:
        return DrQSACPolicy
    return CriticWindSACPolicy if config.critic_wind else CnnPolicy
