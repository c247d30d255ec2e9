"""Diagnostic (it chooses nothing; it reads the simulator's truth): where a policy's hazard
landings are lost.  At every decision it records the clearance [m] of the payload's ground
point (signed distance of its world-frame (x, y) to the nearest hazard boundary,
``HazardField.clearance``; negative inside) and reports, for the hazard and the safe landings
apart, the clearance at heights of 40, 30, 20, 10, 5 and 2 m above the ground (the decision
nearest each height): median and the fractions over clear ground (> 0) and with 3 m to spare.

    python training/diagnostics/clearance_heights.py --policy shipped --condition windy \
        --set "wind_speed=[0,0]" --set aero_randomization=0 --seed 16500 --episodes 60

Session 17 (analytic backend, seeds 16500-16559, the windy condition's turbulence alone, the
command above): the shipped policy lands 48 / 60; its 12 hazard landings were over clear ground
at 20 m in 12 of 12 (median clearance 10.6 m), at 10 m in 8 (1.6 m) and at 5 m in 4 (-4.1 m),
its safe landings keep a median 14-20 m at every height.  ``--condition calm`` (no ``--set``):
55 / 60, the 5 hazard landings clear at 20 m (6.5 m).  ``--policy vector-field``: 57 / 60, its
safe landings' median 11.6 m at 20 m and 19.6 m at 2 m.  ``drift-heuristic`` 40 / 60,
``circle-heuristic`` 38 / 60.
"""

import argparse
import json

import numpy as np

from alhat_mj.cli import _add_task_options, _task_kwargs
from alhat_mj.evaluation import SampledPolicy, evaluate
from alhat_mj.results import policy_named, policy_task

HEIGHTS = (40, 30, 20, 10, 5, 2)


def payload_sample(env) -> tuple:
    """(x, y, height, clearance) [m] of the payload (world frame) at one decision."""
    p = env.physics.payload_position()
    return (p[0], p[1], p[2], env.task.hazards.clearance(p[:2]))


def clearance_at_heights(policy: str, env_kwargs: dict, seed: int, episodes: int) -> list[dict]:
    """One row per episode: its outcome and the clearance at each of ``HEIGHTS``."""
    env_kwargs = policy_task(policy, env_kwargs)          # a saved policy's own camera
    recorder = SampledPolicy(policy_named(policy, env_kwargs), payload_sample)
    result = evaluate(recorder, episodes, seed, env_kwargs=env_kwargs, progress=True)
    rows = []
    for record, track in zip(result.records, recorder.tracks):
        track = np.asarray(track)
        row = {"seed": record.seed, "outcome": record.outcome}
        for h in HEIGHTS:
            row[str(h)] = float(track[np.argmin(np.abs(track[:, 2] - h)), 3])
        rows.append(row)
    return rows


def report(rows: list[dict]) -> str:
    safe = sum(r["outcome"] == "safe_landing" for r in rows)
    lines = [f"safe {safe} / {len(rows)}"]
    for kind in ("hazard_landing", "safe_landing"):
        group = [r for r in rows if r["outcome"] == kind]
        if group:
            lines.append(f"{kind}: {len(group)}")
        for h in HEIGHTS if group else ():
            v = np.array([r[str(h)] for r in group])
            lines.append(f"  {h:2d} m: median {np.median(v):6.1f} m, clear {np.mean(v > 0):.2f},"
                         f" > 3 m {np.mean(v > 3):.2f}")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default="shipped",
                        help="a baseline, 'shipped', a policy name or folder")
    _add_task_options(parser)            # --condition, --set, --backend, as alhat evaluate's
    parser.set_defaults(condition="windy", backend="analytic")
    parser.add_argument("--seed", type=int, default=16500)
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--json", default=None, help="write the per-episode rows here")
    args = parser.parse_args()
    rows = clearance_at_heights(args.policy, _task_kwargs(args), args.seed, args.episodes)
    print(report(rows))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
