"""Diagnostic (it chooses nothing; it reads the simulator's truth): whether a policy lands
into the wind, by outcome (session 33).

It flies ``--policy`` on ``--episodes`` episodes from ``--seed`` (camera backend and the policy's
own camera unless ``--set`` says otherwise) and, at every control step, takes the tailwind
component w . h [m/s]: the episode's mean wind at its reference height
(``WindField.mean_vector``, world frame) along the canopy's horizontal heading h; negative is a
headwind.  Of the episodes whose mean wind is at least ``--min-wind`` [m/s] it prints, by outcome,
how many there are, the share whose tailwind averaged over the last ``--last`` seconds is below
zero (into the wind), and that average; ``--json`` writes one row per episode.

    python training/diagnostics/touchdown_heading.py --policy shipped --condition windy \\
        --set edge_visible=true --seed 58740 --episodes 400 --workers 2
"""

from __future__ import annotations

import argparse
import json
import math
from functools import partial

import numpy as np

from alhat_mj.checks import integer_parameter
from alhat_mj.cli import _add_task_options, _task_kwargs
from alhat_mj.evaluation import SampledPolicy, evaluate
from alhat_mj.parallel import map_chunks
from alhat_mj.results import policy_named, policy_task


def step_sample(env) -> tuple:
    """(tailwind w . h [m/s], mean wind speed [m/s]) at one control step."""
    wx, wy, _ = env.task.wind.mean_vector
    hx, hy = env.physics.heading()
    return (wx * hx + wy * hy, math.hypot(wx, wy))


def fly(policy, env_kwargs: dict, last: float, start: int, count: int) -> list[dict]:
    """One row per episode of ``count`` from seed ``start``: seed, outcome, mean wind speed
    [m/s] and the tailwind [m/s] averaged over the last ``last`` seconds."""
    import torch
    torch.set_num_threads(1)
    env_kwargs = policy_task(policy, env_kwargs)
    recorder = SampledPolicy(policy_named(policy, env_kwargs), step_sample)
    result = evaluate(recorder, count, start, env_kwargs=env_kwargs, progress=False)
    steps = max(1, int(round(last / float(result.task["control_timestep"]))))
    rows = []
    for record, track in zip(result.records, recorder.tracks):
        track = np.asarray(track, dtype=float)
        rows.append(dict(seed=record.seed, outcome=record.outcome, wind=float(track[0, 1]),
                         tailwind=float(track[-steps:, 0].mean())))
    return rows


def summary(rows: list[dict], min_wind: float) -> list[tuple[str, int, float, float]]:
    """(outcome, episodes, share into the wind, mean tailwind [m/s]) of the rows whose wind is
    at least ``min_wind``, by outcome in order of first appearance."""
    table = {}
    for row in rows:
        if row["wind"] >= min_wind:
            table.setdefault(row["outcome"], []).append(row["tailwind"])
    return [(outcome, len(t), float(np.mean(np.asarray(t) < 0)), float(np.mean(t)))
            for outcome, t in table.items()]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default="shipped", help="a baseline, a policy folder or a "
                        "run model (default: the shipped policy)")
    parser.add_argument("--seed", type=int, required=True, help="first episode seed")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--last", type=float, default=1.0,
                        help="seconds before the end averaged (default 1)")
    parser.add_argument("--min-wind", type=float, default=2.0,
                        help="episodes with at least this mean wind [m/s] (default 2)")
    parser.add_argument("--json", help="write the per-episode rows here")
    _add_task_options(parser)
    args = parser.parse_args(argv)
    if not (args.last > 0 and math.isfinite(args.last)):
        parser.error(f"--last must be a finite number of seconds > 0, got {args.last}")
    if not (args.min_wind >= 0 and math.isfinite(args.min_wind)):
        parser.error(f"--min-wind must be a finite speed >= 0 [m/s], got {args.min_wind}")
    episodes = integer_parameter("episodes", args.episodes, 1)
    policy = None if args.policy == "shipped" else args.policy
    workers = integer_parameter("workers", args.workers, 1)
    run = partial(fly, policy, _task_kwargs(args), args.last)
    rows = (run(args.seed, episodes) if workers == 1 else   # in this process, or over local ones
            [row for part in map_chunks(run, episodes, args.seed, workers, bar=args.policy,
                                        what="touchdown_heading") for row in part])
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
    print(f"{args.policy}: episodes with mean wind >= {args.min_wind:g} m/s, tailwind over the "
          f"last {args.last:g} s")
    for outcome, n, into, mean in summary(rows, args.min_wind):
        print(f"  {outcome:15s} {n:5d}  into the wind {100 * into:5.1f} %  "
              f"mean tailwind {mean:+.2f} m/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
