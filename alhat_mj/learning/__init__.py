"""SAC from stacked frames (paper sections III.C and IV) with stable-baselines3.

The recipe (``config.TrainConfig``: its defaults are the base recipe):

* observation (``view``): the env's uint8 (4, 64, 64) frame stack, with the agent's memory of
  earlier frames (``history``) in front of it, average-pooled by ``pool`` (2 -> 32 x 32); each
  decision held for ``action_repeat`` env steps; no vehicle state, as in the paper; with
  ``wind_estimate`` (not in the base recipe; in the shipped policy's,
  ``training/configs/windy_shipped_teacher.toml``) also the agent's own frames-only wind
  estimate as two constant planes (``view.WindPlanes``);
* networks (``networks``): 3 convolutions -> LayerNorm + tanh bottleneck -> MLP heads, actor and
  critics each with their own encoder (``drq = false``) or the DrQ arrangement;
* replay (``replay``): random-shift augmentation, n-step returns, demonstrations in a buffer of
  their own sampled at ``demo_fraction`` of every batch, and a behaviour-cloning term of weight
  ``bc_weight`` on them (``demonstrations`` flies them with a frames-only baseline);
* fine-tuning: ``init_policy`` starts the networks from a saved policy's weights
  (``policies.init_from_policy``);
* the loop (``train``) with its monitors (``monitors``: progress, validation + best model,
  checkpoints) and ``--resume``;
* the trained model as a policy (``agent.SACAgent``), loading / shipping policies
  (``policies``), gated policies (``gated``: one policy until the frames-only wind estimate
  reaches a threshold, then another), ensembles (``ensemble``: the mean of several
  policies' commands) and critic-guided policies (``guided``: the proposal a policy's own
  critics rate highest).
"""

from .agent import SACAgent, agent_for, build_model
from .config import TrainConfig
from .policies import (
           SHIPPED_POLICY,
           PolicyLoadError,
           load_policy,
           policy_camera,
           policy_with_estimate,
           ship_policy,
)
from .train import train
from .view import agent_view, make_train_env

__all__ = ["TrainConfig", "train", "SACAgent", "agent_for", "build_model", "agent_view",
           "make_train_env", "load_policy", "policy_camera", "ship_policy", "policy_with_estimate",
           "PolicyLoadError", "SHIPPED_POLICY"]
