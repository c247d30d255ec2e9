"""The policy file format: weights that cannot execute code, tied to the metadata they need.

A shipped policy folder holds

* ``policy.safetensors`` — every tensor of the SAC policy (actor, critics, target critics) in
  the safetensors format (a JSON header and raw little-endian arrays; loading it parses, it
  never unpickles).  Its header also records the training config and the observation layout
  the weights were saved with;
* ``metadata.json`` — what ``policies.ship_policy`` writes (config, provenance, validation),
  plus ``format``, ``weights`` (file name and SHA-256 of the weights file) and ``observation``
  (the layout below).

``read_policy`` rebuilds the network from this package's code (``networks.policy_class``) and
loads the tensors into it, after checking the hash (a changed or truncated file) and that the
metadata's config and observation layout are those in the weights' header (an edited
``metadata.json``: e.g. another ``action_repeat`` or ``history`` would fly the same weights
wrongly under the same name).  Every mismatch is a one-line ``ValueError``.

stable-baselines3 archives (``model.zip``, a training run's ``model_N.zip``) still load through
``agent.load_model``; they are cloudpickled and so trusted input only: load only the ones you
trained yourself.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

from ..atomic import atomic_write, atomic_write_text
from ..resources import WEIGHTS_FILE
from .config import TrainConfig
from .networks import policy_class, policy_kwargs
from .view import agent_view

__all__ = ["FORMAT", "WEIGHTS_FILE", "observation_layout", "write_policy", "read_policy",
           "sha256"]

#: the ``format`` field of a policy's metadata.json
FORMAT = "alhat-mj-policy/1"
#: the weights file of a policy folder
#: the env's brake box (``task.envs``): SAC's tanh output is rescaled into it
ACTION_SPACE = gym.spaces.Box(0.0, 1.0, (2,), np.float32)


def sha256(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def observation_layout(config: TrainConfig, space: gym.spaces.Box) -> dict:
    """What the network's input is: shape and dtype, the env frames it is made of (``space``),
    the frame history, pooling and action repeat of ``view.agent_view`` (and its wind-estimate
    planes, where it has them), and the action box."""
    view = agent_view(config, space)
    layout = dict(shape=list(view.observation_space.shape), dtype="uint8",
                  env_frames=list(space.shape), history=list(config.history), pool=config.pool,
                  action_repeat=config.action_repeat,
                  action_low=ACTION_SPACE.low.tolist(), action_high=ACTION_SPACE.high.tolist())
    if config.wind_estimate:        # only then: older policies' layouts stay what they were
        layout["wind_estimate"] = "2 planes in front of the frames (view.WindPlanes)"
    if config.ground_map:
        layout["ground_map"] = ("1 plane in front of the wind planes "
                                "(baselines.seen_ground.GroundMap)")
    if config.critic_wind:
        layout["critic_wind"] = ("2 planes in front of all, read by the critics only: the true "
                                 "wind in training, zeros when flown (view.TrueWindPlanes)")
    return layout


def write_policy(policy, config: TrainConfig, space: gym.spaces.Box, dest: Path,
                 metadata: dict) -> dict:
    """Write ``policy`` (an SB3 ``SACPolicy`` trained with ``config`` on env frames ``space``)
    and ``metadata`` into the folder ``dest``; returns the metadata written."""
    from safetensors.torch import save_file

    dest.mkdir(parents=True, exist_ok=True)
    layout = observation_layout(config, space)
    tensors = {k: v.detach().cpu().contiguous() for k, v in policy.state_dict().items()}
    header = dict(format=FORMAT, config=json.dumps(config.to_dict(), sort_keys=True),
                  observation=json.dumps(layout, sort_keys=True))
    atomic_write(dest / WEIGHTS_FILE, lambda p: save_file(tensors, str(p), metadata=header))
    meta = dict(metadata, config=config.to_dict(), format=FORMAT, observation=layout,
                weights=dict(file=WEIGHTS_FILE, sha256=sha256(dest / WEIGHTS_FILE)))
    atomic_write_text(dest / "metadata.json", json.dumps(meta, indent=1))
    return meta


def _header(path: Path) -> dict:
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as f:
        return f.metadata() or {}


def read_policy(folder: Path, meta: dict, config: TrainConfig, space: gym.spaces.Box):
    """The SB3 ``SACPolicy`` of the policy folder ``folder`` (metadata ``meta``, its config
    ``config``) for env frames ``space``, in evaluation mode; a ValueError names any mismatch
    between the weights, their hash and the metadata."""
    from safetensors.torch import load_file

    if meta.get("format") != FORMAT:
        raise ValueError(f"metadata format {meta.get('format')!r} is not {FORMAT!r}")
    weights = meta.get("weights") or {}
    path = folder / str(weights.get("file", WEIGHTS_FILE))
    if not path.is_file():
        raise ValueError(f"{path.name} is missing")
    if sha256(path) != weights.get("sha256"):
        raise ValueError(f"{path.name} does not match the sha256 in metadata.json (the file was "
                         f"changed or is corrupt)")
    try:
        header = _header(path)
        saved = TrainConfig.from_dict(json.loads(header["config"])).to_dict()
        saved_layout = json.loads(header["observation"])
    except Exception as exc:  # noqa: BLE001 - any unreadable header is one message
        raise ValueError(f"{path.name} has no readable header ({type(exc).__name__}: {exc})"
                         ) from None
    changed = sorted(k for k in saved if saved[k] != config.to_dict().get(k))
    if changed:
        raise ValueError(f"metadata.json's config differs from the one the weights were saved "
                         f"with in {changed}")
    if meta.get("observation") != saved_layout:
        raise ValueError(f"metadata.json's observation layout {meta.get('observation')} is not "
                         f"the one the weights were saved with, {saved_layout}")
    layout = observation_layout(config, space)
    if layout != saved_layout:
        raise ValueError(f"the env's frames give the layout {layout}, the weights were saved "
                         f"for {saved_layout}")
    view = agent_view(config, space)
    policy = policy_class(config)(view.observation_space, ACTION_SPACE, lambda _: 0.0,
                                  **policy_kwargs(config))
    try:
        policy.load_state_dict(load_file(str(path)), strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0]
        raise ValueError(f"{path.name} does not fit the network of its config: {first}") from None
    policy.set_training_mode(False)
    return policy
