"""Diagnostic (it chooses nothing; ``truth`` reads the simulator): how much a better wind estimate
is worth to a policy with wind planes, without retraining it.  The policy (default: the shipped
one) flies the same episodes, camera backend, with its two planes holding

* ``own``: its own estimate (the policy as it is),
* ``steady``: the refined frames-only estimate ``DriftEstimate.STEADY`` instead,
* ``truth``: the simulator's wind at the confluence point now, in the heading frame (a bound:
  no vehicle has it).

    python training/diagnostics/planes_truth.py --condition windy --seed 16100 \
        --episodes 200 --planes truth --json truth.json

The episodes are flown by ``alhat_mj.evaluation.evaluate``; ``--json`` writes its result as
``alhat evaluate --json`` does, so two runs on the same seeds pair with ``alhat compare A.json
B.json`` (exact McNemar).  Session 16 (the session-15 shipped policy): windy, seeds
16100-16299 (the command above and ``--planes own``, then ``alhat compare``): own 150,
truth 159 of 200 (33 against 24, p = 0.29) — a perfect estimate is worth about 4.5 points to
these weights.  The 100-episode exploration before it (scratch, seeds 14500-14599) had own 71,
truth 81 (p = 0.041) and calm air (14600-14699) 96 and 96; it flew STEADY without the running
start: 79 windy, 94 calm.
"""

import argparse

from alhat_mj.baselines.drift import DriftEstimate, heading_frame
from alhat_mj.evaluation import evaluate
from alhat_mj.learning.policies import load_policy
from alhat_mj.results import policy_task


class TruePlanes:
    """A policy with wind planes whose estimate is overwritten, after each update, with the
    simulator's wind at the confluence point now in the heading frame (``reset`` and ``act``
    as ``evaluate`` calls them; everything else is the wrapped agent's)."""

    def __init__(self, agent):
        self.agent, self.name = agent, f"{agent.name} (true wind planes)"

    def reset(self, env=None, repeat=None) -> None:
        self.agent.reset(env, repeat)
        physics, estimate = env.physics, self.agent.view.wind.estimate
        update = type(estimate).update

        def truth(frame):
            result = update(estimate, frame)
            c = physics.confluence_position()
            estimate.wind = heading_frame(physics.flight.wind_at(c), physics.heading())
            return result

        estimate.update = truth

    def act(self, obs, env=None):
        return self.agent.act(obs, env)


def fly(condition: str, seed: int, episodes: int, planes: str, policy=None):
    """The ``EvaluationResult`` of the policy with ``planes`` (module docstring)."""
    kw = policy_task(policy, {"condition": condition})     # the policy's own camera
    agent = load_policy(policy, kw)
    if getattr(agent, "view", None) is None or agent.view.wind is None:
        raise ValueError(f"policy {policy or 'shipped'} has no wind planes")
    if planes == "steady":
        agent.view.wind.estimate = DriftEstimate(**DriftEstimate.STEADY)
    elif planes == "truth":
        agent = TruePlanes(agent)
    return evaluate(agent, episodes, seed, env_kwargs=kw, progress=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--condition", default="windy")
    parser.add_argument("--seed", type=int, default=14500)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--planes", choices=("own", "steady", "truth"), default="own")
    parser.add_argument("--policy", default=None, help="default: the shipped policy")
    parser.add_argument("--json", default=None,
                        help="write the result here (an `alhat evaluate --json` file)")
    args = parser.parse_args()
    result = fly(args.condition, args.seed, args.episodes, args.planes, args.policy)
    safe = sum(r.outcome == "safe_landing" for r in result.records)
    print(f"{args.planes} planes, {args.condition}: {safe} of {len(result.records)} safe")
    if args.json:
        result.save_json(args.json)


if __name__ == "__main__":
    main()
