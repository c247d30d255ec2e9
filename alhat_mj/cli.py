"""The ``alhat`` command: glide, glide-demo, demo, evaluate, results, robustness, compare,
render, bench, validate, trim, and (``cli_learning``) train and sweep."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from . import __version__
from .baselines import BASELINES
from .physics.glide import DEMO_SCHEDULE, schedule_function
from .physics.wind import WindField
from .task.seeds import TEST

__all__ = ["main"]


def _finite(name):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        return value

    return parse


def _assignments(items, option: str) -> dict:
    """NAME=VALUE pairs of a repeated option as a dict; VALUE is read as JSON (numbers, lists,
    true/false) where it parses, else as a string."""
    out = {}
    for item in items or ():
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ValueError(f"{option} takes NAME=VALUE, got {item!r}")
        try:
            out[name] = json.loads(text)
        except json.JSONDecodeError:
            out[name] = text
        if isinstance(out[name], list):
            out[name] = tuple(out[name])
    return out


def _add_task_options(parser, backend: bool = True) -> None:
    """--condition and --set (task parameters), and --backend, of the policy commands."""
    from .task import CONDITIONS
    parser.add_argument("--condition", choices=sorted(CONDITIONS), default="calm",
                        help="the air the episodes are flown in (default calm; see docs/task.md)")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE", default=[],
                        help="a task parameter (alhat_mj.task.TaskConfig), e.g. "
                             "wind_speed=[2,2] turbulence_w20=light; repeatable")
    if backend:
        parser.add_argument("--backend", choices=("camera", "analytic"), default="camera",
                            help="observation backend (default camera)")


def _task_kwargs(args) -> dict:
    """The task parameters of --backend, --condition and --set, validated."""
    from .task import TaskConfig
    kwargs = dict(condition=args.condition, **_assignments(args.set, "--set"))
    if getattr(args, "backend", None):
        kwargs.setdefault("observation_backend", args.backend)
    TaskConfig.from_kwargs(**kwargs)
    return kwargs


def _print_glide(result) -> None:
    r = result
    radius = "straight" if r.turn_radius is None else f"{r.turn_radius:8.2f} m"
    print(
        f"engine {r.engine}, brakes L={r.brakes[0]:.2f} R={r.brakes[1]:.2f}, "
        f"{r.duration:.0f} s, wind: {WindField.from_dict(r.wind).describe()}"
    )
    print(
        f"  horizontal speed  {r.horizontal_speed:8.3f} m/s   "
        f"(airspeed {r.horizontal_airspeed:.3f} m/s)"
    )
    print(f"  sink rate         {r.sink_rate:8.3f} m/s")
    print(f"  glide ratio       {r.glide_ratio:8.3f}       (over the air; "
          f"{r.ground_glide_ratio:.3f} over the ground)")
    print(f"  turn rate         {r.turn_rate:8.3f} deg/s (positive = right turn)")
    print(f"  turn radius       {radius}")
    print(f"  angle of attack   {r.angle_of_attack:8.3f} deg")
    print(f"  canopy roll       {r.canopy_roll:8.3f} deg")


def cmd_glide(args) -> int:
    from .physics.glide import glide

    wind = WindField.from_dict({"steady": tuple(args.wind), **_assignments(args.wind_param,
                                                                           "--wind-param")})
    result, _ = glide(brakes=tuple(args.brakes), duration=args.duration, engine=args.engine,
                      wind=wind, timestep=args.timestep)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        _print_glide(result)
    return 0


def cmd_glide_demo(args) -> int:
    from .physics.glide import fly, glide, make_engine
    from .plots import plot_glide_tracks

    print("Steady glide of the Snowflake parafoil (60 s from trim, figures after 30 s):")
    for brakes in ((0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (0.5, 0.5)):
        result, _ = glide(brakes=brakes, duration=60.0)
        _print_glide(result)
    print("\nBrake schedule (start s, left, right):", DEMO_SCHEDULE)
    tracks = {}
    for engine in ("mujoco", "reference"):
        tracks[engine] = fly(make_engine(engine), 40.0, schedule_function())
    gap = float(abs(tracks["mujoco"]["position"] - tracks["reference"]["position"]).max())
    print(f"largest MuJoCo-reference gap in the position of C over 40 s: {gap:.3f} m")
    out = Path(args.out)
    plot_glide_tracks(tracks, DEMO_SCHEDULE, out)
    print(f"ground track written to {out}")
    return 0


def _positive(**values):
    for name, value in values.items():
        if value < 1:
            raise ValueError(f"--{name} must be >= 1, got {value}")


def cmd_evaluate(args) -> int:
    from .evaluation import check_writable, format_table
    from .results import policy_named, policy_task

    _positive(episodes=args.episodes, workers=args.workers)
    if args.json:
        check_writable(args.json)
    env_kwargs = policy_task(args.policy, _task_kwargs(args))
    from .parallel import evaluate_named
    if args.workers > 1 or args.address:
        policy_named(args.policy, env_kwargs)     # a bad name fails here, before workers start
    result = evaluate_named(args.policy, args.episodes, args.seed, env_kwargs,
                            progress=not args.no_progress, **_spread(args))
    print(format_table([result]))
    if args.json:
        print(f"written to {result.save_json(args.json)}")
    return 0


def cmd_results(args) -> int:
    from .learning.policies import SHIPPED_POLICY
    from .results import run_results

    _positive(episodes=args.episodes, workers=args.workers)
    policy = None if args.baselines_only else (Path(args.policy) if args.policy else SHIPPED_POLICY)
    if policy is None and not args.out:
        raise ValueError("--baselines-only needs --out")
    out = Path(args.out) if args.out else (policy if policy.is_dir() else policy.parent)
    task = {k: v for k, v in _task_kwargs(args).items() if k != "condition" or v != "calm"}
    text, recipes = run_results(policy, args.episodes, args.seed, out,
                                baselines_from=Path(args.baselines_from) if args.baselines_from
                                else None, task=task, **_spread(args))
    print(text)
    if args.write_readme:
        from .validation import write_section

        write_section(text, Path(args.write_readme), args.section)
        print(f"written to {args.write_readme}")
        if recipes:
            write_section(recipes, Path(args.experiments), "recipes")
            print(f"recipe comparison written to {args.experiments}")
    return 0


def cmd_robustness(args) -> int:
    from .learning.policies import SHIPPED_POLICY
    from .robustness import run_robustness

    _positive(episodes=args.episodes, workers=args.workers)
    policy = Path(args.policy) if args.policy else SHIPPED_POLICY
    text = run_robustness(policy, args.episodes, args.seed, Path(args.out) if args.out else None,
                          backend=args.backend,
                          policies=args.policies or None, progress=not args.no_progress,
                          task=_assignments(args.set, "--set"), **_spread(args))
    print(text)
    if args.write_readme:
        from .validation import write_section
        write_section(text, Path(args.write_readme), args.section)
        print(f"written to {args.write_readme}")
    return 0


def cmd_render(args) -> int:
    from .results import render_episode

    video, plot, rec = render_episode(args.policy, args.seed, Path(args.out),
                                      Path(args.plot) if args.plot else None, tuple(args.size),
                                      env_kwargs=_task_kwargs(args))
    print(
        f"seed {args.seed}: {rec.outcome_text()}; video {video}"
        + (f", plot {plot}" if plot else "")
    )
    return 0


def cmd_demo(args) -> int:
    from .results import demo

    _positive(episodes=args.episodes)
    print(demo(args.episodes, args.seed, Path(args.out), args.videos))
    return 0


def cmd_bench(args) -> int:
    from .bench import format_text, run

    result = run(quick=args.quick, sections=tuple(args.sections))
    print(json.dumps(result, indent=2) if args.json else format_text(result))
    return 0


def cmd_validate(args) -> int:
    from .validation import report, write_readme

    text = report(quick=args.quick)
    print(text)
    if args.write:
        write_readme(text, Path(args.write))
        print(f"written to {args.write}")
    return 0


def cmd_trim(args) -> int:
    from .physics.trim import find_trim, write_keyframe

    if args.write:
        print(write_keyframe())
    else:
        qpos, qvel, act = find_trim()
        print(json.dumps({"qpos": qpos.tolist(), "qvel": qvel.tolist(), "act": act.tolist()}))
    return 0


def _add_flight_commands(sub) -> None:
    """glide, glide-demo, trim: the flight model."""
    g = sub.add_parser("glide", help="fly open-loop from trim and print steady-state figures")
    g.add_argument("--brakes", nargs=2, type=_finite("brake"), default=[0.0, 0.0],
                   metavar=("L", "R"), help="left and right brake deflection in [0, 1] "
                   "(default 0 0)")
    g.add_argument("--duration", type=_finite("duration"), default=60.0,
                   help="flight time [s] (default 60; figures average the second half)")
    g.add_argument("--engine", choices=("mujoco", "reference"), default="mujoco",
                   help="MuJoCo model or the independent paper-eq.-4 reference (default mujoco)")
    g.add_argument("--wind", nargs=3, type=_finite("wind"), default=[0.0, 0.0, 0.0],
                   metavar=("WX", "WY", "WZ"), help="steady wind, world frame x y z-up [m/s]")
    g.add_argument("--wind-param", action="append", metavar="NAME=VALUE", default=[],
                   help="a parameter of the wind field (alhat_mj.physics.wind.WindField), e.g. "
                        "speed=3 direction=90 shear=log turbulence_w20=7.7 turbulence_seed=1 "
                        "gust_amplitude=[0,2,0] gust_start=10 gust_duration=4; repeatable")
    g.add_argument("--timestep", type=_finite("timestep"), default=None,
                   help="physics timestep [s] (default 0.02, RK4)")
    g.add_argument("--json", action="store_true", help="print the figures as JSON")
    g.set_defaults(func=cmd_glide)
    d = sub.add_parser("glide-demo", help="glide demo: figures for four brake settings and a "
                       "ground-track plot")
    d.add_argument("--out", default="renders/glide_demo.png",
                   help="plot file (default renders/glide_demo.png)")
    d.set_defaults(func=cmd_glide_demo)
    t = sub.add_parser("trim", help="compute the trim state; --write stores it as the MJCF "
                       "keyframe")
    t.add_argument("--write", action="store_true",
                   help="rewrite the trim keyframe in models/parafoil/parafoil.xml")
    t.set_defaults(func=cmd_trim)


def _add_policy_commands(sub) -> None:
    """demo, evaluate: policies on the landing task."""
    dm = sub.add_parser("demo", help="the shipped policy on 20 seeded episodes: table, video, "
                        "trajectory plots")
    dm.add_argument("--episodes", type=int, default=20, help="episodes (default 20)")
    dm.add_argument("--seed", type=int, default=TEST.start,
                    help=f"first episode seed (default {TEST.start}, the test seeds)")
    dm.add_argument("--videos", type=int, default=1, help="episodes to film (default 1)")
    dm.add_argument("--out", default="renders", help="output folder (default renders/)")
    dm.set_defaults(func=cmd_demo)
    ev = sub.add_parser("evaluate", help="deterministic evaluation on seeded episodes, with "
                        "honest statistics")
    ev.add_argument("--policy", default=None, metavar="NAME_OR_PATH",
                    help=f"a baseline ({', '.join(BASELINES)}), a shipped policy folder "
                         "(policy.safetensors + metadata.json), a gated policy's folder "
                         "(gated.json: two policies and the wind speed that switches them), "
                         "an ensemble's folder (ensemble.json: policies whose mean command "
                         "is flown), a critic-guided policy's folder (guided.json: a policy "
                         "flying the proposal its critics rate highest), "
                         "or a training run's folder (its "
                         "best model) / one of its model_N.zip — SB3 archives are pickled: "
                         "only your own (default: the shipped policy)")
    ev.add_argument("--episodes", type=int, default=100, help="episodes (default 100)")
    ev.add_argument("--seed", type=int, default=TEST.start,
                    help=f"seeds S, S+1, ... (default {TEST.start}, the test seeds)")
    _add_task_options(ev)
    ev.add_argument("--json", metavar="FILE", default=None,
                    help="write summary + per-episode records")
    add_parallel_options(ev)
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev.set_defaults(func=cmd_evaluate)


def add_parallel_options(parser) -> None:
    """--workers, --address, --parallel: how an evaluation's episodes are spread."""
    from .parallel import ENGINES
    parser.add_argument("--workers", type=int, default=1,
                        help="workers sharing the episodes: Ray tasks where Ray is installed, "
                             "else local processes (default 1; the records are those of the "
                             "serial run)")
    parser.add_argument("--address", default=None, metavar="HOST:PORT",
                        help="run on the Ray cluster there (default: RAY_ADDRESS, else a local "
                             "instance of --workers CPUs)")
    parser.add_argument("--parallel", choices=ENGINES, default="auto",
                        help="what runs the workers (default auto: Ray if installed)")


def _spread(args) -> dict:
    return dict(workers=args.workers, address=args.address, engine=args.parallel)


def _add_section(parser, default: str) -> None:
    """--section: which marked section --write-readme replaces."""
    parser.add_argument("--section", default=default, help="the section of --write-readme's "
                        f"FILE between <!-- NAME:begin/end --> marks (default {default})")


def _add_test_episodes(parser, per: str) -> None:
    """--episodes and --seed of the published tables (default: the test seeds)."""
    parser.add_argument("--episodes", type=int, default=TEST.count,
                        help=f"episodes per {per} (default {TEST.count})")
    parser.add_argument("--seed", type=int, default=TEST.start,
                        help=f"first test seed (default {TEST.start})")
    add_parallel_options(parser)


def _add_results_commands(sub) -> None:
    """results, render: the published tables and videos."""
    rs = sub.add_parser("results", help="the README results table: every baseline and the "
                        "shipped policy on the test seeds")
    _add_test_episodes(rs, "policy")
    rs.add_argument("--policy", default=None, help="the SAC policy to include (default: shipped)")
    rs.add_argument("--out", default=None, help="folder for results.json / results.md / "
                    "curve.png (default: the policy folder)")
    rs.add_argument("--write-readme", metavar="FILE", nargs="?", const="README.md", default=None,
                    help="replace the results section of FILE (default README.md)")
    rs.add_argument("--experiments", metavar="FILE", default="training/EXPERIMENTS.md",
                    help="with --write-readme, also replace the recipe comparison of FILE "
                         "(default training/EXPERIMENTS.md)")
    _add_section(rs, "results")
    _add_task_options(rs, backend=False)
    rs.add_argument("--baselines-only", action="store_true",
                    help="evaluate only the baselines (into --out/results.json)")
    rs.add_argument("--baselines-from", metavar="JSON", default=None, help="reuse the baseline "
                    "entries (same seeds, episodes) of an earlier results.json")
    rs.set_defaults(func=cmd_results)


    rn = sub.add_parser("render", help="video (and trajectory plot) of one episode")
    rn.add_argument("--policy", default=None, metavar="NAME_OR_PATH", help="as for evaluate")
    rn.add_argument(
        "--seed", type=int, default=TEST.start, help=f"episode seed (default {TEST.start})"
    )
    rn.add_argument(
        "--out", default="renders/episode.mp4", help="video file (default renders/episode.mp4)"
    )
    rn.add_argument(
        "--plot", default=None, metavar="FILE.png", help="also draw the 2D/3D trajectory"
    )
    rn.add_argument("--size", nargs=2, type=int, default=[360, 480], metavar=("H", "W"),
                    help="chase view size in pixels (default 360 480)")
    _add_task_options(rn, backend=False)
    rn.set_defaults(func=cmd_render)


def _add_tool_commands(sub) -> None:
    """bench, validate."""
    b = sub.add_parser("bench", help="benchmark figures as ratios measured in one run")
    b.add_argument("--json", action="store_true", help="print JSON")
    b.add_argument("--quick", action="store_true", help="fewer repetitions (noisier)")
    from .bench import SECTIONS
    b.add_argument("--sections", nargs="+", choices=SECTIONS, default=list(SECTIONS),
                   help="which figures (default all)")
    b.set_defaults(func=cmd_bench)

    v = sub.add_parser(
        "validate",
        help="validation report (glide figures, cross-engine gap, energy, speed) as Markdown",
    )
    v.add_argument("--quick", action="store_true", help="30 s glides and a quick benchmark")
    v.add_argument(
        "--write",
        metavar="FILE",
        nargs="?",
        const="docs/validation.md",
        default=None,
        help="replace the validation section of FILE (default docs/validation.md)",
    )
    v.set_defaults(func=cmd_validate)


def _add_robustness_command(sub) -> None:
    """robustness: every baseline and the shipped policy in every condition."""
    rb = sub.add_parser("robustness", help="every baseline and the shipped policy in calm air, "
                        "with aerodynamic coefficients +-20 %%, breezy and windy (resumable)")
    _add_test_episodes(rb, "cell")
    rb.add_argument("--policy", default=None, help="the SAC policy (default: shipped)")
    rb.add_argument("--policies", nargs="+", default=None, metavar="NAME_OR_PATH",
                    help="evaluate only these (default: every baseline and --policy)")
    rb.add_argument("--backend", choices=("camera", "analytic"), default="camera",
                    help="observation backend (default camera)")
    rb.add_argument("--out", default=None, help="folder for robustness.json / robustness.md "
                    "(default: the policy folder); an interrupted run continues from its json")
    rb.add_argument("--write-readme", metavar="FILE", nargs="?", const="README.md", default=None,
                    help="replace the robustness section of FILE (default README.md)")
    rb.add_argument("--set", action="append", metavar="NAME=VALUE", default=[],
                    help="a task parameter of every cell, the table's world (e.g. "
                         "edge_visible=true); repeatable")
    _add_section(rb, "robustness")
    rb.add_argument("--no-progress", action="store_true", help="no progress bars")
    rb.set_defaults(func=cmd_robustness)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="alhat", description="alhat-mj: a parafoil landing clear of ground hazards — the "
        "flight model, the task, training and evaluation. `alhat COMMAND --help` for each.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_flight_commands(sub)
    _add_policy_commands(sub)
    _add_results_commands(sub)
    _add_robustness_command(sub)
    from .cli_compare import add_compare_command
    add_compare_command(sub)
    _add_tool_commands(sub)
    from .cli_learning import add_learning_commands
    add_learning_commands(sub)
    return parser


#: the modules of the [train] extra (the env, baselines and evaluation work without them)
LEARNING_MODULES = ("torch", "stable_baselines3", "safetensors", "tensorboard")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as exc:  # bad input and PolicyLoadError: one line, no traceback
        print(f"alhat {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        if exc.name not in LEARNING_MODULES:
            raise
        print(f"alhat {args.command}: error: this needs the learning extra ({exc.name} is not "
              f"installed): pip install 'alhat_mj[train]'", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
