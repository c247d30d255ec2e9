"""The validation report: glide figures of both engines against the published Snowflake
figures, the cross-engine gap, energy conservation and the benchmark ratios, as Markdown.

``alhat validate`` prints it; ``alhat validate --write`` puts it between the
``<!-- validation:begin -->`` and ``<!-- validation:end -->`` markers of docs/validation.md, so
every figure there comes from this command.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from . import bench
from .physics import FlightConfig, FlightModel
from .physics.glide import DEMO_SCHEDULE, fly, glide, make_engine, schedule_function

__all__ = ["report", "write_readme"]

SETTINGS = ((0.0, 0.0), (0.0, 0.5), (0.5, 0.5), (0.0, 1.0), (1.0, 0.0))


def _fmt(x, spec=".2f"):
    return "straight" if x is None else format(x, spec)


def energy_drift(timestep: float = 0.005, duration: float = 10.0) -> float:
    """Largest relative change of kinetic energy (bodies + apparent mass) with gravity,
    aerodynamics and the yaw joint off, RK4, from a tumbling initial state."""
    cfg = FlightConfig(scene=False, gravity=False, aerodynamics=False, yaw_joint=False,
                       timestep=timestep)
    sim = FlightModel(config=cfg)
    sim.data.qvel[:] = [3, -1, 2, 0.8, -0.5, 1.2, 0.6, 0.9, -0.7]
    sim._forward()
    e0 = sim.kinetic_energy()
    drift = 0.0
    per = int(round(0.2 / timestep))
    for _ in range(int(round(duration / 0.2))):
        sim.step(per)
        drift = max(drift, abs(sim.kinetic_energy() / e0 - 1.0))
    sim.close()
    return drift


def report(quick: bool = False) -> str:
    """The validation report as Markdown: glide figures of both engines, cross-engine gap,
    energy drift, and the benchmark (``quick``: 30 s glides, a quick benchmark)."""
    duration = 30.0 if quick else 60.0
    lines = _glide_table(duration) + _agreement()
    b = bench.run(quick=quick)
    return "\n".join(lines + _speed_tables(b)) + "\n"


def _glide_table(duration: float) -> list[str]:
    """The open-loop glide table of both engines and their largest relative difference."""
    lines = [
        f"Open-loop glides from the trim keyframe, {duration:.0f} s, no wind, figures averaged "
        "over the second half (`alhat glide --brakes L R [--engine reference]`):",
        "",
        "| brakes L, R | engine | horizontal speed [m/s] | sink [m/s] | glide ratio "
        "| turn rate [deg/s] | turn radius [m] | alpha [deg] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    worst = 0.0
    for brakes in SETTINGS:
        rows = {}
        for engine in ("mujoco", "reference"):
            r = glide(brakes, duration=duration, engine=engine)[0]
            rows[engine] = r
            lines.append(
                f"| {brakes[0]:.1f}, {brakes[1]:.1f} | {engine} | {r.horizontal_speed:.3f} | "
                f"{r.sink_rate:.3f} | {r.glide_ratio:.3f} | {r.turn_rate:+.2f} | "
                f"{_fmt(r.turn_radius)} | {r.angle_of_attack:.2f} |"
            )
        for name in ("horizontal_speed", "sink_rate", "glide_ratio"):
            a, b = getattr(rows["mujoco"], name), getattr(rows["reference"], name)
            worst = max(worst, abs(a - b) / abs(b))
    lines += [
        "",
        "Published Snowflake figures (docs/physics.md section 2): 7.2 m/s, 3.66 m/s sink, "
        "glide 2 : 1, minimum turn radius 15.2 m.",
        f"Largest relative MuJoCo-reference difference of speed, sink and glide ratio: "
        f"{worst:.1e}.",
    ]
    return lines


def _agreement() -> list[str]:
    """Cross-engine gap along the demo brake schedule; energy drift of the apparent mass."""
    lines = []
    tracks = {
        e: fly(make_engine(e), 20.0, schedule_function(DEMO_SCHEDULE))
        for e in ("mujoco", "reference")
    }
    gap = np.linalg.norm(tracks["mujoco"]["position"] - tracks["reference"]["position"], axis=1)
    lines.append(
        f"Confluence-point gap after 20 s of the demo brake schedule: {gap[-1]:.1e} m "
        f"(largest on the way {gap.max():.1e} m)."
    )
    lines.append(
        f"Energy conservation of the apparent-mass scheme (RK4, 5 ms, 10 s, tumbling, no "
        f"gravity / aerodynamics / yaw joint): largest relative drift {energy_drift():.1e}."
    )
    return lines


def _speed_tables(b: dict) -> list[str]:
    """The benchmark's physics, task and training figures as Markdown tables."""
    p = b["physics"]
    lines = [
        "",
        f"Speed (`alhat bench`, {p['integrator']} at {p['timestep_s'] * 1e3:.0f} ms, "
        f"Python {b['machine']['python']}, MuJoCo {b['machine']['mujoco']}, this project's "
        f"2-core machine):",
        "",
        "| figure | value |",
        "|---|---|",
        *[f"| full model step (aerodynamics + implicit apparent mass), {impl} callback | "
          f"{q['full_step_us']:.1f} µs ({q['full_over_bare']:.2f} x the bare step) |"
          for impl, q in p.get("implementations", {}).items()],
        f"| bare `mj_step` of the same MJCF | {p['bare_step_us']:.1f} µs |",
        f"| ratio full / bare (default callback, {p.get('callback', '?')}) | "
        f"{p['full_over_bare']:.2f} |",
        f"| physics seconds per wall second | {p['physics_seconds_per_wall_second']:.0f} |",
        f"| reference engine step / MuJoCo model step | {p['reference_over_full']:.1f} |",
    ]
    t = b["task"]
    lines += [
        "",
        f"Landing task (`alhat bench`, defaults: {t['image_size'][0]} x {t['image_size'][1]} "
        f"frames, {t['n_hazards']} hazards, 0.1 s control step, random brakes, resets included, "
        f"one process):",
        "",
        "| figure | value |",
        "|---|---|",
        *[f"| env steps per second, {impl} callback: camera / analytic | "
          f"{q['env_steps_per_s_camera']:.0f} / {q['env_steps_per_s_analytic']:.0f} |"
          for impl, q in t.get("implementations", {}).items()],
        f"| env steps per second, camera backend | {t['env_steps_per_s_camera']:.0f} "
        f"({t.get('camera_of_limit', float('nan')):.0%} of this machine's limit, "
        f"{t.get('limit_steps_per_s_camera', float('nan')):.0f}: 5 bare steps + 1 frame) |",
        f"| env steps per second, analytic backend | {t['env_steps_per_s_analytic']:.0f} "
        f"({t.get('analytic_of_limit', float('nan')):.0%} of the limit, "
        f"{t.get('limit_steps_per_s_analytic', float('nan')):.0f}) |",
        f"| camera / analytic step cost | {t['camera_over_analytic_step_cost']:.2f} |",
        f"| render per frame (camera) | {t['render_ms_per_frame']:.2f} ms |",
        f"| analytic frame | {t['analytic_frame_ms']:.2f} ms |",
        f"| camera step: physics / render / reward / other | {t['share_physics']:.0%} / "
        f"{t['share_render']:.0%} / {t['share_reward']:.0%} / {t['share_other']:.0%} |",
    ]
    r = b["training"]
    lines += [
        "",
        f"Training (`alhat bench`, the default recipe `{r['config']}`, {r['torch_threads']} "
        "torch thread):",
        "",
        "| figure | value |",
        "|---|---|",
        f"| gradient steps per second | {r['gradient_steps_per_s']:.1f} |",
        f"| env steps per second while training | {r['env_steps_per_s_training']:.1f} |",
    ]
    return lines + _scale_table(b)


def _scale_table(b: dict) -> list[str]:
    """The scale-out figures (``bench_scale``) as a Markdown table."""
    e, c, s = b.get("evaluation"), b.get("collection"), b.get("sweep")
    rows = []
    if e:
        rows += [f"| evaluation, {e['episodes']} windy episodes: {e['workers']} local processes / "
                 f"serial | {e['processes_over_serial']:.2f} ({e['processes_s']:.1f} s / "
                 f"{e['serial_s']:.1f} s; records identical: {e['processes_records_identical']}) |"]
        if "ray_warm_s" in e:
            rows += [f"| the same, {e['workers']} Ray tasks / serial: cold workers, warm workers | "
                     f"{e['ray_cold_over_serial']:.2f}, {e['ray_warm_over_serial']:.2f} (records "
                     f"identical: {e['ray_records_identical']}; Ray's start "
                     f"{e['ray_start_s']:.1f} s apart) |"]
    if c:
        rows += [f"| training-env transitions per second, {backend} backend, n_envs {n} | "
                 f"{rate:.0f} (x{c['speedup'][backend][n]:.2f}) |"
                 for backend, rates in c["transitions_per_s"].items()
                 for n, rate in rates.items()]
    if s and "skipped" not in s:
        rows += [f"| sweep of {s['seeds']} seeds ({s['decisions']}-decision config, "
                 f"{s['cpus']} CPUs) / {s['seeds']} sequential runs | "
                 f"{s['sweep_over_sequential']:.2f} ({s['sweep_s']:.1f} s / "
                 f"{s['sequential_s']:.1f} s; with the {s['ray_start_s']:.1f} s of Ray's start, "
                 f"if this run paid it, {s['sweep_with_start_over_sequential']:.2f}) |"]
    if not rows:
        return []
    return ["", "Scale-out (`alhat bench`, ratios of wall times in one run on the same cores):",
            "", "| figure | value |", "|---|---|", *rows]


def write_section(text: str, path: Path = Path("README.md"), name: str = "validation") -> None:
    """Replace what stands between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->``."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    content = path.read_text()
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if not pattern.search(content):
        raise ValueError(f"{path} has no {begin} ... {end} section")
    path.write_text(pattern.sub(lambda _: f"{begin}\n{text}{end}", content))


def write_readme(text: str, path: Path = Path("docs/validation.md")) -> None:
    """Replace the validation section of ``path`` (``alhat validate --write``)."""
    write_section(text, path, "validation")
