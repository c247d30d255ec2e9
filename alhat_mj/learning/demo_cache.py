"""Demonstrations kept across runs: ``alhat train --demo-cache DIR``.

Candidates of one recipe that differ only in how they learn (a behaviour-cloning weight, a
batch size, the decisions trained) fly the same demonstration episodes: the same seeds,
teachers, task and view give the same transitions (``demonstrations``: each episode is its own
seed, every teacher starts each afresh).  On the shipped recipe that is 13-18 min of 600
episodes per candidate.  A cache keeps a finished collection's parts (``part_NNNN.npz``) under
a key of everything they depend on, and a run whose key is there takes them instead of flying:

* every ``TrainConfig`` field but those only the learning reads (``LEARNING_ONLY``: the
  networks, the optimisation, the batch mix, validation and checkpoints, the starting
  weights) — a field added later is part of the key until it is listed there;
* the files of each teacher that is a saved policy (``resources.policy_files_digest``), so a
  policy retrained under the same name misses the cache;
* the code that flies them: every source file of the package's physics, task, baselines and
  learning subpackages and of the MJCF models (``code_digest``), so an edit there misses it,
  and the versions of MuJoCo, NumPy and torch.

An entry is ``DIR/<first 16 hex of the key's SHA-256>/``: the parts and ``key.json`` (the key,
which run flew them and when), written last, so an entry without it is unfinished and ignored.
The parts are hard links where the file system allows (else copies; either through
``atomic_write``): a run deleting its own parts after its first checkpoint leaves the cache's
intact.  The key is taken once, before the episodes are flown, and stored with them.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from pathlib import Path

from ..atomic import atomic_write, atomic_write_text
from ..resources import MODELS, files_digest, policy_files_digest, policy_path
from .demonstrations import parts_summary, saved_parts

__all__ = ["LEARNING_ONLY", "demonstration_key", "code_digest", "take_from_cache",
           "keep_in_cache"]

#: the TrainConfig fields that the demonstration episodes do not depend on
LEARNING_ONLY = frozenset({
    "total_steps", "buffer_size", "batch_size", "learning_rate", "gamma", "tau", "train_freq",
    "gradient_steps", "learning_starts", "n_steps", "ent_coef", "channels", "features_dim",
    "net_arch", "shift", "drq", "torch_threads", "device", "n_envs", "eval_every",
    "eval_episodes", "eval_seed", "checkpoint_every", "demo_fraction", "bc_weight",
    "init_policy",
    "demo_rescues", "demo_rescues_bc"})   # flown after the parts, not into them (rescues)
_CODE = ("physics", "task", "baselines", "learning")
_SOURCES = (".py", ".c", ".h", ".xml")
_KEY_FILE = "key.json"


def code_digest() -> str:
    """SHA-256 over the path and bytes of each source file (``_SOURCES``: Python, C, MJCF)
    under the package's physics, task, baselines and learning folders and under ``MODELS``
    (what a build or a run writes there, e.g. compiled caches, is left out)."""
    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for root in [package / name for name in _CODE] + [MODELS]:
        for f in sorted(f for f in root.rglob("*") if f.is_file() and f.suffix in _SOURCES):
            digest.update(f"{root.name}/{f.relative_to(root)}\0{files_digest([f])}\0".encode())
    return digest.hexdigest()


def demonstration_key(config) -> dict:
    """What ``config``'s demonstrations depend on (module docstring) as plain JSON."""
    from ..baselines import BASELINES
    fields = {k: v for k, v in config.to_dict().items() if k not in LEARNING_ONLY}
    teachers = {name: policy_files_digest(policy_path(name))
                for name in (config.demo_policy, config.demo_policy_calm)
                if name and name not in BASELINES}
    import mujoco
    import numpy
    import torch
    versions = dict(mujoco=mujoco.__version__, numpy=numpy.__version__, torch=torch.__version__)
    return json.loads(json.dumps(dict(config=fields, teachers=teachers, code=code_digest(),
                                      versions=versions)))


def _entry(cache: Path, key: dict) -> Path:
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()
    return Path(cache) / digest[:16]


def _link_or_copy(source: Path, target: Path) -> None:
    """``source`` at ``target`` through ``atomic_write``: a hard link, else a copy."""
    def place(tmp):
        try:
            os.link(source, tmp)
        except OSError:
            shutil.copyfile(source, tmp)
    atomic_write(target, place)


def _finished(entry: Path, key: dict, episodes: int) -> dict | None:
    """The record (``key.json``) of the cache entry ``entry`` if it is finished, of ``key``,
    with all ``episodes``; else None."""
    if not (entry / _KEY_FILE).is_file():
        return None
    record = json.loads((entry / _KEY_FILE).read_text())
    return record if record.get("key") == key and parts_summary(entry)[0] == episodes else None


def take_from_cache(config, key: dict, cache: str | Path, parts: Path) -> dict | None:
    """The cached collection of ``config``'s demonstrations (``key``: its
    ``demonstration_key``) placed in the run's (empty) folder ``parts``; what the entry says
    about it (``key.json``), or None where the cache has none (nothing placed)."""
    entry = _entry(Path(cache), key)
    record = None if saved_parts(parts) else _finished(entry, key, config.demo_episodes)
    if record is None:
        return None
    parts.mkdir(parents=True, exist_ok=True)
    for source in saved_parts(entry):
        _link_or_copy(source, parts / source.name)
    return dict(record, entry=str(entry))


def keep_in_cache(config, key: dict, cache: str | Path, parts: Path, run: Path) -> Path | None:
    """The run's finished collection in ``parts`` kept in ``cache`` under ``key`` (``config``'s
    ``demonstration_key``, taken before they were flown); the entry's folder, or None where
    an entry holds it already or the collection is not finished."""
    entry = _entry(Path(cache), key)
    if (parts_summary(parts)[0] != config.demo_episodes
            or _finished(entry, key, config.demo_episodes)):
        return None
    (entry / _KEY_FILE).unlink(missing_ok=True)      # an entry being (re)written: unfinished
    entry.mkdir(parents=True, exist_ok=True)
    for source in saved_parts(parts):
        _link_or_copy(source, entry / source.name)
    atomic_write_text(entry / _KEY_FILE, json.dumps(dict(
        key=key, flown_by=str(Path(run).resolve()), written=time.strftime("%Y-%m-%d %H:%M:%S"),
        episodes=config.demo_episodes), indent=1))
    return entry
