"""Diagnostic (it chooses nothing): how much of the touchdown geometry a policy's actor encoder
holds, by a linear probe.

The first policy flies the episodes (camera backend, its own camera, the visible world edge);
at every decision each policy's actor encoder reads the same observation (the policies must
share a view: the same recipe's history and wind planes), and the simulator's labels of that
moment are recorded (``alhat_mj.learning.auxiliary.touchdown_geometry``: height, wind in the
heading frame, hazard clearance and world-edge distance of the touchdown point after six
turns).  A ridge regression from each encoder's features to the labels is fitted on the first
half of the episodes and scored on the second (R^2 per label group, pooled over its columns:
the fraction of the held-out variance it explains; 1 = all, 0 = no better than the mean).  An
auxiliary loss that made the encoder compute the geometry shows as a higher R^2 than the
policy it started from::

    python training/diagnostics/geometry_probe.py --policies shipped \\
        runs/windy_geometry/model_6000.zip --condition windy --seed 37100 --episodes 40 \\
        --below 60 30

Measured in training/EXPERIMENTS.md (session 27).
"""

import argparse

import gymnasium as gym
import numpy as np
import torch as th
from tqdm import tqdm

from alhat_mj import ENV_ID
from alhat_mj.learning.auxiliary import TURNS_DEG, touchdown_geometry
from alhat_mj.learning.policies import load_policy
from alhat_mj.results import policy_task

#: label groups (``auxiliary`` module docstring) and their columns
GROUPS = {"height": [0], "wind (heading frame)": [1, 2],
          "hazard clearance, straight": [3], "hazard clearance, turns": list(range(4, 9)),
          "edge distance": list(range(9, 9 + len(TURNS_DEG)))}


def features(agent, view_obs) -> np.ndarray:
    """The actor encoder's features of one observation of the agent's view."""
    policy = getattr(agent.model, "policy", agent.model)
    obs, _ = policy.obs_to_tensor(view_obs)
    with th.no_grad():
        return policy.actor.extract_features(obs, policy.actor.features_extractor)[0].numpy()


def fly(agents, task: dict, seed: int, episodes: int):
    """(per episode: features (n, d) of each agent, labels (n, k)); ``agents[0]`` flies."""
    env = gym.make(ENV_ID, **task)
    pilot = agents[0]
    out = []
    for k in tqdm(range(episodes), desc="probe episodes", unit="ep"):
        obs, _ = env.reset(seed=seed + k)
        pilot.reset(env)
        feats, labels, done = [[] for _ in agents], [], False
        while not done:
            if pilot.observe(obs):
                view_obs = pilot.view.observation(np.asarray(obs))
                for f, agent in zip(feats, agents):
                    f.append(features(agent, view_obs))
                labels.append(touchdown_geometry(env))
                pilot.fly(pilot.decide(obs))
            obs, _, terminated, truncated, _ = env.step(pilot._action)
            done = terminated or truncated
        out.append(([np.array(f) for f in feats], np.array(labels)))
    env.close()
    return out


def ridge_r2(x_fit, y_fit, x_test, y_test, alpha: float = 10.0) -> float:
    """Held-out R^2 of a ridge regression (standardised features, an intercept) fitted on the
    first pair, pooled over the label columns (1 - residual / total sum of squares)."""
    mu, sd = x_fit.mean(0), x_fit.std(0) + 1e-8
    a = np.c_[(x_fit - mu) / sd, np.ones(len(x_fit))]
    b = np.c_[(x_test - mu) / sd, np.ones(len(x_test))]
    reg = alpha * np.eye(a.shape[1])
    reg[-1, -1] = 0.0
    w = np.linalg.solve(a.T @ a + reg, a.T @ y_fit)
    resid = ((b @ w - y_test) ** 2).sum()
    total = ((y_test - y_test.mean(0)) ** 2).sum()
    return float(1.0 - resid / max(total, 1e-12))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policies", nargs="+", default=["shipped"],
                        help="policy folders or run models ('shipped': the shipped policy); "
                             "the first flies")
    parser.add_argument("--condition", default="windy", help="calm, breezy, windy, ...")
    parser.add_argument("--seed", type=int, default=37100, help="first episode's seed")
    parser.add_argument("--episodes", type=int, default=40,
                        help="episodes (half fit the probe, half score it); >= 4")
    parser.add_argument("--below", type=float, default=(), nargs="*",
                        help="also score the decisions with the payload below each of these "
                             "heights [m] (a probe fitted and scored on those alone), e.g. "
                             "--below 60 30: near the ground the touchdown points lie in view")
    args = parser.parse_args()
    if args.episodes < 4:
        parser.error(f"--episodes must be >= 4, got {args.episodes}")
    if any(not 0 < h <= 150 for h in args.below):
        parser.error(f"--below heights must be in (0, 150] m, got {args.below}")
    th.set_num_threads(1)
    names = [None if p == "shipped" else p for p in args.policies]
    task = policy_task(names[0], dict(condition=args.condition, edge_visible=True))
    agents = [load_policy(n, task) for n in names]
    runs = fly(agents, task, args.seed, args.episodes)
    print(f"{args.condition}, seeds {args.seed}-{args.seed + args.episodes - 1}, flown by "
          f"{args.policies[0]}; the first {args.episodes // 2} episodes fit, the rest score")
    for below in (None, *args.below):
        report(runs, args.episodes // 2, len(agents), args.policies, below)


def report(runs, half: int, n_agents: int, names, below: float | None) -> None:
    """The table of held-out R^2 per label group and policy; ``below``: only the decisions
    with the payload lower than that [m] (label 0 is z_b / 75 - 1)."""
    def rows(part, i):
        feats = np.concatenate([r[0][i] for r in part])
        labels = np.concatenate([r[1] for r in part])
        keep = (slice(None) if below is None else labels[:, 0] < below / 75.0 - 1.0)
        return feats[keep], labels[keep]
    fit, test = rows(runs[:half], 0), rows(runs[half:], 0)
    where = "all decisions" if below is None else f"payload below {below:g} m"
    print(f"\n{where}: {len(fit[1])} decisions fit, {len(test[1])} scored")
    print("held-out R^2 of a linear probe | " + " | ".join(names))
    for group, cols in GROUPS.items():
        cells = []
        for i in range(n_agents):
            (x_fit, y_fit), (x_test, y_test) = rows(runs[:half], i), rows(runs[half:], i)
            cells.append(ridge_r2(x_fit, y_fit[:, cols], x_test, y_test[:, cols]))
        print(f"{group} | " + " | ".join(f"{c:.3f}" for c in cells))


if __name__ == "__main__":
    main()
