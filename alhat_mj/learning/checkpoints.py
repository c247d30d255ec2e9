"""Checkpoints that are one unit, and the lock of a run folder.

A checkpoint is a folder ``out/checkpoints/step_<N>/`` holding ``model.zip``,
``replay_buffer.pkl`` and ``state.json`` (the loop state: curve, best validation, demonstrations,
wall time, the training env's random state, and the SHA-256 of the other two files).  It is
written under a temporary name and renamed into place only when complete; then the pointer
``out/checkpoint.json`` is switched to it, ``out/state.json`` is refreshed, and checkpoints older
than the previous one are deleted — the previous stays until the next is complete.
``latest_checkpoint`` picks the newest complete one whose files match their hashes (a folder
named ``step_<N>`` exists only complete; the pointer says which one the run last finished, for
people and tools), so a kill at any point, or a damaged file, costs at most the work since the
previous checkpoint.  A checkpoint that cannot be written for want of disk space leaves nothing
behind; the run goes on (``monitors.CheckpointMonitor`` warns, and records it in the state), so
a full disk costs the checkpoint, not the training since the previous one.

The model and the replay buffer are stable-baselines3 files (pickled): they are the run's own
files, trusted input like any SB3 checkpoint — do not resume a run folder someone sent you.

``RunLock``: an exclusive ``flock`` on ``out/.lock`` (which records the holder's pid), taken for
the whole of a training run; a second run on the same folder is refused, naming that pid.  The
lock goes with the process that holds it, however it ends.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
from pathlib import Path

from ..atomic import atomic_write_text, fsync_file
from .policy_file import sha256

__all__ = ["save_checkpoint", "DISK_FULL", "latest_checkpoint", "restore_env_random",
           "env_random", "RunLock", "atomic_write_text", "remove_stale_temporaries", "CHECKPOINTS",
           "POINTER"]

#: the folder of a run's checkpoints, and the pointer to the newest
CHECKPOINTS, POINTER = "checkpoints", "checkpoint.json"
_FILES = ("model.zip", "replay_buffer.pkl")
#: the errnos of a write that failed for want of space (no space left, quota exceeded)
DISK_FULL = (errno.ENOSPC, errno.EDQUOT)
_KEEP = 2


def save_checkpoint(model, out: Path, state: dict) -> Path:
    """Write the checkpoint of ``model`` at its ``num_timesteps`` with ``state`` (updated with
    ``num_timesteps``); returns its folder."""
    n = int(model.num_timesteps)
    state["num_timesteps"] = n
    states = env_random(model)
    if states is not None:
        state.pop("env_random_state", None)            # the single-env form of earlier runs
        state["env_random_states"] = [[name, keys.tolist(), pos, has_gauss, gauss]
                                      for name, keys, pos, has_gauss, gauss in states]
    root = Path(out) / CHECKPOINTS
    root.mkdir(parents=True, exist_ok=True)
    final, tmp = root / f"step_{n}", root / f".step_{n}.{os.getpid()}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        model.save(tmp / "model.zip")
        model.save_replay_buffer(tmp / "replay_buffer.pkl")
        files = {name: sha256(tmp / name) for name in _FILES}
        (tmp / "state.json").write_text(json.dumps(dict(state, files=files), indent=1,
                                                   default=str))
        for name in (*_FILES, "state.json"):
            fsync_file(tmp / name)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)      # a full disk keeps no half checkpoint
        raise
    if final.exists():                     # saved again at the same step (the end of a run)
        old = root / f".old_step_{n}.{os.getpid()}"
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old)
    else:
        os.replace(tmp, final)
    atomic_write_text(Path(out) / POINTER, json.dumps({"latest": final.name}))
    atomic_write_text(Path(out) / "state.json", json.dumps(state, indent=1, default=str))
    for older in _complete(root)[_KEEP:]:
        shutil.rmtree(older, ignore_errors=True)
    return final


def env_random(model):
    """The random states (``numpy.random.RandomState.get_state()``, one per env of the vector
    env, in order) the training envs' tasks draw their episodes from, or None if the envs are
    not this package's (``view.AgentObservation.task_random``; works through subprocesses)."""
    try:
        return model.get_env().env_method("task_random")
    except AttributeError:
        return None


def restore_env_random(model, state: dict) -> bool:
    """Put the training envs' random states back to the checkpoint's, so that the next
    episodes continue their streams instead of replaying the first; False if none is saved
    (or the checkpoint has another number of envs)."""
    import numpy as np

    saved = state.get("env_random_states")
    if saved is None and state.get("env_random_state") is not None:
        saved = [state["env_random_state"]]          # a run of one env, before n_envs
    env = model.get_env()
    if saved is None or env_random(model) is None or len(saved) != env.num_envs:
        return False
    for i, (name, keys, pos, has_gauss, gauss) in enumerate(saved):
        env.env_method("set_task_random",
                       (name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, gauss),
                       indices=[i])
    return True


def remove_stale_temporaries(out: Path) -> list[str]:
    """Delete what an interrupted write left in the run folder ``out`` (half-written
    checkpoints and files under temporary names); call only while holding its lock.  Returns
    the names removed."""
    out = Path(out)
    stale = [p for p in (*out.glob(".*.tmp*"), *(out / CHECKPOINTS).glob(".*"))]
    for p in stale:
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    return sorted(p.name for p in stale)


def _complete(root: Path) -> list[Path]:
    """The checkpoint folders under ``root``, newest first."""
    found = []
    for p in root.glob("step_*"):
        try:
            found.append((int(p.name[len("step_"):]), p))
        except ValueError:
            continue
    return [p for _, p in sorted(found, reverse=True)]


def _verify(folder: Path) -> dict:
    state = json.loads((folder / "state.json").read_text())
    for name, digest in state.pop("files").items():
        if sha256(folder / name) != digest:
            raise ValueError(f"{name} does not match its sha256")
    return state


def latest_checkpoint(out: Path, report=print) -> tuple[Path, Path, dict]:
    """(model file, replay buffer file, state) of the newest complete checkpoint of the run in
    ``out``; a checkpoint that fails its check is skipped with a line to ``report``.  A run
    written before checkpoint folders (``checkpoint.zip`` beside ``state.json``) is its own
    single checkpoint."""
    out = Path(out)
    candidates = _complete(out / CHECKPOINTS)
    for folder in candidates:
        try:
            state = _verify(folder)
            return folder / "model.zip", folder / "replay_buffer.pkl", state
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            report(f"--resume: skipping the checkpoint {folder.name} ({exc})")
    if (out / "checkpoint.zip").is_file() and (out / "state.json").is_file():
        return (out / "checkpoint.zip", out / "replay_buffer.pkl",
                json.loads((out / "state.json").read_text()))
    raise ValueError(f"--resume: no complete checkpoint in {out}")


class RunLock:
    """An exclusive lock on the run folder ``out`` for the life of the ``with`` block."""

    def __init__(self, out: Path):
        self.path = Path(out) / ".lock"
        self._fd = None

    def __enter__(self) -> RunLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise ValueError(f"the run folder {self.path.parent} is in use by another training "
                             f"process (pid {holder}); wait for it or use another --out"
                             ) from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None
