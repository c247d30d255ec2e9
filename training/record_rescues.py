"""Record a rescue file (``alhat_mj.learning.rescues``) from selection-rule folders.

Each ``RULE=MODEL`` names an ``alhat rule --out`` folder and the candidate model it flew there.
For every condition of the rule, the seeds on which its shipped side (``against_*``) failed
and its candidate landed safely are flown again by MODEL (its files must have the fingerprint
the rule recorded), every decision's brake command kept; a flight whose touchdown point is not
the rule's is an error (the env or the code is not the one the rule flew).  A seed already
rescued by an earlier ``RULE=MODEL`` is not flown again.  Every rule's shipped side must be
the same policy files, and every flight's task parameters the same but for the condition.

    python training/record_rescues.py --out training/rescues/shipped_failures.npz \\
        RULE_DIR=runs/windy_rl/model_12000.zip ... [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from multiprocessing import get_context
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from alhat_mj.learning.rescues import CONDITION_FIELDS, write_rescues  # noqa: E402
from alhat_mj.resources import policy_files_digest  # noqa: E402

_AGENTS: dict = {}


def rescue_jobs(pairs: list[tuple[Path, Path]]) -> tuple[list[dict], str, dict]:
    """(the flights to record, in order, the shipped side's fingerprint, the condition-free
    task) of the ``(rule folder, model)`` pairs."""
    jobs, taken, failed_by, task = [], set(), None, None
    for folder, model in pairs:
        flights = json.loads((folder / "flights.json").read_text())
        for name, entry in flights.items():
            if not name.startswith("candidate_"):
                continue
            against = flights[name.replace("candidate_", "against_", 1)]
            if failed_by not in (None, against["sha256"]):
                raise ValueError(f"{folder}: its shipped side is other policy files")
            failed_by = against["sha256"]
            if policy_files_digest(model) != entry["sha256"]:
                raise ValueError(f"{model}: not the files {folder} flew ({entry['sha256']})")
            cand = json.loads((folder / name).read_text())
            base = json.loads((folder / name.replace("candidate_", "against_", 1)).read_text())
            free = {k: v for k, v in cand["task"].items() if k not in CONDITION_FIELDS}
            if task not in (None, free):
                raise ValueError(f"{folder}/{name}: other task parameters than the first rule's")
            task = free
            failed = {r["seed"] for r in base["records"] if r["outcome"] != "safe_landing"}
            for r in cand["records"]:
                key = (cand["task"]["condition"], r["seed"])
                if r["seed"] in failed and r["outcome"] == "safe_landing" and key not in taken:
                    taken.add(key)
                    jobs.append(dict(condition=key[0], seed=r["seed"], model=str(model),
                                     pilot=entry["policy"], pilot_sha256=entry["sha256"],
                                     task=cand["task"], touchdown=r["touchdown_position"]))
    return jobs, failed_by, task


def _action_repeat(model: Path) -> int:
    """The env steps each decision of the run model ``model`` is held (its run's config)."""
    from alhat_mj.learning.config import TrainConfig
    return TrainConfig.from_dict(json.loads((model.parent / "config.json").read_text()),
                                 str(model.parent)).action_repeat


def _record(job: dict) -> dict:
    import numpy as np

    from alhat_mj.learning.policies import load_policy
    from alhat_mj.learning.rescues import record_flight
    if job["model"] not in _AGENTS:
        _AGENTS[job["model"]] = load_policy(job["model"], job["task"])
    commands, record = record_flight(_AGENTS[job["model"]], job["seed"], job["task"])
    if record["outcome"] != "safe_landing" or not np.allclose(
            record["touchdown_position"], job["touchdown"], rtol=0.0, atol=1e-6):
        raise RuntimeError(f"{job['model']} on {job['condition']} seed {job['seed']}: "
                           f"{record['outcome']} at {record['touchdown_position']}, the rule "
                           f"recorded a safe landing at {job['touchdown']}")
    return dict(job, commands=commands, touchdown=tuple(record["touchdown_position"]))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("pairs", nargs="+", metavar="RULE=MODEL")
    parser.add_argument("--out", required=True, help="the rescue file to write (.npz)")
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args(argv)
    pairs = []
    for item in args.pairs:
        rule, sep, model = item.partition("=")
        if not sep or not Path(rule, "flights.json").is_file() or not Path(model).is_file():
            parser.error(f"{item!r}: not RULE_FOLDER=MODEL_FILE (a folder with flights.json, "
                         f"a model file)")
        pairs.append((Path(rule), Path(model)))
    jobs, failed_by, task = rescue_jobs(pairs)
    repeats = {_action_repeat(model) for _, model in pairs}
    if len(repeats) != 1:
        raise ValueError(f"the models decide every {sorted(repeats)} env steps: one rescue file "
                         f"holds flights of one action repeat")
    print(f"{len(jobs)} rescues to fly", flush=True)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from tqdm import tqdm
    with get_context("forkserver").Pool(max(1, args.workers)) as pool:
        flights = list(tqdm(pool.imap(_record, jobs), total=len(jobs), unit="episode"))
    sources = "; ".join(f"{rule.name}: {model.name}" for rule, model in pairs)
    write_rescues(args.out, flights, task, repeats.pop(), failed_by,
                  f"the shipped side's failures landed by the candidate of each rule ({sources})")
    print(f"wrote {args.out}: {len(flights)} flights, "
          f"{sum(len(f['commands']) for f in flights)} decisions")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
