"""A run's models averaged into one: the uniform mean of their weights (session 20).

Stochastic weight averaging (Izmailov et al., "Averaging Weights Leads to Wider Optima and
Better Generalization", UAI 2018) averages the weights of the models one run passes through; the
models of one run share their lineage, so their mean is a network of the same run and no
ensemble is needed at decision time.  This writes ``model_avg_A_B_....zip`` into the run folder
— a model of the run like its ``model_N.zip``, with the run's config, camera and wrappers — so
``alhat evaluate --policy RUN/model_avg_....zip`` flies it and ``alhat compare`` pairs it with
any other evaluation on the same seeds.  It chooses nothing.

    python training/diagnostics/average_weights.py runs/windy_wide_edge 12000 18000 24000

Every floating-point tensor of the policy (actor, critics, target critics) is averaged; the
others (counters) are the first model's.  The run's own archives are trusted input (they are
unpickled, as ``alhat evaluate`` does).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from alhat_mj.learning.agent import load_model
from alhat_mj.learning.config import TrainConfig


def average(run: Path, decisions: list[int]) -> Path:
    """Write the mean of ``run``'s ``model_N.zip`` for N in ``decisions``; returns its path."""
    if len(decisions) < 2:
        raise ValueError(f"decisions: give at least two models to average, got {decisions}")
    config = TrainConfig.from_dict(json.loads((run / "config.json").read_text()),
                                   source=f"run {run}")
    files = [run / f"model_{n}.zip" for n in decisions]
    missing = [str(f) for f in files if not f.is_file()]
    if missing:
        raise ValueError(f"decisions: no such model(s) {missing}")
    models = [load_model(f, config, device="cpu") for f in files]
    states = [m.policy.state_dict() for m in models]
    mean = {}
    for key, first in states[0].items():
        if torch.is_floating_point(first):
            mean[key] = torch.stack([s[key] for s in states]).mean(dim=0)
        else:
            mean[key] = first
    models[0].policy.load_state_dict(mean)
    out = run / f"model_avg_{'_'.join(map(str, decisions))}.zip"
    models[0].save(out, exclude=["replay_buffer"])
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a training run's folder")
    parser.add_argument("decisions", type=int, nargs="+",
                        help="the models to average, by their decisions (model_N.zip)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"written {average(args.run, args.decisions)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
