"""Record a takeover rescue file (``alhat_mj.learning.rescues``) from a rescue file.

For every flight of ``--rescues`` (a policy's failure landed by another policy, its *rescuer*,
``training/record_rescues.py``), the failing policy (``--shipped``, whose files must be the
file's ``failed_by``) flies the episode alone, and must fail it again; then it flies again and
its rescuer (one of ``--models``, found by its files' fingerprint) takes over at ``--back``
seconds before the failing flight's last decision, latest first: the first takeover that lands
safely is kept, with ``start`` = the takeover's decision, so training keeps only its decisions
from there on (``rescues.fly_rescues``).  An episode no takeover lands is left out.

    python training/record_takeovers.py --rescues training/rescues/shipped_failures.npz \\
        --shipped policies/sac_default --models runs/A/model_12000.zip ... \\
        --out training/rescues/shipped_takeovers.npz [--back 5 10 15 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import sys
from multiprocessing import get_context
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from alhat_mj.checks import finite_parameter  # noqa: E402
from alhat_mj.learning.rescues import read_rescues, write_rescues  # noqa: E402
from alhat_mj.resources import policy_files_digest  # noqa: E402

_AGENTS: dict = {}


def takeover_points(decisions: int, back_s, decision_s: float) -> list[tuple[int, float]]:
    """(takeover decision, seconds back), latest first: ``back_s`` seconds before the last of a
    flight of ``decisions`` decisions of ``decision_s`` seconds each; points before decision 1
    are dropped (a takeover at 0 is the rescuer's own flight), and so are repeats."""
    points = {}
    for b in sorted(back_s):
        points.setdefault(decisions - 1 - round(b / decision_s), b)
    return [(k, b) for k, b in points.items() if k >= 1]


def _agent(path: str, task: dict):
    from alhat_mj.learning.policies import load_policy
    if path not in _AGENTS:
        _AGENTS[path] = load_policy(path, task)
    return _AGENTS[path]


def _takeover(job: dict) -> dict:
    """The job's flight taken over (dict with ``start``), or the job with ``start`` None."""
    from alhat_mj.learning.ensemble import TakeoverAgent
    from alhat_mj.learning.rescues import record_flight
    task = job["task"]
    shipped, rescuer = _agent(job["shipped"], task), _agent(job["model"], task)
    alone, record = record_flight(shipped, job["seed"], task)
    if record["outcome"] == "safe_landing":
        raise RuntimeError(f"{job['shipped']} lands {job['condition']} seed {job['seed']}, "
                           f"which the rescue file says it failed (another env or code)")
    for at, back in takeover_points(len(alone), job["back"], job["decision_s"]):
        commands, record = record_flight(TakeoverAgent(shipped, rescuer, at), job["seed"], task)
        if record["outcome"] == "safe_landing":
            return dict(job, commands=commands, start=at, back_s=back,
                        touchdown=tuple(record["touchdown_position"]))
    return dict(job, start=None)


def jobs_of(rescues: Path, shipped: Path, models: list[Path], back) -> tuple[list, dict]:
    """(one job per flight of the rescue file ``rescues``, its meta); every flight's pilot must
    be one of ``models`` and the file's failing policy ``shipped`` (by fingerprint)."""
    meta, flights = read_rescues(rescues)
    if policy_files_digest(shipped) != meta["failed_by"]:
        raise ValueError(f"--shipped {shipped}: not the policy files {rescues} failed "
                         f"({meta['failed_by']})")
    by_sha = {policy_files_digest(m): m for m in models}
    missing = sorted({f["pilot"] for f in flights if f["pilot_sha256"] not in by_sha})
    if missing:
        raise ValueError(f"--models: no model with the files of the pilots {missing}")
    decision_s = meta["task"]["control_timestep"] * meta["action_repeat"]
    jobs = [dict(condition=f["condition"], seed=f["seed"], pilot=f["pilot"],
                 pilot_sha256=f["pilot_sha256"], model=str(by_sha[f["pilot_sha256"]]),
                 shipped=str(shipped), back=list(back), decision_s=decision_s,
                 task=dict(meta["task"], condition=f["condition"])) for f in flights]
    return jobs, meta


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rescues", required=True, type=Path, help="a rescue file (.npz)")
    parser.add_argument("--shipped", required=True, type=Path,
                        help="the policy that failed its flights (a policy folder)")
    parser.add_argument("--models", required=True, nargs="+", type=Path,
                        help="the rescuers' model files")
    parser.add_argument("--back", nargs="+", type=float, default=[5.0, 10.0, 15.0, 20.0],
                        help="takeover times [s] before the failing flight's last decision")
    parser.add_argument("--out", required=True, help="the takeover rescue file to write")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    try:
        args.back = [finite_parameter("--back", b, positive=True) for b in args.back]
    except ValueError as exc:
        parser.error(f"{exc} (seconds before the failing flight's end)")
    jobs, meta = jobs_of(args.rescues, args.shipped, args.models, args.back)
    print(f"{len(jobs)} flights to take over", flush=True)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from tqdm import tqdm
    with get_context("forkserver").Pool(max(1, args.workers)) as pool:
        done = list(tqdm(pool.imap(_takeover, jobs), total=len(jobs), unit="episode"))
    kept = [d for d in done if d["start"] is not None]
    by_back = {b: sum(d.get("back_s") == b for d in kept) for b in sorted(args.back)}
    write_rescues(args.out, kept, meta["task"], meta["action_repeat"], meta["failed_by"],
                  f"{args.rescues.name}'s flights taken over by their pilot at "
                  f"{sorted(args.back)} s before the failing flight's last decision (latest "
                  f"that lands)")
    print(f"wrote {args.out}: {len(kept)} of {len(jobs)} taken over "
          f"(taken over this many seconds before the failing flight's end: {by_back}), "
          f"{sum(len(d['commands']) - d['start'] for d in kept)} decisions kept")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
