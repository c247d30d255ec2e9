"""The robustness table (``alhat robustness``): every baseline and the shipped policy in every
condition of ``CONDITIONS`` — calm air, aerodynamic coefficients +-20 %, the breezy and the
windy condition (``alhat_mj.task.CONDITIONS``) — on the same test episodes.

A cell is one ``evaluate`` of a policy in a condition (deterministic actions, seeds
``seed`` ... ``seed + episodes - 1``, so every cell meets the same hazard fields and starts;
the conditions differ only in the air and the coefficients).  ``robustness.json`` in the output
folder keeps every finished cell (``robustness_wind.png``: the breezy and windy cells as safe
landings against each episode's mean wind speed), written atomically after each, so an
interrupted run continues where it stopped; calm cells are taken from the policy folder's
``results.json`` (``alhat results``) when it holds the same episodes.

``task``: task parameters of every cell on top of the condition's — the *world* the table is
flown in, e.g. ``{"edge_visible": True}`` (the ground beyond the field drawn as hazard,
``docs/task.md``).  A stored cell is reused only if it was flown in the same world and from
the same start (``WORLD_FIELDS`` and the keys of ``task``, ``task.config.as_flown``; a cell
that recorded no task parameters was flown in the paper's world, the task's defaults).
"""

from __future__ import annotations

import json
from pathlib import Path

from .atomic import atomic_write_text
from .task.seeds import TEST

__all__ = ["CONDITIONS", "WORLD_FIELDS", "run_robustness", "format_robustness",
           "plot_robustness_wind", "cell_key"]

#: the table's columns: label -> task parameters (on top of the observation backend)
CONDITIONS = {
    "calm": {},
    "aero ±20 %": {"aero_randomization": 0.2},
    "breezy": {"condition": "breezy"},
    "windy": {"condition": "windy"},
}

#: task parameters that make the world of a table (not the air or the coefficients, which the
#: conditions vary) and the start: a cell is reused only where they agree
WORLD_FIELDS = ("edge_visible", "initial_velocity")


def run_robustness(policy_dir: Path, episodes: int = TEST.count, seed: int = TEST.start,
                   out: Path | None = None, backend: str = "camera", policies=None,
                   progress: bool = True, workers: int = 1, address: str | None = None,
                   engine: str = "auto", task: dict | None = None) -> str:
    """Evaluate ``policies`` (default: every baseline of ``results.BASELINE_ORDER`` and the
    policy in ``policy_dir``) in every condition, in the world of the task parameters ``task``
    (module docstring); returns the Markdown table and writes ``robustness.json`` and
    ``robustness.md`` into ``out`` (default: the policy folder).  ``workers``, ``address``,
    ``engine``: how each cell is spread (``parallel.evaluate_named``)."""
    from .evaluation import EvaluationResult
    from .parallel import evaluate_named
    from .results import BASELINE_ORDER
    world = _world(task)
    out = Path(out) if out is not None else Path(policy_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(policies) if policies is not None else [*BASELINE_ORDER, str(policy_dir)]
    # the policy's cells are keyed "sac", whatever folder it is read from
    labels = {str(policy_dir): "sac"} if policy_dir is not None else {}
    store = out / "robustness.json"
    cells = _load_cells(store, episodes, seed, backend, policy_dir, world)
    for label, condition in CONDITIONS.items():
        env_kwargs = dict(observation_backend=backend, **world, **condition)
        for name in names:
            key = cell_key(label, labels.get(name, name))
            if key in cells:
                continue
            result = evaluate_named(name, episodes, seed, env_kwargs, workers, progress,
                                    address=address, engine=engine)
            cells[key] = dict(result.to_dict(), condition=label)
            _write_atomically(store, dict(episodes=episodes, seed=seed, backend=backend,
                                          world=world, cells=cells))
    results = {k: EvaluationResult.from_dict(v) for k, v in cells.items()}
    text = format_robustness(results, [labels.get(n, n) for n in names], episodes, seed,
                             backend, world, titles={"sac": _title(policy_dir)},
                             options=_policy_option(policy_dir))
    (out / "robustness.md").write_text(text)
    plot_robustness_wind(cells, [labels.get(n, n) for n in names], out / "robustness_wind.png")
    return text


def _wind_tops() -> dict:
    """The table's conditions with a random mean wind -> the top of their range [m/s]."""
    from .task.config import CONDITIONS as NAMED
    return {label: NAMED[task["condition"]]["wind_speed"][1] for label, task in CONDITIONS.items()
            if "condition" in task and NAMED[task["condition"]]["wind_speed"][1] > 0}


def plot_robustness_wind(cells: dict, names, path: Path) -> Path:
    """The robustness cells of the windy conditions as safe landings against each episode's
    mean wind speed (``plots.plot_wind_bins``): where in the wind range each policy fails."""
    from .plots import plot_wind_bins
    panels = {}
    for label, top in _wind_tops().items():
        policies = {n: cells[cell_key(label, n)]["records"] for n in names
                    if cell_key(label, n) in cells}
        if policies:
            n = len(next(iter(policies.values())))
            panels[f"{label} (mean wind 0-{top:g} m/s), {n} test episodes"] = (top, policies)
    return plot_wind_bins(panels, path) if panels else path


def cell_key(condition: str, policy: str) -> str:
    """The key of a table cell in ``cells`` (robustness.json): "LABEL | POLICY"."""
    return f"{condition} | {policy}"


def _is_shipped(policy_dir) -> bool:
    """Whether ``policy_dir`` is the shipped policy's folder (``resources``: no torch)."""
    from .resources import POLICIES, SHIPPED_NAME
    return Path(policy_dir).resolve() == (POLICIES / SHIPPED_NAME).resolve()


def _title(policy_dir) -> str:
    """The row title of the policy's cells: ``sac`` for the shipped policy, else ``sac
    (FOLDER)``."""
    if policy_dir is None or _is_shipped(policy_dir):
        return "sac"
    return f"sac ({Path(policy_dir).name})"


def _policy_option(policy_dir) -> str:
    """``--policy FOLDER`` for the table's command, where the policy is not the shipped one."""
    if policy_dir is None or _is_shipped(policy_dir):
        return ""
    from .results import _relative
    return f" --policy {_relative(policy_dir)}"


def _world(task: dict | None) -> dict:
    """The task parameters ``task`` of a table's world, validated (``TaskConfig``); a condition
    among them is refused (the table's columns are the conditions)."""
    from .task import TaskConfig
    world = dict(task or {})
    if "condition" in world or "aero_randomization" in world:
        raise ValueError(f"robustness task parameters {world!r}: the conditions are the "
                         f"table's columns ({', '.join(CONDITIONS)}); give only the world's "
                         f"parameters (e.g. edge_visible)")
    TaskConfig.from_kwargs(**world)
    return world


def _same_world(entry: dict, world: dict) -> bool:
    """Whether the cell ``entry`` was flown in ``world`` (``WORLD_FIELDS`` and its keys, as
    ``task.config.as_flown`` tells them; a cell without recorded task parameters was flown
    with the task's defaults)."""
    from .task import TaskConfig
    from .task.config import as_flown
    default = TaskConfig().to_dict()
    flown = as_flown(entry.get("task") or {})
    # the world asked for, in the cell's own air (its condition)
    wanted = as_flown({**flown, **{k: default[k] for k in WORLD_FIELDS}, **world})
    return all(flown[k] == wanted[k] for k in {*WORLD_FIELDS, *world})


def _load_cells(store: Path, episodes: int, seed: int, backend: str, policy_dir,
                world: dict | None = None) -> dict:
    """Finished cells of an earlier run with the same episodes in the same world, plus the calm
    cells that the policy folder's results.json holds for them."""
    world, cells = world or {}, {}
    results = Path(policy_dir) / "results.json" if policy_dir is not None else None
    if backend == "camera" and results is not None and results.is_file():
        for entry in json.loads(results.read_text()):
            if (entry["seed"] == seed and entry["episodes"] == episodes
                    and _same_world(entry, world)):
                cells[cell_key("calm", entry["policy"])] = dict(entry, condition="calm")
    if store.is_file():
        saved = json.loads(store.read_text())
        if (saved.get("episodes"), saved.get("seed"), saved.get("backend")) == (
                episodes, seed, backend):
            other = sorted(k for k, v in saved["cells"].items() if not _same_world(v, world))
            if other:
                from .task.config import as_flown
                cell = as_flown(saved["cells"][other[0]].get("task") or {})
                flown = {k: cell[k] for k in WORLD_FIELDS}
                raise ValueError(f"{store} holds cells flown in another world ({other[0]}, ...: "
                                 f"{flown}) than task parameters {world!r}: give another --out "
                                 f"(or the same --set)")
            cells.update(saved["cells"])
    return cells


def _write_atomically(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data))


def format_robustness(results: dict, names, episodes: int, seed: int, backend: str,
                      world: dict | None = None, titles: dict | None = None,
                      options: str = "") -> str:
    """The Markdown table: a row per policy, a column per condition; each cell the safe-landing
    rate with its 95 % Wilson interval, then the hazard and out-of-bounds rates [%].  ``world``:
    the task parameters of every cell (``run_robustness``), named in the heading; ``titles``:
    name -> row title where they differ; ``options``: more options of the command shown."""
    from .results import task_text
    where, sets = task_text(world)
    lines = [f"{episodes} episodes per cell on test seeds {seed}-{seed + episodes - 1}, "
             f"{backend} backend{where}, deterministic actions (`alhat robustness --episodes "
             f"{episodes} --seed {seed}{options}{sets}`); each cell: safe landing % [95% CI], "
             f"then hazard / out-of-bounds %:", "",
             "| policy | " + " | ".join(CONDITIONS) + " |",
             "|---|" + "---|" * len(CONDITIONS)]
    for name in names:
        row = []
        for label in CONDITIONS:
            r = results.get(cell_key(label, name))
            if r is None:
                row.append("-")
                continue
            s = r.summary()
            low, high = s["safe_landing_ci95"]
            row.append(f"{100 * s['safe_landing']:.1f} [{100 * low:.1f}, {100 * high:.1f}] "
                       f"· {100 * s['hazard_landing']:.1f} / {100 * s['out_of_bounds']:.1f}")
        lines.append(f"| {(titles or {}).get(name, name)} | " + " | ".join(row) + " |")
    from .results import camera_note
    note = camera_note({name: (r.task or {}).get("fovy") for k, r in results.items()
                        for name in names if k.endswith(f" | {name}")})
    return "\n".join(lines + (["", note] if note else [])) + "\n"
