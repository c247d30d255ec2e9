"""The episode returns of an evaluation by outcome: how far the reward tells the outcomes apart
(session 21).

The success measure is the outcome (a safe landing or not), the training signal the return (eq.
20's shaping summed over the descent, replaced at the end by eq. 22's penalties).  Where the
returns of safe landings and of failures overlap, the critics that SAC learns from that return
cannot rank a safe landing above a failure.  This reads the JSON that ``alhat evaluate --json``
writes and prints, per outcome, the episodes, the mean, median and range of the return, the
mean length [env steps], the mean return per env step and, for the outcomes that touch down,
the median clearance [m] (``touchdown_clearance``: the distance to the nearest hazard boundary,
negative inside a hazard; session 22).  It chooses nothing.

    python training/diagnostics/returns_by_outcome.py EVAL.json [EVAL2.json ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def by_outcome(records: list[dict]) -> dict[str, dict]:
    """{outcome: episodes, mean / median / min / max return, mean length, return per step,
    median touchdown clearance [m] (None where no episode of it touched down)}."""
    groups: dict[str, list[dict]] = {}
    for record in records:
        groups.setdefault(record["outcome"], []).append(record)
    table = {}
    for outcome, rows in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        returns = np.array([float(r["episode_return"]) for r in rows])
        lengths = np.array([int(r["length"]) for r in rows])
        clear = [float(r["touchdown_clearance"]) for r in rows
                 if r.get("touchdown_clearance") is not None]
        table[outcome] = dict(episodes=len(rows), mean=float(returns.mean()),
                              median=float(np.median(returns)), low=float(returns.min()),
                              high=float(returns.max()), length=float(lengths.mean()),
                              per_step=float((returns / np.maximum(lengths, 1)).mean()),
                              clearance=float(np.median(clear)) if clear else None)
    return table


def markdown(name: str, table: dict[str, dict]) -> str:
    """``table`` (``by_outcome``) as a markdown table headed by ``name``."""
    lines = [f"{name}", "",
             "| outcome | episodes | mean return | median | range | mean length | per step "
             "| median clearance [m] |",
             "|---|---|---|---|---|---|---|---|"]
    for outcome, row in table.items():
        clear = "" if row["clearance"] is None else f"{row['clearance']:.1f}"
        lines.append(f"| {outcome} | {row['episodes']} | {row['mean']:.0f} | {row['median']:.0f} "
                     f"| {row['low']:.0f} to {row['high']:.0f} | {row['length']:.0f} "
                     f"| {row['per_step']:.2f} | {clear} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("evaluations", nargs="+", type=Path,
                        help="JSON files written by alhat evaluate --json")
    args = parser.parse_args(argv)
    for path in args.evaluations:
        try:
            saved = json.loads(path.read_text())
            records = saved["records"]
        except (OSError, ValueError, KeyError) as exc:
            parser.error(f"evaluations: {path} is not an alhat evaluate JSON ({exc})")
        name = f"{saved.get('policy', path.stem)}, {path.name} ({len(records)} episodes)"
        print(markdown(name, by_outcome(records)) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
