"""``alhat sweep``: a recipe trained on several seeds (and values of its fields), as Ray Tune
trials, with the results aggregated across seeds — so that a recipe comparison is a statement
about recipes, not about one seed (issue 17).

A sweep is a recipe (``TrainConfig`` file or name), the training seeds, and a grid of field
values (``--set key=v1,v2``); every combination of grid values is a *group*, every group is
trained once per seed (a *trial*).  Trial ``T`` trains in ``OUT/trials/T/`` (a normal run
folder: ``alhat_mj.learning.train``, checkpoints and all) and then evaluates its best model on
``test_episodes`` episodes from ``test_seed`` (``OUT/trials/T/test.json``).  Running the same
sweep into the same ``OUT`` again resumes every unfinished trial from its newest checkpoint
and skips the finished ones (``OUT/sweep.json`` holds the sweep's definition; another
definition is refused).

Each trial is a Ray Tune trial (function trainable, ``max(torch_threads, n_envs)`` CPUs) that
reports every validation (``tune.report``), on a local Ray instance or the cluster at
``address`` (``distributed.connect``; on a cluster of several machines ``OUT`` must be on a
file system every node shares, since each trial writes its run folder where it runs).  Without
Ray the trials run one after another in this
process (said once).  The summary (``OUT/summary.json``, ``OUT/summary.md``,
``OUT/curves.png``): per group, the mean over seeds of the best and the last validation
safe-landing rate and of the test rate, each with a 95 % Student-t interval across seeds (the
seed-to-seed spread), the per-seed figures, and with two groups Welch's t-test of their test
rates.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Sweep", "parse_seeds", "parse_grid", "run_sweep", "summarise"]


def parse_seeds(text: str) -> tuple[int, ...]:
    """"0-4" -> (0, 1, 2, 3, 4); "0,3,7" -> (0, 3, 7); a ValueError names the text."""
    seeds: list[int] = []
    try:
        for part in str(text).split(","):
            lo, sep, hi = part.strip().partition("-")
            seeds.extend(range(int(lo), int(hi) + 1) if sep else [int(lo)])
    except ValueError:
        raise ValueError(f"--seeds must be like 0-4 or 0,3,7, got {text!r}") from None
    if not seeds or any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds must name distinct seeds >= 0, got {text!r}")
    return tuple(seeds)


def parse_grid(items) -> dict[str, tuple]:
    """``["history=[],[10,30]", "demo_fraction=0.25,0.5"]`` -> ``{"history": ([], [10, 30]),
    "demo_fraction": (0.25, 0.5)}``: the values of each KEY=V1,V2,... read as JSON where they
    parse (numbers, lists, true/false), else as comma-separated strings."""
    grid: dict[str, tuple] = {}
    for item in items or ():
        key, sep, text = str(item).partition("=")
        if not sep or not key or not text:
            raise ValueError(f"--set takes KEY=V1,V2,..., got {item!r}")
        if key in grid:
            raise ValueError(f"--set names {key!r} twice")
        try:
            values = json.loads(f"[{text}]")
        except json.JSONDecodeError:
            values = [v.strip() for v in text.split(",")]
        if key == "seed":
            raise ValueError("--set seed=...: give the training seeds with --seeds")
        grid[key] = tuple(tuple(v) if isinstance(v, list) else v for v in values)
    return grid


def _label(value) -> str:
    text = json.dumps(list(value) if isinstance(value, tuple) else value, separators=(",", ":"))
    return "".join(c if c.isalnum() or c in "-.,[]_" else "_" for c in text)


@dataclass(frozen=True)
class Sweep:
    """What a sweep trains and how it tests: the base recipe ``config`` (a ``TrainConfig``
    dict), its ``recipe`` name, the training ``seeds``, the ``grid`` of field values, and the
    test episodes (``test_episodes`` from ``test_seed``, ``test_backend``)."""

    config: dict
    recipe: str
    seeds: tuple[int, ...]
    grid: dict = field(default_factory=dict)
    test_episodes: int = 100
    test_seed: int = 10_000          # task.seeds.COMPARISON
    test_backend: str = "analytic"

    def __post_init__(self):
        from .learning import TrainConfig
        if self.test_episodes < 0 or self.test_backend not in ("analytic", "camera"):
            raise ValueError(f"sweep: test_episodes must be >= 0 and test_backend analytic or "
                             f"camera, got {self.test_episodes!r}, {self.test_backend!r}")
        for group in self.groups():
            for seed in self.seeds:
                TrainConfig.from_dict(self.trial_config(group, seed),
                                      source=f"sweep group {self.group_name(group)}")

    def groups(self) -> list[dict]:
        """Every combination of the grid's values (one empty group without a grid)."""
        keys = list(self.grid)
        return [dict(zip(keys, values)) for values in itertools.product(*self.grid.values())]

    def group_name(self, group: dict) -> str:
        return ",".join(f"{k}={_label(v)}" for k, v in group.items()) or self.recipe

    def trial_config(self, group: dict, seed: int) -> dict:
        return {**self.config, **group, "seed": seed}

    def trials(self) -> list[tuple[str, str, dict]]:
        """(trial name, group name, config dict) of every trial."""
        return [(f"{self.group_name(g)},seed={s}" if g else f"seed={s}", self.group_name(g),
                 self.trial_config(g, s)) for g in self.groups() for s in self.seeds]

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dict(
            config=self.config, recipe=self.recipe, seeds=list(self.seeds),
            grid={k: list(v) for k, v in self.grid.items()}, test_episodes=self.test_episodes,
            test_seed=self.test_seed, test_backend=self.test_backend)))


def _trained(folder: Path, total_steps: int) -> bool:
    """Whether the run in ``folder`` has trained ``total_steps`` decisions and ended."""
    state = folder / "state.json"
    return ((folder / "final_model.zip").is_file() and state.is_file()
            and json.loads(state.read_text()).get("num_timesteps", 0) >= total_steps)


def _trial_done(folder: Path, total_steps: int) -> bool:
    return (folder / "test.json").is_file() and _trained(folder, total_steps)


def run_trial(config: dict, folder: Path, test: dict, report=None,
              keep_checkpoints: bool = False, demo_cache: str | None = None) -> dict:
    """Train (or resume, or skip if finished) the run of ``config`` in ``folder``, then test its
    best model (``test``: episodes, seed, backend); returns the trial's figures.  ``report``
    gets every validation row.  A finished trial's checkpoints (model + replay buffer: ~3 GB
    for the base recipe) are deleted unless ``keep_checkpoints``; its validated models,
    curve and state stay.  ``demo_cache``: ``train``'s folder of demonstrations kept across
    runs (trials that differ only in how they learn fly them once)."""
    from .learning import TrainConfig, train
    from .parallel import evaluate_named
    folder = Path(folder)
    cfg = TrainConfig.from_dict(config)
    if not _trial_done(folder, cfg.total_steps):
        if not _trained(folder, cfg.total_steps):
            resume = (folder / "config.json").is_file()
            train(cfg, folder, resume=resume, progress=False, on_validation=report,
                  demo_cache=demo_cache)
        if test["episodes"]:
            env = {**cfg.env, "observation_backend": test["backend"]}
            evaluate_named(str(folder), test["episodes"], test["seed"], env,
                           progress=False).save_json(folder / "test.json")
        else:
            (folder / "test.json").write_text("{}")
        if not keep_checkpoints:
            import shutil

            from .learning.checkpoints import CHECKPOINTS
            shutil.rmtree(folder / CHECKPOINTS, ignore_errors=True)
    return _trial_figures(folder)


def _trial_figures(folder: Path) -> dict:
    state = json.loads((folder / "state.json").read_text())
    curve = state.get("curve") or []
    summary = json.loads((folder / "test.json").read_text())     # {} without test episodes
    return dict(curve=[dict(decisions=r["decisions"], safe_landing=r["safe_landing"])
                       for r in curve],
                best_validation=max((r["safe_landing"] for r in curve), default=math.nan),
                last_validation=curve[-1]["safe_landing"] if curve else math.nan,
                test_safe=(math.nan if summary.get("safe_landing") is None
                           else summary["safe_landing"]),
                test_episodes=summary.get("episodes", 0),
                wall_s=state.get("wall_s", math.nan), peak_rss_mb=state.get("peak_rss_mb"))


def _tune_trial(params: dict, root: str, test: dict, keep_checkpoints: bool,
                demo_cache: str | None = None):
    """The Ray Tune function trainable: one trial (``params["trial"]`` = [name, config])."""
    from ray import tune
    name, config = params["trial"]
    figures = run_trial(config, Path(root) / "trials" / name, test,
                        report=lambda row: tune.report(dict(row, done=False)),
                        keep_checkpoints=keep_checkpoints, demo_cache=demo_cache)
    tune.report(dict(test_safe=figures["test_safe"], best_validation=figures["best_validation"],
                     done=True))


def _check_definition(out: Path, sweep: Sweep) -> None:
    """``OUT/sweep.json`` holds ``sweep`` (written if new; another sweep there is refused)."""
    path = out / "sweep.json"
    if path.is_file():
        saved = json.loads(path.read_text())
        if saved != sweep.to_dict():
            changed = sorted(k for k in saved if saved[k] != sweep.to_dict().get(k))
            raise ValueError(f"--out {out} holds another sweep (it differs in {changed}); "
                             f"use another --out")
    else:
        out.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(sweep.to_dict(), indent=1))


def _cpus(config: dict) -> int:
    from .learning import TrainConfig
    cfg = TrainConfig.from_dict(config)
    return max(cfg.torch_threads, cfg.n_envs)


def run_sweep(sweep: Sweep, out: str | Path, address: str | None = None,
              max_concurrent: int | None = None, progress: bool = True,
              keep_checkpoints: bool = False, demo_cache: str | None = None) -> dict:
    """Run (or resume) every trial of ``sweep`` into ``out`` and summarise them
    (``summarise``); returns the summary.  Trials run as Ray Tune trials (local instance, or
    the cluster at ``address`` / ``RAY_ADDRESS``), at most ``max_concurrent`` at once (default:
    as many as the CPUs allow); without Ray, one after another in this process.  Finished
    trials drop their checkpoints unless ``keep_checkpoints``; ``demo_cache`` is ``train``'s
    (``run_trial``)."""
    from . import distributed
    out = Path(out).resolve()
    if address is not None and not distributed.available():
        raise ValueError(f"--address: {distributed.MISSING}")
    _check_definition(out, sweep)
    test = dict(episodes=sweep.test_episodes, seed=sweep.test_seed, backend=sweep.test_backend)
    trials = sweep.trials()
    failed: dict[str, str] = {}
    if all(_trial_done(out / "trials" / name, _total_steps(config)) for name, _, config in trials):
        return summarise(sweep, out, failed)                 # nothing left to run
    if distributed.available():
        options = dict(test=test, keep_checkpoints=keep_checkpoints,
                       demo_cache=None if demo_cache is None else str(Path(demo_cache).resolve()))
        failed = _run_on_tune(trials, out, options, address, max_concurrent, progress)
    else:
        print(f"{distributed.MISSING}: the trials run one after another in this process")
        for name, _, config in _bar(trials, progress):
            run_trial(config, out / "trials" / name, test, keep_checkpoints=keep_checkpoints,
                      demo_cache=demo_cache)
    return summarise(sweep, out, failed)


def _bar(items, progress: bool):
    if not progress:
        return items
    from tqdm.auto import tqdm
    return tqdm(items, desc="sweep", unit="trial")


def _run_on_tune(trials, out: Path, options: dict, address, max_concurrent, progress) -> dict:
    """The trials as Ray Tune trials (``options``: ``_tune_trial``'s test, keep_checkpoints
    and demo_cache); returns {trial name: error} of those that failed."""
    from ray import tune

    from .distributed import connect
    cpus = max(_cpus(config) for _, _, config in trials)
    resources = connect(address)
    if resources.get("CPU", 0) < cpus:
        raise ValueError(f"a trial needs {cpus} CPUs (max of torch_threads and n_envs), the Ray "
                         f"cluster has {resources.get('CPU', 0):g}")
    trainable = tune.with_resources(tune.with_parameters(_tune_trial, root=str(out), **options),
                                    {"cpu": cpus})
    tuner = tune.Tuner(
        trainable,
        param_space={"trial": tune.grid_search([[name, config] for name, _, config in trials])},
        tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent, reuse_actors=True),
        run_config=tune.RunConfig(name="tune", storage_path=str(out), verbose=0,
                                  callbacks=[_trial_lines(len(trials))] if progress else None,
                                  failure_config=tune.FailureConfig(max_failures=1)))
    import os
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")   # Tune's tables off: one line per trial
    grid = tuner.fit()
    failed = {}
    for result in grid:
        if result.error is not None:
            name = result.config["trial"][0]
            failed[name] = str(result.error).strip().splitlines()[-1][:300]
    return failed


def _trial_lines(total: int):
    """A Tune callback printing one line per finished trial (Tune's own reporter is off)."""
    from ray import tune

    class TrialLines(tune.Callback):
        def __init__(self):
            self.done = 0

        def on_trial_complete(self, iteration, trials, trial, **info):
            self.done += 1
            r = trial.last_result or {}
            rates = ", ".join(f"{label} {r[key]:.0%}" for key, label in (
                ("best_validation", "best validation"), ("test_safe", "test"))
                if isinstance(r.get(key), float) and not math.isnan(r[key]))
            print(f"sweep: {self.done}/{total} {trial.config['trial'][0]}: {rates}",
                  flush=True)

        def on_trial_error(self, iteration, trials, trial, **info):
            self.done += 1
            print(f"sweep: {self.done}/{total} {trial.config['trial'][0]}: FAILED", flush=True)

    return TrialLines()


def _mean_interval(values: list[float]) -> tuple[float, float, float]:
    """(mean, low, high): the 95 % Student-t interval of the mean over seeds, clipped to the
    rates' [0, 1] (no interval from one seed: nan)."""
    from scipy import stats
    xs = [v for v in values if not math.isnan(v)]
    if not xs:
        return math.nan, math.nan, math.nan
    mean = sum(xs) / len(xs)
    if len(xs) < 2:
        return mean, math.nan, math.nan
    sd = math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1))
    half = stats.t.ppf(0.975, len(xs) - 1) * sd / math.sqrt(len(xs))
    return mean, max(0.0, mean - half), min(1.0, mean + half)


def summarise(sweep: Sweep, out: str | Path, failed: dict | None = None) -> dict:
    """The sweep's figures per group across seeds (module docstring), from the trial folders in
    ``out``; writes summary.json, summary.md and curves.png there.  A trial that failed or has
    not finished is listed under ``missing`` and leaves its group's figures out (they would
    be over fewer seeds than the sweep says)."""
    from .atomic import atomic_write_text
    out = Path(out)
    failed = dict(failed or {})
    groups: dict[str, dict] = {}
    for name, group, config in sweep.trials():
        folder = out / "trials" / name
        entry = groups.setdefault(group, dict(seeds=[], trials={}))
        entry["seeds"].append(config["seed"])
        if name not in failed and _trial_done(folder, _total_steps(config)):
            entry["trials"][config["seed"]] = _trial_figures(folder)
        else:
            failed.setdefault(name, "not finished")
    for entry in groups.values():
        complete = len(entry["trials"]) == len(entry["seeds"])
        for key in ("best_validation", "last_validation", "test_safe"):
            values = [t[key] for t in entry["trials"].values()] if complete else []
            entry[key] = dict(zip(("mean", "low", "high"), _mean_interval(values)),
                              per_seed=values)
    summary = dict(sweep=sweep.to_dict(), groups=groups, missing=failed,
                   comparison=_welch(groups))
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1, default=str))
    atomic_write_text(out / "summary.md", format_summary(summary))
    curves = {g: [t["curve"] for t in e["trials"].values()] for g, e in groups.items()
              if e["trials"]}
    if curves:
        from .plots import plot_sweep_curves
        plot_sweep_curves(curves, out / "curves.png")
    return summary


def _total_steps(config: dict) -> int:
    from .learning import TrainConfig
    return TrainConfig.from_dict(config).total_steps


def _welch(groups: dict) -> dict | None:
    """With exactly two complete groups of >= 2 seeds: Welch's t-test of their test rates."""
    if len(groups) != 2:
        return None
    (a, ea), (b, eb) = groups.items()
    xa, xb = ea["test_safe"]["per_seed"], eb["test_safe"]["per_seed"]
    if len(xa) < 2 or len(xb) < 2 or any(math.isnan(x) for x in (*xa, *xb)):
        return None
    from scipy import stats
    p = float(stats.ttest_ind(xa, xb, equal_var=False).pvalue)
    return dict(first=a, second=b, difference_pp=100 * (sum(xa) / len(xa) - sum(xb) / len(xb)),
                welch_p=p if math.isfinite(p) else 1.0)


def _cell(figure: dict) -> str:
    mean, low, high = figure["mean"], figure["low"], figure["high"]
    if math.isnan(mean):
        return "-"
    interval = "" if math.isnan(low) else f" [{100 * low:.1f}, {100 * high:.1f}]"
    return f"{100 * mean:.1f} %{interval}"


def format_summary(summary: dict) -> str:
    """The summary as Markdown: one row per group (mean over seeds [95 % t-interval])."""
    s = summary["sweep"]
    test = (f"test: best model on {s['test_episodes']} episodes from seed {s['test_seed']} "
            f"({s['test_backend']} backend)" if s["test_episodes"] else "no test episodes")
    lines = [f"Sweep of `{s['recipe']}` over training seeds {s['seeds']}; validation: the "
             f"run's own validation episodes; {test}. Mean over seeds [95 % Student-t "
             f"interval across seeds].", "",
             "| group | seeds | best validation | last validation | test safe | test per seed |",
             "|---|---|---|---|---|---|"]
    for group, e in summary["groups"].items():
        per = ", ".join(f"{100 * x:.0f}" for x in e["test_safe"]["per_seed"]) or "-"
        lines.append(f"| {group} | {len(e['trials'])}/{len(e['seeds'])} | "
                     f"{_cell(e['best_validation'])} | {_cell(e['last_validation'])} | "
                     f"{_cell(e['test_safe'])} | {per} |")
    c = summary.get("comparison")
    if c:
        lines += ["", f"{c['first']} − {c['second']}: {c['difference_pp']:+.1f} points of test "
                      f"safe landings (Welch's t-test over seeds, p = {c['welch_p']:.3g})"]
    if summary["missing"]:
        lines += ["", "Missing trials (their groups have no figures): " + "; ".join(
            f"{k} ({v})" for k, v in summary["missing"].items())]
    return "\n".join(lines) + "\n"
