"""Diagnostic (it chooses nothing): what knowing the wind is worth to the law (session 38).

The vector-field law (``baselines.VectorFieldPolicy``) is blind to the wind: it puts its
straight-glide touchdown point along the heading.  ``WindAwareVectorFieldPolicy`` glides along
the ground track and lets its turned candidate glides drift with a wind ``w`` taken from one of
three sources (its ``wind``): "true" (the flight model's wind at the canopy, turbulence
included: the registered ``vector-field-wind``), "none" (w = 0: the ground track alone) and
"estimate" (the frames-only ``DriftEstimate`` that the drift heuristic steers by and that the
learnt agent sees as its wind planes).  This flies ``--sources`` (and the law itself, "law") on
the same seeds and prints each against the first, so that what the wind is worth, and what the
frames' estimate of it keeps of that, can be read off the same episodes.

    python training/diagnostics/wind_knowledge.py --condition windy --set edge_visible=true \\
        --backend analytic --seed 75100 --episodes 1600 --sources true estimate none law \\
        --json-prefix DIR/wind_

``--planner touchdown`` asks the same of the frames-only touchdown heuristic (session 39,
``baselines.TouchdownHeuristicPolicy``): its plan steered by its own estimate ("estimate", the
baseline) or by the simulator's wind ("true"), and the drift heuristic, which does not plan
("drift"), through the 120 deg camera the learnt policy flies with:

    python training/diagnostics/wind_knowledge.py --planner touchdown --condition windy \\
        --set edge_visible=true --set fovy=120 --backend analytic --seed 80900 --episodes 400 \\
        --sources estimate true drift --json-prefix DIR/touchdown_
"""

from __future__ import annotations

import argparse

from alhat_mj.baselines import (
    DriftHeuristicPolicy,
    TouchdownHeuristicPolicy,
    VectorFieldPolicy,
    WindAwareVectorFieldPolicy,
)
from alhat_mj.cli import _add_task_options, _task_kwargs
from alhat_mj.evaluation import evaluate_side_by_side

#: each planner's wind sources, and the controller without the plan
PLANNERS = {"law": (WindAwareVectorFieldPolicy, "law"),
            "touchdown": (TouchdownHeuristicPolicy, "drift")}
SOURCES = (*WindAwareVectorFieldPolicy.WIND_SOURCES, "law", "drift")


def law_for(source: str, planner: str = "law"):
    """The controller of ``source`` for ``planner``: its plan steered by the wind ``source``,
    or the controller without the plan ("law": the wind-blind law; "drift": the drift
    heuristic); a source the planner lacks is a ValueError naming it."""
    cls, bare = PLANNERS[planner]
    if source == bare:
        return VectorFieldPolicy() if bare == "law" else DriftHeuristicPolicy()
    if source not in cls.WIND_SOURCES:
        raise ValueError(f"--sources: {source!r} is not one of {planner}'s "
                         f"{(*cls.WIND_SOURCES, bare)}")
    policy = cls(wind=source)
    policy.name = f"{policy.name} ({source})"
    return policy


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=75100)
    parser.add_argument("--episodes", type=int, default=400)
    parser.add_argument("--sources", nargs="+", choices=SOURCES, default=list(SOURCES),
                        help="wind sources to fly (default all), the first the reference")
    parser.add_argument("--json-prefix", default=None,
                        help="write each flight to PREFIX{source}.json (alhat evaluate's format)")
    parser.add_argument("--planner", choices=sorted(PLANNERS), default="law",
                        help="the vector-field law (default) or the touchdown heuristic")
    _add_task_options(parser)
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if len(set(args.sources)) != len(args.sources):
        parser.error(f"--sources must not repeat one, got {args.sources}")
    env_kwargs = _task_kwargs(args)
    try:
        policies = {source: law_for(source, args.planner) for source in args.sources}
    except ValueError as exc:
        parser.error(str(exc))
    evaluate_side_by_side(policies, args.episodes, args.seed, env_kwargs, args.json_prefix)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
