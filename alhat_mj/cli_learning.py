"""The learning commands of ``alhat``: ``train`` (one run, checkpoints, ``--resume``),
``sweep`` (a recipe over seeds and field values as Ray Tune trials, ``alhat_mj.sweep``) and
``rule`` (a candidate against a policy by a selection rule written before, ``alhat_mj.rules``)
and ``pool`` (a policy's fresh-seed flights of every rule pooled, ``alhat_mj.ledger``)."""

from __future__ import annotations

from pathlib import Path

from .task.seeds import COMPARISON

__all__ = ["add_learning_commands", "cmd_train", "cmd_sweep", "cmd_rule", "cmd_pool"]


def _recipe(name: str | None):
    from .learning import TrainConfig
    return TrainConfig.from_file(name) if name else TrainConfig()


def cmd_train(args) -> int:
    from .learning import train

    config = _recipe(args.config)
    changes = {k: v for k, v in (("total_steps", args.steps), ("seed", args.seed),
                                 ("device", args.device), ("n_envs", args.n_envs))
               if v is not None}
    config = config.replace(**changes)
    out = Path(args.resume or args.out)
    model = train(config, out, resume=args.resume is not None, progress=not args.no_progress,
                  demo_cache=args.demo_cache)
    print(
        f"trained {model.num_timesteps} decisions; run in {out} (best_model.zip, curve.csv, "
        f"tensorboard/)"
    )
    return 0


def cmd_sweep(args) -> int:
    from .sweep import Sweep, format_summary, parse_grid, parse_seeds, run_sweep

    config = _recipe(args.config)
    if args.steps is not None:
        config = config.replace(total_steps=args.steps)
    if args.test_episodes < 0:
        raise ValueError(f"--test-episodes must be >= 0, got {args.test_episodes}")
    if args.max_concurrent is not None and args.max_concurrent < 1:
        raise ValueError(f"--max-concurrent must be >= 1, got {args.max_concurrent}")
    sweep = Sweep(config=config.to_dict(), recipe=args.config or "default",
                  seeds=parse_seeds(args.seeds), grid=parse_grid(args.set),
                  test_episodes=args.test_episodes, test_seed=args.test_seed,
                  test_backend=args.test_backend)
    summary = run_sweep(sweep, args.out, address=args.address,
                        max_concurrent=args.max_concurrent, progress=not args.no_progress,
                        keep_checkpoints=args.keep_checkpoints, demo_cache=args.demo_cache)
    print(format_summary(summary))
    print(f"written to {Path(args.out) / 'summary.md'} (and summary.json, curves.png)")
    return 1 if summary["missing"] else 0


def cmd_rule(args) -> int:
    from .cli import _positive
    from .rules import apply_rule, fly_against, load_rule

    _positive(workers=args.workers)
    if (args.candidate is None) != args.against_only:
        raise ValueError("rule: give --candidate, or --against-only to fly only the policy "
                         "to beat")
    rule = load_rule(args.rule)
    out = Path(args.out) if args.out else Path("runs") / "rules" / Path(args.rule).stem
    if args.against_only:
        fly_against(rule, out, workers=args.workers, progress=not args.no_progress)
        print(f"{rule.against} flown on every block of {args.rule}; its flights in {out}")
        return 0
    record = apply_rule(rule, args.candidate, out, workers=args.workers,
                        progress=not args.no_progress)
    print(f"written to {out / 'verdict.json'} (and each flight's evaluation JSON)")
    return 0 if record["passes"] else 1


def cmd_pool(args) -> int:
    from .ledger import pool_text, read_sources, write_ledger
    from .rules import policy_fingerprint

    if not args.plot and (args.window is not None or args.test is not None):
        raise ValueError("pool: --window and --test shape --plot; give --plot PNG too")
    ledger = read_sources(args.paths, args.policy)
    print(pool_text(ledger, now=policy_fingerprint(args.policy)))
    if args.write:
        path = write_ledger(ledger, args.write)
        print(f"ledger of {len(ledger['blocks'])} blocks written to {path}")
    if args.plot:
        window = 200 if args.window is None else args.window
        print(f"windows of {window} episodes plotted in {_plot_pool(ledger, args, window)}")
    return 0


def _plot_pool(ledger: dict, args, window: int):
    """``alhat pool --plot``: each condition's window rates (``ledger.window_rates``), with the
    test table's cell of the shipped policy ("CONDITION | sac") where ``--test`` names one."""
    import json

    from .ledger import pool, window_dispersion, window_rates
    from .plots import plot_ledger
    from .robustness import cell_key
    from .task.config import CONDITIONS

    cells = {}
    if args.test:
        if ledger["policy"] != "shipped":
            raise ValueError(f"pool --test marks the shipped policy's cells (CONDITION | sac); "
                             f"the flights pooled are of {ledger['policy']!r}")
        try:
            table = json.loads(Path(args.test).read_text())
            cells, world = table["cells"], table["world"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"pool --test {args.test}: not a robustness table JSON (alhat "
                             f"results; {exc!r})") from None
        task = ledger["blocks"][0]["task"] if ledger["blocks"] else {}
        if world != task:
            raise ValueError(f"pool --test {args.test}: its world {world} is not the task of "
                             f"the flights pooled, {task}")
    panels = {}
    for condition, row in sorted(pool(ledger).items(),
                                 key=lambda c: list(CONDITIONS).index(c[0])):
        cell, rates = cells.get(cell_key(condition, "sac")), window_rates(ledger, condition, window)
        panels[condition] = dict(
            rates=rates, safe=row["safe_landing"], episodes=row["episodes"],
            test=None if cell is None else cell["safe_landing"],
            test_label=None if cell is None else
            f"test seeds {cell['seed']}-{cell['seed'] + cell['episodes'] - 1}")
        ratio, p = window_dispersion(rates, row["safe_rate"], window)
        print(f"{condition}: {len(rates)} windows of {window}, variance {ratio:.2f} x "
              f"the binomial's at the pooled rate, chi-square homogeneity p = {p:.2f}")
    return plot_ledger(panels, window, args.plot)


def _add_pool(sub) -> None:
    po = sub.add_parser("pool", help="a policy's flights on the seeds of every selection rule, "
                        "pooled per condition (safe, hazard, out-of-bounds counts; Wilson)")
    po.add_argument("paths", nargs="+", metavar="PATH", help="rule folders (alhat rule --out) "
                    "and ledger files (JSON written by --write), in any mix")
    po.add_argument("--policy", default="shipped", help="whose flights (the policy argument "
                    "the rules flew it by; default shipped)")
    po.add_argument("--write", default=None, metavar="FILE", help="write the pooled blocks as "
                    "a ledger (one letter per episode; small enough to commit)")
    po.add_argument("--plot", default=None, metavar="PNG", help="plot, per condition, the "
                    "safe rates of consecutive --window-episode windows against the binomial "
                    "spread at the pooled rate")
    po.add_argument("--window", type=int, default=None, help="episodes per window of --plot "
                    "(default 200, the size of a test table)")
    po.add_argument("--test", default=None, metavar="JSON", help="a robustness table (alhat "
                    "results, e.g. policies/sac_default/robustness.json): its shipped-policy "
                    "cell of each condition is marked on --plot")
    po.set_defaults(func=cmd_pool)


def _add_rule(sub) -> None:
    ru = sub.add_parser("rule", help="fly a candidate and the policy to beat on a selection "
                        "rule's seeds and decide by it (exact McNemar, pooled wind; calm kept)")
    ru.add_argument("rule", help="the rule's TOML file (alhat_mj.rules: against, alpha, "
                    "calm_slack, task, wind and calm blocks of condition, seed, episodes)")
    ru.add_argument("--candidate", default=None, help="the candidate policy (a run's model, "
                    "a policy folder, a baseline name)")
    ru.add_argument("--against-only", action="store_true", help="fly only the policy to beat "
                    "(e.g. while the candidate trains); a later run with --candidate reuses it")
    ru.add_argument("--out", default=None, help="folder of the flights and verdict.json "
                    "(default runs/rules/RULE_NAME); flights found there are reused while "
                    "the policy's files are unchanged")
    ru.add_argument("--workers", type=int, default=1, help="evaluation workers (default 1)")
    ru.add_argument("--no-progress", action="store_true", help="no progress bars")
    ru.set_defaults(func=cmd_rule)


def _add_train(sub) -> None:
    tr = sub.add_parser("train", help="train SAC from the frame stacks (checkpoints, --resume)")
    tr.add_argument("--config", default=None,
                    help="TOML recipe (a path, or a shipped recipe's name, e.g. windy): the "
                         "fields that differ from the base recipe (default: the base recipe)")
    tr.add_argument("--out", default="runs/default", help="run folder (default runs/default)")
    tr.add_argument("--steps", type=int, default=None,
                    help="total agent decisions (overrides the config)")
    tr.add_argument("--seed", type=int, default=None, help="seed (overrides the config)")
    tr.add_argument("--device", default=None, help="auto, cpu, cuda or cuda:N (overrides the "
                    "config; default auto: a GPU where torch sees one)")
    tr.add_argument("--n-envs", type=int, default=None,
                    help="training envs stepped in parallel processes (overrides the config)")
    tr.add_argument("--resume", metavar="DIR", default=None,
                    help="continue the run in DIR from its newest complete checkpoint")
    tr.add_argument("--demo-cache", metavar="DIR", default=None,
                    help="keep the run's demonstrations in DIR, or take them from there where "
                         "a run with the same task, teachers, view and code flew them "
                         "(alhat_mj.learning.demo_cache; default: flown for this run only)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.set_defaults(func=cmd_train)


def _add_sweep(sub) -> None:
    sw = sub.add_parser("sweep", help="a recipe over several seeds (and field values) as Ray "
                        "Tune trials, aggregated across seeds (resumable)")
    sw.add_argument("--config", default=None, help="TOML recipe (path or shipped name; default "
                    "the base recipe)")
    sw.add_argument("--seeds", default="0-2", help="training seeds, e.g. 0-4 or 0,3,7 "
                    "(default 0-2)")
    sw.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2",
                    help="a TrainConfig field and the values to try (JSON where it parses: "
                         "history=[],[10,30] demo_fraction=0.25,0.5); repeatable: the grid")
    sw.add_argument("--steps", type=int, default=None,
                    help="total agent decisions of each trial (overrides the config)")
    sw.add_argument("--test-episodes", type=int, default=100,
                    help="test episodes of each trial's best model (default 100; 0 = none)")
    sw.add_argument("--test-seed", type=int, default=COMPARISON.start,
                    help=f"first test seed (default {COMPARISON.start}, the {COMPARISON.name} "
                         f"seeds: not the published test seeds)")
    sw.add_argument("--test-backend", choices=("analytic", "camera"), default="analytic",
                    help="observation backend of the test episodes (default analytic)")
    sw.add_argument("--out", default="runs/sweep", help="sweep folder (default runs/sweep); "
                    "the same sweep into it again resumes it")
    sw.add_argument("--address", default=None, metavar="HOST:PORT",
                    help="the Ray cluster (default: RAY_ADDRESS, else a local instance)")
    sw.add_argument("--max-concurrent", type=int, default=None,
                    help="trials at once (default: as many as the CPUs allow)")
    sw.add_argument("--keep-checkpoints", action="store_true",
                    help="keep finished trials' checkpoints (model + replay buffer, ~3 GB each "
                         "for the base recipe; default: deleted once a trial is tested)")
    sw.add_argument("--demo-cache", metavar="DIR", default=None,
                    help="keep the trials' demonstration episodes in DIR and take them from "
                         "there for a trial whose demonstrations are the same (as alhat train's; "
                         "the training seed is part of what they depend on)")
    sw.add_argument("--no-progress", action="store_true", help="no per-trial lines")
    sw.set_defaults(func=cmd_sweep)


def add_learning_commands(sub) -> None:
    """train, sweep, rule, pool."""
    _add_train(sub)
    _add_sweep(sub)
    _add_rule(sub)
    _add_pool(sub)
