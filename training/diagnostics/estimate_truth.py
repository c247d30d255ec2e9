"""Diagnostic (it chooses nothing; it reads the simulator for the truth only): the shipped
policy's own frames-only wind and height estimate (``baselines.drift.DriftEstimate``, the two
planes it sees) against the true wind at the confluence point (heading frame: ahead, right) and
the true height, at every decision above 30 m, camera backend.

    python training/diagnostics/estimate_truth.py --condition calm --seed 13600 --episodes 30
    python training/diagnostics/estimate_truth.py --condition windy --seed 13700 --episodes 30

Session 15 (these two commands): calm air |estimate - truth| median 0.94 m/s (90th percentile
2.17), bias (0.23, 0.16) m/s, spread (0.94, 0.91) m/s per axis, height within 4.7 % (90th
percentile); windy median 2.04 m/s (4.11), bias (0.35, 0.34), spread (1.76, 2.03), height
within 26.7 %, correlation of estimated and true speed 0.61.
"""

import argparse

import gymnasium as gym
import numpy as np

import alhat_mj
from alhat_mj.baselines.drift import heading_frame
from alhat_mj.learning.policies import load_policy
from alhat_mj.results import policy_task


def fly(condition: str, seed: int, episodes: int, policy=None):
    """(estimate - truth) [m/s] and height-estimate ratio - 1 at every decision above 30 m."""
    kw = policy_task(policy, {"condition": condition})     # the policy's own camera
    agent, env = load_policy(policy, kw), gym.make(alhat_mj.ENV_ID, **kw)
    errors, heights, speeds = [], [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        agent.reset(env.unwrapped)
        physics, estimate = env.unwrapped.physics, agent.view.wind.estimate
        k, done = 0, False
        while not done:
            action = agent.act(obs)
            c = physics.confluence_position()
            if k % agent.action_repeat == 0 and estimate.wind is not None and c[2] >= 30:
                true = heading_frame(physics.flight.wind_at(c), physics.heading())
                errors.append(np.asarray(estimate.wind) - true)
                heights.append(estimate.height / c[2] - 1)
                speeds.append((np.linalg.norm(estimate.wind), np.linalg.norm(true)))
            obs, _, terminated, truncated, _ = env.step(action)
            done, k = terminated or truncated, k + 1
    env.close()
    return np.array(errors), np.array(heights), np.array(speeds)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--condition", default="calm")
    parser.add_argument("--seed", type=int, default=13600)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--policy", default=None,
                        help="a policy with wind_estimate (default: the shipped one)")
    args = parser.parse_args()
    d, h, s = fly(args.condition, args.seed, args.episodes, args.policy)
    norm = np.linalg.norm(d, axis=1)
    print(f"{args.condition}: {len(d)} decisions; |estimate - truth| median {np.median(norm):.2f}"
          f" m/s (90th percentile {np.percentile(norm, 90):.2f}); bias {d.mean(0).round(2)},"
          f" spread {d.std(0).round(2)} m/s (ahead, right); height within"
          f" {100 * np.percentile(np.abs(h), 90):.1f} % (90th percentile)")
    if s[:, 1].std() > 0:
        print(f"correlation of estimated and true speed {np.corrcoef(s.T)[0, 1]:.2f}")


if __name__ == "__main__":
    main()
