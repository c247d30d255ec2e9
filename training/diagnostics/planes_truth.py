"""Diagnostic (it chooses nothing; ``truth`` reads the simulator): how much a better wind estimate
is worth to a policy with wind planes, without retraining it.  The policy (default: the shipped
one) flies the same episodes, camera backend, with its two planes holding

* ``own``: its own estimate (the policy as it is),
* ``steady``: the refined frames-only estimate ``DriftEstimate.STEADY`` instead,
* ``truth``: the simulator's wind at the confluence point now, in the heading frame (a bound:
  no vehicle has it).

    python training/diagnostics/planes_truth.py --condition windy --seed 16100 \
        --episodes 200 --planes truth --json truth.json

It prints the safe landings and writes the outcomes (``--json``) for a paired comparison of two
runs on the same seeds (``--compare A.json B.json``: exact McNemar).  Session 16 (the session-15
shipped policy): windy, seeds 16100-16299 (the command above and ``--planes own``): own 150,
truth 159 of 200 (33 against 24, p = 0.29) — a perfect estimate is worth about 4.5 points to
these weights.  The 100-episode exploration before it (scratch, seeds 14500-14599) had own 71,
truth 81 (p = 0.041) and calm air (14600-14699) 96 and 96; it flew STEADY without the running
start: 79 windy, 94 calm.
"""

import argparse
import json

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import alhat_mj
from alhat_mj.baselines.drift import DriftEstimate
from alhat_mj.evaluation import mcnemar_exact
from alhat_mj.learning.policies import load_policy


def _true_wind_planes(agent, physics) -> None:
    """Make the agent's view show the true wind now: after each estimate update the estimate's
    wind is overwritten with it."""
    estimate = agent.view.wind.estimate
    update = estimate.update

    def truth(frame):
        result = update(frame)
        c, (hx, hy) = physics.confluence_position(), physics.heading()
        w = physics.flight.wind_at(c)
        estimate.wind = np.array([w[0] * hx + w[1] * hy, w[0] * hy - w[1] * hx])
        return result

    estimate.update = truth


def fly(condition: str, seed: int, episodes: int, planes: str, policy=None) -> list[str]:
    kw = {"condition": condition}
    agent, env = load_policy(policy, kw), gym.make(alhat_mj.ENV_ID, **kw)
    if agent.view.wind is None:
        raise ValueError(f"policy {policy or 'shipped'} has no wind planes")
    if planes == "steady":
        agent.view.wind.estimate = DriftEstimate(**DriftEstimate.STEADY)
    outcomes = []
    for i in tqdm(range(episodes), desc=f"{planes} planes ({condition})", unit="episode"):
        obs, _ = env.reset(seed=seed + i)
        agent.reset(env.unwrapped)
        if planes == "truth":
            _true_wind_planes(agent, env.unwrapped.physics)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(agent.act(obs))
            done = terminated or truncated
        outcomes.append(info["outcome"])
    env.close()
    return outcomes


def compare(a: str, b: str) -> None:
    x, y = (json.loads(open(p).read()) for p in (a, b))
    only_a = sum(p == "safe_landing" != q for p, q in zip(x, y))
    only_b = sum(q == "safe_landing" != p for p, q in zip(x, y))
    p = mcnemar_exact(only_a, only_b)
    print(f"{a}: {x.count('safe_landing')}, {b}: {y.count('safe_landing')} safe of {len(x)}; "
          f"only A {only_a}, only B {only_b}, exact McNemar p = {p:.3g}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--condition", default="windy")
    parser.add_argument("--seed", type=int, default=14500)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--planes", choices=("own", "steady", "truth"), default="own")
    parser.add_argument("--policy", default=None, help="default: the shipped policy")
    parser.add_argument("--json", default=None, help="write the outcomes here")
    parser.add_argument("--compare", nargs=2, metavar=("A", "B"),
                        help="compare two --json files of the same seeds instead of flying")
    args = parser.parse_args()
    if args.compare:
        return compare(*args.compare)
    outcomes = fly(args.condition, args.seed, args.episodes, args.planes, args.policy)
    print(f"{args.planes} planes, {args.condition}: {outcomes.count('safe_landing')} of "
          f"{len(outcomes)} safe")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(outcomes, f)


if __name__ == "__main__":
    main()
