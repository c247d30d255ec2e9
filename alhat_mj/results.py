"""The published results: the comparison table, the training curve, episode videos and plots.

* ``run_results`` — every baseline and the SAC policy on the same test episodes (seeds
  1000-1199 by default, camera backend, deterministic actions): ``results.json`` (summaries and
  per-episode records), ``results.md`` (the README table) and ``curve.png`` / the curve's CSV
  (validation safe-landing rate against env steps) in the policy folder.  ``alhat results
  --write-readme`` puts the table into README.md, so no figure there is typed by hand.
* ``render_episode`` — ``alhat render``: one episode's video and trajectory plot.
* ``demo`` — ``alhat demo``: the shipped policy on 20 episodes, table, video and plots.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from .task.seeds import TEST

__all__ = ["run_results", "plot_curve", "archive_curve", "recipe_curves", "trained_in_wind",
           "compare_recipes", "render_episode", "demo", "policy_named", "policy_task",
           "camera_note"]

BASELINE_ORDER = ("straight", "random", "vector-field", "vector-field-seen",
                  "vector-field-seen-ground", "image-heuristic", "circle-heuristic",
                  "drift-heuristic", "map-heuristic")
#: validation curves (``NAME_curve.csv``) and configs (``NAME_config.json``) of the recipes
#: compared with the shipped one
CURVES_DIR = Path(__file__).resolve().parent.parent / "training" / "curves"


def _read_curve(curve_csv: Path) -> list[dict]:
    if not (rows := list(csv.DictReader(Path(curve_csv).read_text().splitlines()))):
        raise ValueError(f"{curve_csv} holds no validation rows")
    return rows


def plot_curve(curve_csv: Path, out: Path, others: dict[str, Path] | None = None,
               windy=(), in_wind: bool = False) -> Path:
    """Validation safe-landing rate (with its 95% Wilson interval) against env steps; the
    curves ``others`` (label -> CSV) are drawn beside it, without their intervals.  The labels
    in ``windy`` (recipes trained and validated in wind, on other episodes) get a panel of their
    own; each panel's legend sits below its axis label, hiding no curve.  ``in_wind``: the
    curve of ``curve_csv`` was trained in wind (it is drawn in that panel, else in calm air's)."""
    import itertools

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = _read_curve(curve_csv)
    x = [int(r["env_steps"]) for r in rows]
    y, lo, hi = ([100 * float(r[k]) for r in rows] for k in ("safe_landing", "safe_low",
                                                             "safe_high"))
    others = dict(others or {})
    groups = [{k: v for k, v in others.items() if k not in windy}]
    if any(k in windy for k in others):
        groups.append({k: v for k, v in others.items() if k in windy})
    fig, axes = plt.subplots(1, len(groups), figsize=(6.5 * len(groups), 4.5), squeeze=False)
    titles = ["calm air", "trained in wind (their own validation episodes)"]
    styles = itertools.cycle(itertools.product(".sv^", ["--", ":"]))
    own = 1 if in_wind and len(groups) > 1 else 0
    for k, (ax, group) in enumerate(zip(axes[0], groups)):
        if k == own:
            ax.fill_between(x, lo, hi, alpha=0.25, label="95% Wilson interval")
            ax.plot(x, y, "o-", label="shipped policy's run" if others else "SAC, validation seeds")
        for label, path in group.items():
            o = _read_curve(path)
            marker, line = next(styles)
            ax.plot([int(r["env_steps"]) for r in o],
                    [100 * float(r["safe_landing"]) for r in o], marker + line, label=label)
        ax.set(xlabel="env steps (0.1 s each)", ylabel="safe landings [%]", ylim=(0, 100),
               title=titles[k] if len(groups) > 1 else None)
        ax.grid(True, alpha=0.4)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3,   # below the label
                  fontsize="x-small").set_in_layout(False)   # the saved figure's bbox holds it
    fig.suptitle("Training curves (validation episodes, deterministic actions)")
    fig.tight_layout()
    fig.savefig(out, dpi=90, bbox_inches="tight", bbox_extra_artists=[
        *fig.get_default_bbox_extra_artists(), *(ax.get_legend() for ax in axes[0])])
    plt.close(fig)
    return out


def archive_curve(run: str | Path, name: str, dest: Path = CURVES_DIR) -> Path:
    """Keep a run's validation curve and config as the compared recipe ``name``."""
    run, dest = Path(run), Path(dest)
    for needed in ("curve.csv", "config.json"):
        if not (run / needed).is_file():
            raise ValueError(f"archive_curve: {run} has no {needed}")
    dest.mkdir(parents=True, exist_ok=True)
    (dest / f"{name}_curve.csv").write_text((run / "curve.csv").read_text())
    (dest / f"{name}_config.json").write_text((run / "config.json").read_text())
    return dest / f"{name}_curve.csv"


def recipe_curves(dest: Path = CURVES_DIR) -> dict[str, tuple[Path, dict]]:
    """name -> (curve CSV, run config) of every archived recipe in ``dest``."""
    found = {}
    for curve in sorted(Path(dest).glob("*_curve.csv")):
        name = curve.name[: -len("_curve.csv")]
        config = curve.with_name(f"{name}_config.json")
        found[name] = (curve, json.loads(config.read_text()) if config.is_file() else {})
    return found


def trained_in_wind(recipes: dict[str, tuple[Path, dict]]) -> set[str]:
    """The names of ``recipe_curves`` entries whose training env is not calm air."""
    return {name for name, (_, cfg) in recipes.items()
            if (cfg.get("env") or {}).get("condition", "calm") != "calm"}


def compare_recipes(recipes: dict[str, tuple[Path, dict]]) -> str:
    """A Markdown table of the validation curves: best and last rate, where, and on what."""
    lines = ["| recipe | validation episodes | env steps | best validation % (at env steps) "
             "| range after the first validation % | last validation % |",
             "|---|---|---|---|---|---|"]
    for name, (curve, config) in recipes.items():
        rows = _read_curve(curve)
        best = max(rows, key=lambda r: float(r["safe_landing"]))
        last = rows[-1]
        lines.append(f"| {name} (action repeat {config.get('action_repeat', '?')}"
                     f"{_recipe_label(config)}) "
                     f"| {config.get('eval_episodes', '?')} | {last['env_steps']} "
                     f"| {100 * float(best['safe_landing']):.0f} ({best['env_steps']}) "
                     f"| {_range(rows[1:])} | {100 * float(last['safe_landing']):.0f} |")
    return "\n".join(lines)


def _recipe_label(config: dict) -> str:
    """What a recipe (a saved ``TrainConfig`` dict) changes, as ", ..." clauses."""
    from .task import TaskConfig
    demo = (f", demonstrations: {config['demo_episodes']} x {config['demo_policy']}"
            if config.get("demo_policy") else "")
    if config.get("demo_policy_calm"):
        demo += f" ({config['demo_policy_calm']} in calm air)"
    if config.get("demo_safe_only"):
        demo += " (safe ones kept)"
    env = config.get("env") or {}
    demo += _env_label(env)
    if config.get("bc_weight") or config.get("demo_policy"):     # 0 said where demos are flown
        demo += f", BC weight {config.get('bc_weight', 0)}"
    from .learning.config import TrainConfig
    for name, text in (("gamma", "discount {:g} per decision"), ("n_steps", "{}-step returns"),
                       ("learning_rate", "learning rate {:g}"), ("batch_size", "batches of {}"),
                       ("gradient_steps", "{} gradient steps per update"),
                       ("geometry_weight", "geometry loss weight {:g}")):
        if config.get(name, getattr(TrainConfig, name)) != getattr(TrainConfig, name):
            demo += ", " + text.format(config[name])           # not the base recipe's
    demo += f", started from {config['init_policy']}" if config.get("init_policy") else ""
    if config.get("drq") is False:
        demo += ", DrQ off"
    if config.get("history"):
        dt = float(env.get("control_timestep", TaskConfig.control_timestep))
        demo += f", frames of {', '.join(f'{k * dt:g}' for k in config['history'])} s ago kept"
    if config.get("wind_estimate"):
        demo += ", own wind estimate seen"
        params = config.get("wind_estimate_params") or {}
        if params:
            from .baselines.drift import DriftEstimate
            demo += (" (refined: STEADY)" if params == DriftEstimate.STEADY else
                     " (" + ", ".join(f"{k} {v}" for k, v in params.items()) + ")")
    for name, text in (("ground_map", "own map of the ground seen"), ("last_action",
                       "last command seen"), ("critic_state", "critic sees the state"),
                       ("critic_wind", "critics see the true wind"),
                       ("demo_rescues", "rescue flights added")):
        demo += f", {text}" if config.get(name) else ""
    if config.get("residual"):
        demo += f", corrects {config['residual']} (scale {config['residual_scale']:g})"
    return demo + (f", seed {config['seed']}" if config.get("seed") else "")


def _env_label(env: dict) -> str:
    """The training task's parameters that a recipe changes (its ``env`` table), as clauses."""
    from .task import TaskConfig
    label = ""
    if env.get("condition", "calm") != "calm":
        label += f", trained {env['condition']}"
        if env.get("calm_fraction"):
            label += f" with {100 * env['calm_fraction']:g} % of episodes calm"
        if isinstance(w20 := env.get("turbulence_w20"), (list, tuple)):   # a range
            label += f", turbulence W20 drawn in {w20[0]}-{w20[1]}"
    label += (f", {env['fovy']:g}° camera" if env.get("fovy") else "") + (
        ", world edge visible" if env.get("edge_visible") else "")
    if env.get("edge_visible") and env.get("edge_in_reward") is False:
        label += " (not in the reward)"
    if env.get("initial_velocity") == "trim-air":     # recipes before it started "trim"
        label += ", air-relative start"
    for name, text in (("touchdown_margin", ", touchdown margin {:g} m"),
                       ("mask_shape", ", {} reward mask"), ("camera_pitch", ", camera tilt {:g}°"),
                       ("tailwind_penalty", ", tailwind charged {:g} per m/s"),
                       ("steering_penalty", ", flips and exits cost {:g} r_fail")):
        if env.get(name) and env[name] != getattr(TaskConfig, name):   # not at its default
            label += text.format(env[name])
    return label


def run_results(policy_dir: Path | None, episodes: int = TEST.count, seed: int = TEST.start,
                out: Path | None = None, progress: bool = True,
                baselines_from: Path | None = None, task: dict | None = None,
                workers: int = 1, address: str | None = None,
                engine: str = "auto") -> tuple[str, str]:
    """Evaluate the baselines and the policy on the same episodes; returns (the README's
    results section, the recipe comparison table of ``training/EXPERIMENTS.md``; "" without a
    training curve) and writes ``results.json``, ``results.md`` and ``curve.png`` into ``out``
    (default: the policy folder).  ``baselines_from`` may name a results.json of an earlier
    run of this function whose baseline entries (same seeds and episode count) are reused
    instead of re-run (the baselines do not change when a policy is retrained).  ``task``:
    task parameters (e.g. ``condition``) of the episodes, camera backend.  ``workers``,
    ``address``, ``engine``: how each evaluation is spread (``parallel.evaluate_named``)."""
    from .evaluation import format_table
    from .task import TaskConfig
    env_kwargs = dict(observation_backend="camera", **(task or {}))
    config = TaskConfig.from_kwargs(**env_kwargs).to_dict()

    if policy_dir is None and out is None:
        raise ValueError("run_results: give out= when evaluating the baselines only")
    out = Path(out) if out is not None else Path(policy_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = BASELINE_ORDER if policy_dir is None else (*BASELINE_ORDER, str(policy_dir))
    results = _evaluate_all(names, episodes, seed, out, progress, env_kwargs,
                            _cached_baselines(baselines_from, episodes, seed, config),
                            dict(workers=workers, address=address, engine=engine))
    table = format_table(results)
    if policy_dir is None:
        return table + "\n", ""
    where, sets = task_text(task)
    lines = [
        f"{episodes} episodes on test seeds {seed}-{seed + episodes - 1}, camera backend"
        f"{where}, deterministic actions (`alhat results --episodes {episodes} --seed {seed}"
        f"{sets}`):",
        "",
        table,
        "",
        _differences({r.policy: r for r in results}, results[-1]),
    ]
    note = camera_note({r.policy: (r.task or {}).get("fovy") for r in results})
    if note:
        lines += ["", note]
    meta_file = Path(policy_dir) / "metadata.json"
    meta = json.loads(meta_file.read_text()) if meta_file.is_file() else {}
    if meta:
        lines += ["", _shipped_text(meta, meta_file)]
    curve_lines, recipes = _curve_section(Path(policy_dir), out, meta)
    lines += curve_lines
    text = "\n".join(lines) + "\n"
    (out / "results.md").write_text(text + (f"\n{recipes}" if recipes else ""))
    return text, recipes


def task_text(task: dict | None) -> tuple[str, str]:
    """(", task parameters a=1, b=true" or ", the paper's world (task defaults)", the
    ``--set`` options that give them) for a table's heading."""
    items = [(k, json.dumps(v)) for k, v in (task or {}).items()]
    if not items:
        return ", the paper's world (task defaults)", ""
    return (", task parameters " + ", ".join(f"{k}={v}" for k, v in items),
            "".join(f" --set {k}={v}" for k, v in items))


def _curve_section(policy_dir: Path, out: Path, meta: dict) -> tuple[list[str], str]:
    """The training-curve plot (``curve.png`` in ``out``) of the policy in ``policy_dir`` beside
    the archived recipes: (the README lines, the recipe comparison table); nothing without a
    ``curve.csv``."""
    curve = policy_dir / "curve.csv"
    if not curve.is_file():
        return [], ""
    stem = Path(meta.get("recipe") or "default").stem
    others = {k: v for k, v in recipe_curves().items() if k != stem}   # not twice
    config = _as_shipped(meta.get("config", {}))
    plot_curve(curve, out / "curve.png", {name: c for name, (c, _) in others.items()},
               windy=trained_in_wind(others),
               in_wind=bool(trained_in_wind({stem: (curve, config)})))
    lines = [
        "",
        f"Training curve: `{_relative(out / 'curve.png')}`, data "
        f"`{_relative(curve)}`; other recipes compared in `training/EXPERIMENTS.md`.",
        "",
        f"![training curve]({_relative(out / 'curve.png')})",
    ]
    return lines, compare_recipes({f"{stem}, shipped": (curve, config), **others}) + "\n"


def _as_shipped(config: dict) -> dict:
    """The shipped policy's config for its label: a "shipped" it started from or was taught by
    was the policy shipped before it."""
    before = "the policy shipped before it"
    return {k: (before if k in ("init_policy", "demo_policy", "demo_policy_calm")
                and v == "shipped" else v) for k, v in config.items()}


def _cached_baselines(path: Path | None, episodes: int, seed: int, config: dict) -> dict:
    """policy -> entry of an earlier results.json with the same seeds, episode count and task
    parameters ``config`` (an entry without them was flown in the default task; a parameter
    added since an entry was written takes its default, which keeps the earlier episodes;
    ``task.config.as_flown``)."""
    if path is None or not Path(path).is_file():
        return {}
    from .task import TaskConfig
    from .task.config import as_flown
    default = TaskConfig.from_kwargs(observation_backend="camera").to_dict()
    return {e["policy"]: e for e in json.loads(Path(path).read_text())
            if e["seed"] == seed and e["episodes"] == episodes
            and as_flown({**default, **(e.get("task") or {})}) == as_flown(config)}


def policy_task(name, env_kwargs: dict | None = None) -> dict:
    """``env_kwargs`` with the camera the policy ``name`` was trained with where they set none
    (``learning.policies.policy_camera``; a baseline: unchanged, without importing torch)."""
    from .baselines import BASELINES
    env_kwargs = dict(env_kwargs or {})
    if name is not None and str(name) in BASELINES:
        return env_kwargs
    from .learning.policies import policy_camera
    return {**policy_camera(name), **env_kwargs}


def policy_named(name, env_kwargs: dict | None = None, seed: int = 0):
    """A baseline by name (without importing the learning, so without torch), else
    ``learning.policies.load_policy`` (a saved policy, a run; None: the shipped policy)."""
    from .baselines import BASELINES, make_baseline
    if name is not None and str(name) in BASELINES:
        return make_baseline(str(name), seed=seed)
    from .learning.policies import load_policy
    return load_policy(name, env_kwargs, seed=seed)


def _evaluate_all(names, episodes: int, seed: int, out: Path, progress: bool, env_kwargs: dict,
                  cached: dict, spread: dict | None = None):
    """The ``EvaluationResult`` of every policy name in the env of ``env_kwargs`` (each spread
    as ``spread`` says: ``parallel.evaluate_named``'s workers, address, engine); results.json
    is rewritten after each, so an interrupted run keeps what it finished."""
    from .evaluation import EvaluationResult
    from .parallel import evaluate_named

    results = []
    for name in names:
        if name in cached:
            results.append(EvaluationResult.from_dict(cached[name]))
            continue
        results.append(evaluate_named(name, episodes, seed, env_kwargs, progress=progress,
                                      **(spread or {})))
        (out / "results.json").write_text(json.dumps([r.to_dict() for r in results], indent=1))
    (out / "results.json").write_text(json.dumps([r.to_dict() for r in results], indent=1))
    return results


def camera_note(fovy_by_name: dict) -> str:
    """The sentence under a table whose policies fly different cameras (``fovy_by_name``: each
    row's angle of view [deg], from its results' task), "" where all fly the same: a saved
    policy flies the camera it was trained with (``policy_task``)."""
    from .task import TaskConfig
    default = TaskConfig.fovy
    other = {n: f for n, f in fovy_by_name.items() if f is not None and f != default}
    if not other:
        return ""
    rows = ", ".join(f"`{n}` a {f:g}°" for n, f in other.items())
    return (f"Cameras: {rows} angle of view (`fovy`, the one it was trained with); the other "
            f"rows the task's {default:g}° (paper Table 1).")


def _differences(by: dict, sac) -> str:
    """The sentence of safe-landing differences under the table [percentage points], each
    with the exact McNemar p-value of the paired outcomes on the shared seeds (``by``: the
    ``EvaluationResult`` of each policy name; ``sac``: the SAC policy's)."""
    from .evaluation import paired_comparison

    def diff(a, b):
        r = paired_comparison(a, b)
        return f"{r['difference_pp']:+.1f} (exact McNemar p = {r['mcnemar_p']:.2g})"

    vf = by["vector-field"]
    return (
        f"SAC minus straight: {diff(sac, by['straight'])} percentage points of safe "
        f"landings; SAC minus vector-field: {diff(sac, vf)}; SAC minus circle-heuristic "
        f"(the best frames-only law): {diff(sac, by['circle-heuristic'])}; knowing only "
        f"what the camera has shown so far (remembered and placed without error), the "
        f"vector-field law minus itself with the map: {diff(by['vector-field-seen'], vf)} "
        f"(vector-field-seen), {diff(by['vector-field-seen-ground'], vf)} when it also "
        f"refuses touchdown points on ground no frame has shown (vector-field-seen-ground)."
    )


def _shipped_text(meta: dict, meta_file: Path) -> str:
    """Where the shipped policy comes from, from its metadata."""
    from .learning.policies import DEFAULT_RECIPE
    best = meta.get("best_validation") or {}
    shipped = meta.get("validation") or {}
    prov = meta.get("provenance") or {}
    decisions = meta.get("trained_decisions") or 0
    this = (
        f"this model's validation {100 * shipped['safe_landing']:.0f} % at "
        f"{shipped['decisions']} decisions, the run's best "
        if shipped and shipped != best
        else "best validation "
    )
    return (
        f"The shipped policy (`{_relative(meta_file)}`): {meta.get('source')} of a run of "
        f"{meta.get('trained_decisions')} decisions ({decisions * meta['action_repeat']} "
        f"env steps) with `{meta.get('recipe') or DEFAULT_RECIPE}`, seed {meta.get('seed')}, "
        f"{(meta.get('wall_s') or 0) / 60:.0f} min of wall time learning on this 2-core machine"
        f"{_demo_time(meta)}, "
        f"peak memory {(meta.get('peak_rss_mb') or 0) / 1024:.2f} GB; "
        + this
        + f"{100 * best.get('safe_landing', float('nan')):.0f} % at {best.get('decisions')} "
        f"decisions; trained at commit {str(prov.get('commit'))[:10]}"
        f"{' (with uncommitted changes)' if prov.get('dirty') else ''}."
    )


def _demo_time(meta: dict) -> str:
    """How long the run's demonstrations took, where it flew any (runs before session 19 did
    not time them)."""
    demos = meta.get("demonstrations") or {}
    if not demos:
        return ""
    if "wall_s" not in demos:
        return " (the demonstration episodes before it untimed)"
    return f" after {demos['wall_s'] / 60:.0f} min of demonstration episodes"


def _relative(path: Path) -> str:
    root = Path(__file__).resolve().parent.parent
    try:
        return Path(path).resolve().relative_to(root).as_posix()
    except ValueError:
        return Path(path).as_posix()


def _range(rows: list[dict]) -> str:
    if not rows:
        return "-"
    rates = [100 * float(r["safe_landing"]) for r in rows]
    return f"{min(rates):.0f}-{max(rates):.0f}"


def render_episode(
    policy_name,
    seed: int,
    video: Path,
    plot: Path | None = None,
    size=(360, 480),
    env_kwargs: dict | None = None,
):
    """Film one episode: mp4 (chase view + agent frames + outcome) and optional plot."""
    import gymnasium as gym

    from .plots import plot_episode
    from .rendering import check_video_path, record_episode, write_video
    from .task import ENV_ID

    video = check_video_path(video)
    env_kwargs = policy_task(policy_name, env_kwargs)
    policy = policy_named(policy_name, env_kwargs)
    env = gym.make(ENV_ID, render_mode="rgb_array", render_size=tuple(size), **env_kwargs)
    try:
        rec = record_episode(env, policy, seed)
    finally:
        env.close()
    write_video(rec, video)
    if plot is not None:
        plot_episode(rec, plot)
    return video, plot, rec


def demo(
    episodes: int = 20, seed: int = TEST.start, out: Path = Path("renders"), videos: int = 1
) -> str:
    """The README's main job: the shipped policy on ``episodes`` seeded episodes."""
    import gymnasium as gym

    from .evaluation import evaluate, format_table
    from .plots import plot_episodes
    from .rendering import record_episode
    from .task import ENV_ID

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env_kwargs = policy_task(None)                # the shipped policy's own camera
    policy = policy_named(None, env_kwargs)
    result = evaluate(policy, episodes=episodes, seed=seed, env_kwargs=env_kwargs, progress=True)
    lines = [
        f"Shipped policy on {episodes} episodes (seeds {seed}-{seed + episodes - 1}):",
        "",
        format_table([result]),
        "",
    ]
    for k in range(videos):
        video, _, rec = render_episode(
            None, seed + k, out / f"demo_seed{seed + k}.mp4", out / f"demo_seed{seed + k}.png"
        )
        lines.append(f"seed {seed + k}: {rec.outcome_text()} -> {video}")
    env = gym.make(ENV_ID, **env_kwargs)
    recs = [
        record_episode(env, policy, seed + k, video=False)
        for k in range(min(6, episodes))
    ]
    env.close()
    grid = plot_episodes(recs, out / "demo_tracks.png")
    lines.append(f"ground tracks of {len(recs)} episodes -> {grid}")
    return "\n".join(lines)
