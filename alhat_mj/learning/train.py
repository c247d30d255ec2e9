"""The training loop: ``train(config, out)`` runs (or, with ``resume``, continues) a SAC run in
the folder ``out``.

``out`` receives: config.json, tensorboard/, checkpoints/step_N/ (model, replay buffer and
loop state as one unit, every ``checkpoint_every`` decisions, at the end, and at 0 decisions
once the demonstrations are collected (they take minutes to tens of minutes; while they are,
demonstrations/part_N.npz hold them 25 episodes at a time, and a run stopped then takes them
up where they stopped on ``--resume``, ``demonstrations``), with the pointer
checkpoint.json and a copy of the newest state.json; ``checkpoints``), model_N.zip (the model
validated at N decisions, one per point of the curve), best_model.zip (best validation
safe-landing rate, ties broken by mean return), curve.csv (validation curve), final_model.zip.
``state.json`` also records where the run comes from (``provenance``), its demonstrations, wall
time and peak memory.  A run holds the folder's lock (``checkpoints.RunLock``) while it runs.

Resuming takes the newest complete checkpoint; the validation files follow it (curve.csv
rewritten from its curve, best_model.zip its best, models validated after it removed), the
episode it interrupted ends in the replay buffer as a truncation (so n-step returns do not run
into the next episode), and the training env's random stream continues where it was.
"""

from __future__ import annotations

import json
import resource
import shutil
import time
from pathlib import Path

import numpy as np
import torch as th

from ..atomic import atomic_write, atomic_write_text
from .agent import build_model, load_model
from .auxiliary import GeometryLoss
from .checkpoints import (
    CHECKPOINTS,
    RunLock,
    latest_checkpoint,
    remove_stale_temporaries,
    restore_env_random,
    save_checkpoint,
)
from .config import TrainConfig
from .demo_cache import demonstration_key, keep_in_cache, take_from_cache
from .demonstrations import add_demonstrations, parts_summary
from .monitors import checkpoint_or_warn, training_monitors, write_curve
from .policies import init_from_policy
from .replay import BehaviourCloning
from .view import make_train_vec_env

__all__ = ["train", "provenance", "RESUME_MAY_CHANGE"]

#: the config fields a resumed run may change: its length (--steps) and where it computes
RESUME_MAY_CHANGE = ("total_steps", "device")
#: the folder of a run's demonstrations while they are collected (``demonstrations``)
DEMONSTRATIONS = "demonstrations"


def provenance() -> dict:
    """Where a run comes from: git commit (and whether the tree was dirty), env id, versions."""
    import platform
    import subprocess

    import mujoco
    import stable_baselines3

    from .. import __version__
    from ..task import ENV_ID
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                                text=True, check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                    cwd=root, capture_output=True, text=True).stdout.strip())
    except (OSError, subprocess.CalledProcessError):
        commit, dirty = None, None
    return dict(commit=commit, dirty=dirty, env_id=ENV_ID, alhat_mj=__version__,
                mujoco=mujoco.__version__, stable_baselines3=stable_baselines3.__version__,
                torch=th.__version__, python=platform.python_version())


def _demonstrations(config: TrainConfig, model, out: Path, progress: bool, demo_cache) -> dict:
    """``add_demonstrations`` into the run's parts folder, taken from the cache ``demo_cache``
    (``demo_cache``, a folder or None) where it holds them, else kept there once flown."""
    parts = out / DEMONSTRATIONS
    key = demonstration_key(config) if demo_cache else None      # of what will fly them
    cached = take_from_cache(config, key, demo_cache, parts) if demo_cache else None
    d = add_demonstrations(config, model, progress, parts=parts)
    if cached:
        d.pop("taken_up", None)
        d["from_cache"] = {k: cached[k] for k in ("entry", "flown_by", "written")}
        if progress:
            print(f"demonstrations taken from the cache: {cached['entry']} (flown by "
                  f"{cached['flown_by']}, {cached['written']})")
    elif demo_cache:
        entry = keep_in_cache(config, key, demo_cache, parts, out)
        if entry and progress:
            print(f"demonstrations kept in the cache: {entry}")
    return d


def _start(config: TrainConfig, out: Path, env, progress: bool, taking_up: bool = False,
           demo_cache=None):
    """A new run in ``out``: config.json, the model, its demonstrations; (model, state).
    ``taking_up``: the run in ``out`` stopped before its first checkpoint (``--resume``): the
    same start, the demonstration episodes saved in ``out/demonstrations/`` not flown again.
    ``demo_cache``: a folder of demonstrations kept across runs (``demo_cache``), or None."""
    if (out / "checkpoint.zip").exists() or (out / CHECKPOINTS).exists():
        raise ValueError(f"{out} already holds a run; use --resume or another --out")
    flown, _ = parts_summary(out / DEMONSTRATIONS)
    if flown and not taking_up:
        raise ValueError(f"{out} holds a run stopped during its demonstrations ({flown} "
                         f"episodes flown); use --resume or another --out")
    if taking_up and not flown and progress:
        print(f"--resume: the run in {out} stopped before it saved anything; it starts from "
              f"its beginning")
    out.mkdir(parents=True, exist_ok=True)
    state = dict(provenance=provenance(), task=_task(config))
    if taking_up:                   # the run's own record, and this start's
        earlier = json.loads((out / "state.json").read_text())
        state = dict(earlier, resumed=[*earlier.get("resumed", []), dict(
            at_decisions=0, demonstration_episodes=flown, provenance=state["provenance"])])
    else:                           # what the run is, for a --resume during demonstrations
        atomic_write_text(out / "state.json", json.dumps(state, indent=1, default=str))
    (out / "config.json").write_text(json.dumps(config.to_dict(), indent=1))
    model = build_model(config, env, tensorboard_log=str(out / "tensorboard"))
    if config.init_policy:
        state["init_policy"] = init = init_from_policy(model, config)
        if progress:
            print(f"initial weights: {init['folder']} (sha256 {init['sha256'][:12]}...)")
    if config.demo_policy:
        state["demonstrations"] = d = _demonstrations(config, model, out, progress, demo_cache)
        if progress:
            print(f"demonstrations: {d['episodes']} episodes of {d['policy']} "
                  f"({d['kept']} kept), {d['transitions']} transitions, "
                  f"safe landings {d['safe_landing']:.0%}"
                  + (f"; {d['taken_up']} of the episodes flown before the run stopped"
                     if d.get("taken_up") else ""))
            for name, n in (d.get("by_policy") or {}).items():
                print(f"  {name}: {n['episodes']} episodes, {n['safe']} landed safely")
        if checkpoint_or_warn(model, out, state):   # step_0: holds them from here on
            shutil.rmtree(out / DEMONSTRATIONS, ignore_errors=True)
    return model, state


def _task(config: TrainConfig) -> dict:
    """Every task parameter of the run's training episodes (``TaskConfig.to_dict``), defaults
    included: a resumed run checks them, so a default changed since does not change its task."""
    from ..task import TaskConfig
    return TaskConfig.from_kwargs(**config.env).to_dict()


def check_task(state: dict, config: TrainConfig, out: Path) -> None:
    """Refuse to resume the run in ``out`` if its recorded task (``state["task"]``) differs
    from the one ``config`` gives today (``task.config.as_flown``: defaults changed since the
    run began count); a run that recorded none (before session 20) gets a warning instead."""
    import sys

    from ..task.config import as_flown
    recorded, now = state.get("task"), _task(config)
    if recorded is None:
        print(f"--resume: the run in {out} recorded no task defaults (it began before they were "
              f"recorded); it goes on with today's, e.g. initial_velocity "
              f"{now['initial_velocity']!r} (docs/task.md)", file=sys.stderr)
        return
    before, after = as_flown(recorded), as_flown(now)
    changed = sorted(k for k in after if before.get(k) != after[k])
    if changed:
        raise ValueError(f"--resume: the run in {out} trained on other task parameters than "
                         f"today's defaults give: " + ", ".join(
                             f"{k} {recorded.get(k)!r} -> {now[k]!r}" for k in changed)
                         + "; start a new run")


def _has_config(out: Path) -> None:
    """Refuse a ``--resume`` of ``out`` that holds no run (no config.json)."""
    if not (out / "config.json").is_file():
        raise ValueError(f"--resume: no run in {out} (config.json is missing)")


def _same_run(config: TrainConfig, out: Path, state: dict) -> tuple[dict, dict]:
    """Refuse to resume the run in ``out`` with ``config`` if any field but
    ``RESUME_MAY_CHANGE`` differs from its config.json, or its task (``state``'s) from today's;
    (its config, ``config``) as dicts."""
    _has_config(out)
    saved = TrainConfig.from_dict(json.loads((out / "config.json").read_text()),
                                  source=f"--resume: {out}/config.json").to_dict()
    wanted = config.to_dict()
    changed = sorted(k for k in wanted if k not in RESUME_MAY_CHANGE and saved[k] != wanted[k])
    if changed:
        raise ValueError(f"--resume: the run in {out} was started with other values of "
                         f"{changed}; only {', '.join(RESUME_MAY_CHANGE)} may change on resume")
    check_task(state, config, out)
    return saved, wanted


def _before_first_checkpoint(out: Path) -> bool:
    """Whether the run in ``out`` stopped before its first checkpoint (during its
    demonstrations, or before them): its state.json written at its start, no checkpoint."""
    return (not (out / CHECKPOINTS).exists() and not (out / "checkpoint.zip").exists()
            and (out / "state.json").is_file())


def _resume(config: TrainConfig, out: Path, env):
    """The run in ``out`` from its newest complete checkpoint (only ``total_steps`` may differ
    from the run's config); (model, state)."""
    _has_config(out)
    model_file, buffer_file, state = latest_checkpoint(out)
    saved, wanted = _same_run(config, out, state)
    done = int(state.get("num_timesteps", 0))
    if config.total_steps < done:
        raise ValueError(f"--resume: total_steps {config.total_steps} is below the {done} "
                         f"decisions the run in {out} has trained")
    if any(saved[k] != wanted[k] for k in RESUME_MAY_CHANGE):
        atomic_write_text(out / "config.json", json.dumps(wanted, indent=1))
    th.set_num_threads(config.torch_threads)
    model = load_model(model_file, config, env=env)
    model.load_replay_buffer(buffer_file)     # demonstrations included
    _end_interrupted_episode(model.replay_buffer)
    if restore_env_random(model, state):
        model.get_env()._reset_seeds()         # SB3 would re-seed the first reset: no replay
    _follow_checkpoint(out, state)
    state.setdefault("resumed", []).append(dict(at_decisions=int(model.num_timesteps),
                                                provenance=provenance()))
    return model, state


def _end_interrupted_episode(buffer) -> None:
    """The last stored transition of each env, if its episode did not end, becomes a
    truncation."""
    if buffer.size() == 0:
        return
    last = (buffer.pos - 1) % buffer.buffer_size
    buffer.timeouts[last] = np.logical_or(buffer.timeouts[last],
                                          np.logical_not(buffer.dones[last]))


def _follow_checkpoint(out: Path, state: dict) -> None:
    """The validation files of the run as they were at the checkpoint ``state``."""
    remove_stale_temporaries(out)
    n = int(state.get("num_timesteps", 0))
    for model in out.glob("model_*.zip"):
        step = model.name[len("model_"):-len(".zip")]
        if step.isdigit() and int(step) > n:
            model.unlink()
    write_curve(state.get("curve") or [], out / "curve.csv")
    best = state.get("best")
    if best is not None and (out / f"model_{best['decisions']}.zip").is_file():
        atomic_write(out / "best_model.zip",
                     lambda tmp: shutil.copyfile(out / f"model_{best['decisions']}.zip", tmp))
    atomic_write_text(out / "state.json", json.dumps(state, indent=1, default=str))


def train(config: TrainConfig, out: str | Path, resume: bool = False, progress: bool = True,
          on_validation=None, demo_cache: str | Path | None = None):
    """Train (or, with ``resume``, continue the run in ``out``); returns the model.  The run
    holds the lock of ``out`` throughout (a second run on it is a ValueError).
    ``on_validation``: called with each validation's curve row (a dict), e.g. to report it to
    Ray Tune (``alhat_mj.sweep``).  ``demo_cache``: a folder where demonstrations are kept
    across runs and taken from (``learning.demo_cache``; None = flown for this run only)."""
    out = Path(out)
    if demo_cache is not None and Path(demo_cache).exists() and not Path(demo_cache).is_dir():
        raise ValueError(f"demo_cache must be a folder, got the file {demo_cache}")
    with RunLock(out):
        return _train(config, out, resume, progress, on_validation, demo_cache)


def _train(config: TrainConfig, out: Path, resume: bool, progress: bool, on_validation=None,
           demo_cache=None):
    env = make_train_vec_env(config)
    if config.n_envs == 1:
        env.reset(seed=config.seed)
    else:
        env.seed(config.seed)
        env.reset()
    if resume and _before_first_checkpoint(out):
        _same_run(config, out, json.loads((out / "state.json").read_text()))
        model, state = _start(config, out, env, progress, taking_up=True,
                              demo_cache=demo_cache)
    else:
        model, state = (_resume(config, out, env) if resume else
                        _start(config, out, env, progress, demo_cache=demo_cache))
    if config.bc_weight > 0:                 # a hook on the optimizer: not saved, so set each time
        BehaviourCloning(model, config.bc_weight)
    if config.geometry_weight > 0:           # its head is kept in the replay buffer
        GeometryLoss(model, config.geometry_weight, config.learning_rate)
    remaining = config.total_steps - model.num_timesteps
    if remaining > 0:
        t0 = time.time()
        model.learn(remaining, callback=training_monitors(config, out, state, progress,
                                                    on_validation),
                    reset_num_timesteps=False, tb_log_name="sac")
        state["wall_s"] = state.get("wall_s", 0.0) + time.time() - t0
    state["peak_rss_mb"] = max(state.get("peak_rss_mb", 0.0),
                               resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
    atomic_write(out / "final_model.zip", model.save)      # first: small, and what a user needs
    save_checkpoint(model, out, state)
    if config.n_envs > 1:
        env.close()
    return model
