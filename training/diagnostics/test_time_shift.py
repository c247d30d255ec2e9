"""Diagnostic (it chooses nothing): a trained policy with test-time shift augmentation.

Training shifts every sampled observation by a random offset in [-s, s]^2 pixels (edge
replication, ``learning.replay.ShiftAugmentedReplayBuffer``, s = ``TrainConfig.shift``).  Here
each decision's command is instead the mean of the policy's deterministic commands on all
(2 s + 1)^2 shifted copies of its observation (every plane shifted alike), the expected command
under the training's augmentation; ``--shift 0`` flies the policy as it is.  Camera backend,
the policy's own camera, the visible world edge (as the rules' flights since session 18).
Pair two runs on the same seeds with ``alhat compare A.json B.json``::

    python training/diagnostics/test_time_shift.py --condition windy --seed 32400 \\
        --episodes 200 --shift 2 --json tta.json
    python training/diagnostics/test_time_shift.py --condition windy --seed 32400 \\
        --episodes 200 --shift 0 --json plain.json
    alhat compare tta.json plain.json

Measured in training/EXPERIMENTS.md (session 26).
"""

import argparse

import numpy as np
import torch as th

from alhat_mj.evaluation import evaluate
from alhat_mj.learning.policies import load_policy
from alhat_mj.results import policy_task


class ShiftAveraged:
    """A policy network (anything with SB3's ``predict``) whose deterministic command is the
    mean over every shift in [-shift, shift]^2 px of its (C, H, W) observation."""

    def __init__(self, model, shift: int):
        if isinstance(shift, bool) or not isinstance(shift, int) or shift < 0:
            raise ValueError(f"--shift must be an integer >= 0, got {shift!r}")
        self.model, self.shift = model, shift

    def predict(self, obs, deterministic: bool = True):
        s = self.shift
        if s == 0:
            return self.model.predict(obs, deterministic=deterministic)
        obs = np.asarray(obs)
        _, h, w = obs.shape
        padded = np.pad(obs, ((0, 0), (s, s), (s, s)), mode="edge")
        batch = np.stack([padded[:, dy:dy + h, dx:dx + w]
                          for dy in range(2 * s + 1) for dx in range(2 * s + 1)])
        actions, _ = self.model.predict(batch, deterministic=True)
        return np.asarray(actions).mean(axis=0), None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default=None, help="policy folder or run model "
                        "(default: the shipped policy)")
    parser.add_argument("--condition", default="windy", help="calm, breezy, windy, ...")
    parser.add_argument("--seed", type=int, default=32400, help="first episode's seed")
    parser.add_argument("--episodes", type=int, default=200, help="episodes to fly")
    parser.add_argument("--shift", type=int, default=2,
                        help="largest shift [px] averaged over (0: the policy as it is)")
    parser.add_argument("--json", required=True, help="where the evaluation's JSON goes")
    args = parser.parse_args()
    th.set_num_threads(1)
    task = policy_task(args.policy, dict(condition=args.condition, edge_visible=True))
    agent = load_policy(args.policy, task)
    agent.model = ShiftAveraged(agent.model, args.shift)
    agent.name = f"shift-averaged {args.shift}" if args.shift else "as trained"
    result = evaluate(agent, episodes=args.episodes, seed=args.seed, env_kwargs=task,
                      progress=True)
    result.save_json(args.json)
    safe = sum(r.outcome == "safe_landing" for r in result.records)
    print(f"{agent.name}: {safe} of {args.episodes} safe ({args.condition}, seeds "
          f"{args.seed}-{args.seed + args.episodes - 1}); written to {args.json}")


if __name__ == "__main__":
    main()
