"""Diagnostic (it chooses nothing; it reads the simulator's truth): what kind of failure each
of a policy's failed episodes is (session 23).

It flies ``--policy`` on ``--episodes`` seeds from ``--seed`` (camera backend and the policy's
own camera unless ``--set`` says otherwise), records at every control step (0.1 s) the
payload's height [m], the clearance [m] of its ground point (world-frame (x, y), signed
distance to the nearest hazard boundary, ``HazardField.clearance``, negative inside) and the
brake deflections (0..1), and files every failure under one kind:

* ``hazard, over it 10 s before`` — a hazard landing whose ground point was already inside a
  hazard ``LOOKBACK`` s before touchdown (the decision was lost higher up);
* ``hazard, entered in the last 10 s`` — over clear ground then, inside at touchdown (a late
  drift or a near miss);
* ``flip, one-sided brake`` — a flip (canopy roll or pitch beyond ``flip_threshold``) with the
  brakes' mean difference over the last ``BRAKE_WINDOW`` s at least ``SPIRAL`` (a spiral);
* ``flip, deep brake`` — a flip with both brakes' mean over that window at least ``DEEP`` (a
  stall in a flare);
* ``flip, other``, ``out of bounds``, ``time limit``.

It prints the kinds with the median mean-wind speed [m/s] and the median height [m] where the
episode ended.  ``--json`` writes the per-episode rows; ``--against OTHER.json`` (another
policy's rows on the same seeds) adds which of these failures the other policy landed, and
how many episodes either policy lands (the union) and neither does.

    python training/diagnostics/failure_anatomy.py --policy shipped --condition windy \
        --set edge_visible=true --seed 25600 --episodes 400 --workers 2 --json A.json
    python training/diagnostics/failure_anatomy.py --policy vector-field --condition windy \
        --set edge_visible=true --seed 25600 --episodes 400 --workers 2 --json B.json \
        --against A.json
"""

from __future__ import annotations

import argparse
import json
from functools import partial
from pathlib import Path

import numpy as np

from alhat_mj.atomic import atomic_write_text
from alhat_mj.cli import _add_task_options, _task_kwargs
from alhat_mj.evaluation import SampledPolicy, check_writable, evaluate
from alhat_mj.parallel import map_chunks
from alhat_mj.results import policy_named, policy_task

#: seconds before touchdown at which a hazard landing's ground point is looked at
LOOKBACK = 10.0
#: seconds before a flip over which the brakes are averaged
BRAKE_WINDOW = 2.0
#: mean |left - right| brake over that window at or above which a flip is a spiral
SPIRAL = 0.5
#: mean of both brakes' smaller deflection over that window at or above which a flip is a stall
DEEP = 0.7

KINDS = ("hazard, over it 10 s before", "hazard, entered in the last 10 s",
         "flip, one-sided brake", "flip, deep brake", "flip, other", "out of bounds",
         "time limit")


def classify(outcome: str, clearance: np.ndarray, brakes: np.ndarray, dt: float) -> str | None:
    """The kind (``KINDS``) of an episode that ended with ``outcome``, from its per-step
    clearance [m] (T,) and brake deflections (T, 2) at control timestep ``dt`` [s]; None for a
    safe landing."""
    if outcome == "safe_landing":
        return None
    if outcome == "hazard_landing":
        back = max(0, len(clearance) - 1 - int(round(LOOKBACK / dt)))
        return KINDS[0] if clearance[back] < 0 else KINDS[1]
    if outcome == "flipped":
        tail = np.asarray(brakes)[-max(1, int(round(BRAKE_WINDOW / dt))):]
        if np.mean(np.abs(tail[:, 0] - tail[:, 1])) >= SPIRAL:
            return KINDS[2]
        return KINDS[3] if np.mean(tail.min(axis=1)) >= DEEP else KINDS[4]
    if outcome == "out_of_bounds":
        return KINDS[5]
    return KINDS[6]


def step_sample(env) -> tuple:
    """(height [m], clearance [m], left brake, right brake) of the payload at one control step
    (world frame; brakes the actual deflections, 0..1)."""
    p = env.physics.payload_position()
    left, right = np.asarray(env.physics.brake_deflection(), dtype=float).reshape(2)
    return (p[2], env.task.hazards.clearance(p[:2]), left, right)


def fly(policy: str, env_kwargs: dict, seed: int, episodes: int) -> list[dict]:
    """One row per episode: seed, outcome, kind (None when safe), mean-wind speed [m/s] and the
    height [m] at the last control step."""
    import torch
    torch.set_num_threads(1)
    env_kwargs = policy_task(policy, env_kwargs)          # a saved policy's own camera
    recorder = SampledPolicy(policy_named(policy, env_kwargs), step_sample)
    result = evaluate(recorder, episodes, seed, env_kwargs=env_kwargs)
    dt = float(result.task["control_timestep"])
    rows = []
    for record, track in zip(result.records, recorder.tracks):
        track = np.asarray(track, dtype=float)
        rows.append(dict(seed=record.seed, outcome=record.outcome,
                         kind=classify(record.outcome, track[:, 1], track[:, 2:], dt),
                         wind_speed=record.wind_speed, end_height=float(track[-1, 0])))
    return rows


def fly_parallel(policy: str, env_kwargs: dict, seed: int, episodes: int,
                 workers: int) -> list[dict]:
    """``fly`` over ``workers`` local processes (``alhat_mj.parallel.map_chunks``), rows in seed
    order (the chunks are contiguous seed ranges, returned in order)."""
    if workers == 1:
        return fly(policy, env_kwargs, seed, episodes)
    parts = map_chunks(partial(fly, policy, env_kwargs), episodes, seed, workers,
                       bar=policy, what="failure_anatomy")
    return [row for part in parts for row in part]


def report(rows: list[dict], against: list[dict] | None = None) -> str:
    """A markdown table of the failure kinds of ``rows``; with ``against`` (rows of another
    policy on the same seeds), how many of each kind it landed, and the union."""
    other = None if against is None else {r["seed"]: r["outcome"] for r in against}
    if other is not None and set(other) != {r["seed"] for r in rows}:
        raise ValueError("--against: the two files do not hold the same seeds")
    safe = sum(r["kind"] is None for r in rows)
    head = "| kind | episodes | median wind [m/s] | median end height [m] |"
    lines = [f"safe landings {safe} / {len(rows)}", "",
             head + (" the other landed |" if other else ""),
             "|---|---|---|---|" + ("---|" if other else "")]
    for kind in KINDS:
        group = [r for r in rows if r["kind"] == kind]
        if not group:
            continue
        wind = np.median([r["wind_speed"] or 0.0 for r in group])
        line = (f"| {kind} | {len(group)} | {wind:.1f} | "
                f"{np.median([r['end_height'] for r in group]):.1f} |")
        if other:
            line += f" {sum(other[r['seed']] == 'safe_landing' for r in group)} |"
        lines.append(line)
    if other:
        either = sum(r["kind"] is None or other[r["seed"]] == "safe_landing" for r in rows)
        lines += ["", f"either policy lands {either} / {len(rows)} "
                      f"({100.0 * either / len(rows):.1f} %), neither {len(rows) - either}"]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default="shipped",
                        help="a baseline, 'shipped', a policy name or folder")
    _add_task_options(parser)            # --condition, --set, --backend, as alhat evaluate's
    parser.set_defaults(condition="windy")
    parser.add_argument("--seed", type=int, default=25600)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--workers", type=int, default=1, help="local processes (default 1)")
    parser.add_argument("--json", default=None, help="write the per-episode rows here")
    parser.add_argument("--against", default=None,
                        help="another policy's --json rows on the same seeds")
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers must be >= 1, got {args.workers}")
    if args.json:
        check_writable(args.json)
    against = None
    if args.against:                      # read and checked before the flights, not after
        try:
            against = json.loads(Path(args.against).read_text())
            seeds = {int(r["seed"]) for r in against}
        except (OSError, ValueError, KeyError, TypeError) as exc:
            parser.error(f"--against {args.against!r}: not a --json file of this script ({exc})")
        if seeds != set(range(args.seed, args.seed + args.episodes)):
            parser.error(f"--against {args.against!r} holds other seeds than --seed {args.seed} "
                         f"--episodes {args.episodes}")
    rows = fly_parallel(args.policy, _task_kwargs(args), args.seed, args.episodes, args.workers)
    if args.json:
        atomic_write_text(args.json, json.dumps(rows, indent=1))
    print(report(rows, against))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
