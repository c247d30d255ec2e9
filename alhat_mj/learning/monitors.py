"""The training loop's stable-baselines3 callbacks, one job each (named "monitors" so they are
not confused with the MuJoCo callbacks of ``alhat_mj.physics.callbacks``):

* ``ProgressMonitor``: progress bar (decisions/s, safe-landing rate of the last 50 training
  episodes) and the outcome rate in TensorBoard;
* ``ValidationMonitor``: every ``eval_every`` decisions, the deterministic agent on the
  validation seeds; keeps the model of every validation (``model_N.zip``), the best one
  (``best_model.zip``) and the curve (``curve.csv``);
* ``CheckpointMonitor``: every ``checkpoint_every`` decisions, model + replay buffer + loop
  state (``checkpoints.save_checkpoint``), so ``--resume`` loses at most that much.

They share the run's ``state`` dict (saved as ``state.json``): ``recent`` outcomes, ``curve``,
``best``, ``wall_s``.
"""

from __future__ import annotations

import csv
import shutil
import sys
import time
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from ..atomic import atomic_write
from .checkpoints import DISK_FULL, save_checkpoint

__all__ = ["ProgressMonitor", "ValidationMonitor", "CheckpointMonitor", "checkpoint_or_warn",
           "training_monitors", "write_curve"]


class ProgressMonitor(BaseCallback):
    """Progress bar over ``total`` decisions (if ``bar``) and outcomes to TensorBoard."""

    def __init__(self, total: int, state: dict, bar: bool = True):
        super().__init__()
        self.total, self.state, self.show = total, state, bar
        self.bar = None

    def _on_training_start(self) -> None:
        self.recent: list[str] = self.state.setdefault("recent", [])
        self.t0, self.n0 = time.time(), self.num_timesteps
        if self.show:
            from tqdm import tqdm
            self.bar = tqdm(total=self.total, initial=self.num_timesteps, unit="step",
                            dynamic_ncols=True)

    def _on_step(self) -> bool:
        for info, done in zip(self.locals["infos"], self.locals["dones"]):
            if done and info.get("outcome"):
                self.recent.append(info["outcome"])
                del self.recent[:-50]
                # the mean over the episodes since the last dump (``record`` would keep the last)
                self.logger.record_mean("outcome/safe_landing",
                                        float(info["outcome"] == "safe_landing"))
        n = self.num_timesteps
        if self.bar is not None:
            self.bar.update(n - self.bar.n)
            if n % 50 == 0:
                rate = (n - self.n0) / max(1e-9, time.time() - self.t0)
                safe = (f"{sum(o == 'safe_landing' for o in self.recent) / len(self.recent):.0%}"
                        if self.recent else "-")
                self.bar.set_postfix(steps_per_s=f"{rate:.1f}", safe_last50=safe)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


class ValidationMonitor(BaseCallback):
    """Validation of the deterministic agent every ``config.eval_every`` decisions; ``report``
    (e.g. the progress bar's ``write``) gets one line per validation, ``listener`` the curve
    row (a dict)."""

    def __init__(self, config, out: Path, state: dict, report=None, listener=None):
        super().__init__()
        self.config, self.out, self.state, self.report = config, Path(out), state, report
        self.listener = listener

    def _on_training_start(self) -> None:
        self.t0 = time.time()

    def _on_step(self) -> bool:
        if self.num_timesteps % self.config.eval_every == 0:
            self.validate(self.num_timesteps)
        return True

    def validate(self, n: int) -> dict:
        from ..evaluation import evaluate
        from .agent import agent_for
        cfg, out, state = self.config, self.out, self.state
        result = evaluate(agent_for(self.model, cfg), episodes=cfg.eval_episodes,
                          seed=cfg.eval_seed, env_kwargs=dict(cfg.env))
        s = result.summary()
        row = dict(decisions=n, env_steps=n * cfg.action_repeat,
                   wall_s=state.get("wall_s", 0.0) + time.time() - self.t0,
                   safe_landing=s["safe_landing"], safe_low=s["safe_landing_ci95"][0],
                   safe_high=s["safe_landing_ci95"][1], mean_return=s["mean_return"])
        state.setdefault("curve", []).append(row)
        # every validated model is kept, so that a run's models can be compared on further
        # validation seeds (a validation of tens of episodes ranks models only roughly)
        atomic_write(out / f"model_{n}.zip", self.model.save)
        self.logger.record("eval/safe_landing", s["safe_landing"])
        self.logger.record("eval/mean_return", s["mean_return"])
        best = state.get("best")
        if best is None or ((s["safe_landing"], s["mean_return"])
                            > (best["safe_landing"], best["mean_return"])):
            state["best"] = row
            atomic_write(out / "best_model.zip",                 # the same bytes
                         lambda tmp: shutil.copyfile(out / f"model_{n}.zip", tmp))
        write_curve(state["curve"], out / "curve.csv")
        if self.report is not None:
            low, high = s["safe_landing_ci95"]
            self.report(f"validation at {n} decisions: safe {s['safe_landing']:.0%} "
                        f"[{low:.0%}, {high:.0%}], return {s['mean_return']:.0f}")
        if self.listener is not None:
            self.listener(dict(row))
        return row


class CheckpointMonitor(BaseCallback):
    """``save_checkpoint`` every ``every`` decisions, at the end of the rollout that reached
    them: SB3 calls ``on_step`` before it stores the step's transition, so a checkpoint taken
    there would lack it (a resumed run lost one transition per checkpoint).  A checkpoint that
    fails for want of disk space (``checkpoints.DISK_FULL``) is reported through ``report``
    and listed in ``state["checkpoint_failures"]``, and the run goes on: its validations and
    the next checkpoint still save what they can (any other error stops the run)."""

    def __init__(self, every: int, out: Path, state: dict, report=None):
        super().__init__()
        self.every, self.out, self.state = every, Path(out), state
        self.report = report                    # None: stderr (``checkpoint_or_warn``)
        self.due = False

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            self.due = True
        return True

    def _on_rollout_end(self) -> None:
        if not self.due:
            return
        self.due = False
        checkpoint_or_warn(self.model, self.out, self.state, self.report)


def checkpoint_or_warn(model, out: Path, state: dict, report=None) -> bool:
    """``save_checkpoint``; one that fails for want of disk space is reported through
    ``report`` (stderr by default) and listed in ``state["checkpoint_failures"]`` instead of
    stopping the run (any other error is raised).  True if it was written."""
    report = report or (lambda line: print(line, file=sys.stderr))
    try:
        save_checkpoint(model, out, state)
        return True
    except OSError as exc:
        if exc.errno not in DISK_FULL:
            raise
        n = int(model.num_timesteps)
        state.setdefault("checkpoint_failures", []).append(dict(decisions=n, error=str(exc)))
        report(f"warning: the checkpoint at {n} decisions was not written ({exc}); "
               f"training goes on, --resume would start from the previous one — "
               f"free disk space in {out}")
        return False


def training_monitors(config, out: Path, state: dict, progress: bool,
                      on_validation=None) -> CallbackList:
    """The three monitors of a run, in the order validation -> checkpoint (a checkpoint holds
    the validation of the same step); ``on_validation`` gets each validation's curve row."""
    bar = ProgressMonitor(config.total_steps, state, bar=progress)
    report = (lambda line: bar.bar.write(line) if bar.bar is not None else None)
    warn = bar.bar.write if bar.bar is not None else None    # None: stderr, without a bar too
    return CallbackList([bar, ValidationMonitor(config, out, state, report=report,
                                                     listener=on_validation),
                         CheckpointMonitor(config.checkpoint_every, out, state, report=warn)])


def write_curve(rows: list[dict], path: Path) -> None:
    """The validation rows as CSV (one row per validation), written atomically; no rows: no
    file."""
    if not rows:
        path.unlink(missing_ok=True)
        return
    def write(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)

    atomic_write(path, write)
