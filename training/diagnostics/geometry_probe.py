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

``--layer conv`` (with or instead of ``bottleneck``) probes the encoder's flattened
convolutional features too, before its Linear -> LayerNorm -> tanh bottleneck: whether the
geometry is in the frames' features and the bottleneck drops it, or is not there at all
(``--alpha cv`` chooses the ridge penalty on the fit episodes alone, fair to both widths)::

    python training/diagnostics/geometry_probe.py --policies shipped --layer bottleneck conv \\
        --alpha cv --condition windy --seed 42800 --episodes 40 --below 30

Measured in training/EXPERIMENTS.md (sessions 27 and 28).
"""

import argparse

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.preprocessing import preprocess_obs
from tqdm import tqdm

from alhat_mj import ENV_ID
from alhat_mj.learning.auxiliary import TURNS_DEG, touchdown_geometry
from alhat_mj.learning.policies import load_policy
from alhat_mj.results import policy_task

#: label groups (``auxiliary`` module docstring) and their columns
#: (in calm air a glide touches down 1.86 h away and the 120 deg square frame reaches 1.73 h
#: ahead and to the side, 2.45 h to its corners: the +-45 deg points lie in it, the others not)
GROUPS = {"height": [0], "wind (heading frame)": [1, 2],
          "hazard clearance, straight": [3], "hazard clearance, turns": list(range(4, 9)),
          "hazard clearance, +-45 deg (in the frame)": [4, 5],
          "hazard clearance, +-90, 180 deg": [6, 7, 8],
          "edge distance": list(range(9, 9 + len(TURNS_DEG)))}
#: the ridge penalties ``--alpha cv`` chooses from
ALPHAS = (1.0, 10.0, 100.0, 1e3, 1e4)


def features(agent, view_obs, layers=("bottleneck",)) -> list[np.ndarray]:
    """The actor encoder's features of one observation of the agent's view, one array per
    layer: its output (``"bottleneck"``, what the actor's MLP reads) or its flattened
    convolutional features (``"conv"``, before the Linear -> LayerNorm -> tanh bottleneck;
    ``networks.FrameEncoder``: output = head(convs(obs))), the convolutions run once."""
    policy = getattr(agent.model, "policy", agent.model)
    actor = policy.actor
    obs, _ = policy.obs_to_tensor(view_obs)
    with th.no_grad():         # SB3's extract_features: preprocess, then the extractor
        conv = actor.features_extractor.convs(
            preprocess_obs(obs, actor.observation_space, normalize_images=actor.normalize_images))
        out = {"conv": conv, "bottleneck": actor.features_extractor.head(conv)}
    return [out[layer][0].numpy() for layer in layers]


def fly(agents, task: dict, seed: int, episodes: int, layers=("bottleneck",)):
    """(per episode: features (n, d) of each agent at each layer, agent-major, labels (n, k));
    ``agents[0]`` flies."""
    env = gym.make(ENV_ID, **task)
    pilot = agents[0]
    out = []
    for k in tqdm(range(episodes), desc="probe episodes", unit="ep"):
        obs, _ = env.reset(seed=seed + k)
        pilot.reset(env)
        feats, labels, done = [[] for _ in range(len(agents) * len(layers))], [], False
        while not done:
            if pilot.observe(obs):
                view_obs = pilot.view.observation(np.asarray(obs))
                row = [f for agent in agents for f in features(agent, view_obs, layers)]
                for column, f in zip(feats, row):
                    column.append(f)
                labels.append(touchdown_geometry(env))
                pilot.fly(pilot.decide(obs))
            obs, _, terminated, truncated, _ = env.step(pilot._action)
            done = terminated or truncated
        out.append(([np.array(f) for f in feats], np.array(labels)))
    env.close()
    return out


def _ridge_fit(x_fit, y_fit, alpha: float):
    """(predict function) of a ridge regression on standardised features with an unpenalised
    intercept (features and labels centred on the fit rows)."""
    mu, sd, y0 = x_fit.mean(0), x_fit.std(0) + 1e-8, y_fit.mean(0)
    a = (x_fit - mu) / sd
    w = np.linalg.solve(a.T @ a + alpha * np.eye(a.shape[1]), a.T @ (y_fit - y0))
    return lambda x: ((x - mu) / sd) @ w + y0


def _r2(pred, y) -> float:
    """1 - residual / total sum of squares, pooled over the columns."""
    return float(1.0 - ((pred - y) ** 2).sum() / max(((y - y.mean(0)) ** 2).sum(), 1e-12))


def ridge_r2(x_fit, y_fit, x_test, y_test, alpha: float | str = 10.0) -> float:
    """Held-out R^2 of a ridge regression fitted on the first pair, pooled over the label
    columns.  ``alpha="cv"``: the penalty of ``ALPHAS`` that scores best on the fit rows' second
    half when fitted on their first (the test rows choose nothing), then refitted on all."""
    if alpha == "cv":
        half = len(x_fit) // 2
        scores = [_r2(_ridge_fit(x_fit[:half], y_fit[:half], a)(x_fit[half:]), y_fit[half:])
                  for a in ALPHAS]
        alpha = ALPHAS[int(np.argmax(scores))]
    return _r2(_ridge_fit(x_fit, y_fit, alpha)(x_test), y_test)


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
    parser.add_argument("--layer", nargs="+", choices=("bottleneck", "conv"),
                        default=["bottleneck"],
                        help="which features to probe: the encoder's output (bottleneck, what "
                             "the actor's MLP reads) and/or its flattened convolutional features")
    parser.add_argument("--alpha", default="10",
                        help="ridge penalty (> 0), or 'cv': chosen among "
                             f"{', '.join(f'{a:g}' for a in ALPHAS)} on the fit episodes alone")
    args = parser.parse_args()
    if args.alpha != "cv":
        try:
            alpha = float(args.alpha)
        except ValueError:
            alpha = float("nan")
        if not (alpha > 0 and np.isfinite(alpha)):
            parser.error(f"--alpha must be a positive number or 'cv', got {args.alpha!r}")
        args.alpha = alpha
    if args.episodes < 4:
        parser.error(f"--episodes must be >= 4, got {args.episodes}")
    if any(not 0 < h <= 150 for h in args.below):
        parser.error(f"--below heights must be in (0, 150] m, got {args.below}")
    th.set_num_threads(1)
    names = [None if p == "shipped" else p for p in args.policies]
    task = policy_task(names[0], dict(condition=args.condition, edge_visible=True))
    agents = [load_policy(n, task) for n in names]
    runs = fly(agents, task, args.seed, args.episodes, tuple(args.layer))
    columns = [p if len(args.layer) == 1 else f"{p} [{layer}]"
               for p in args.policies for layer in args.layer]
    print(f"{args.condition}, seeds {args.seed}-{args.seed + args.episodes - 1}, flown by "
          f"{args.policies[0]}; the first {args.episodes // 2} episodes fit, the rest score")
    for below in (None, *args.below):
        report(runs, args.episodes // 2, columns, below, args.alpha)


def report(runs, half: int, names, below: float | None, alpha=10.0) -> None:
    """The table of held-out R^2 per label group and feature column (``names``); ``below``:
    only the decisions with the payload lower than that [m] (label 0 is z_b / 75 - 1)."""
    def rows(part, i):
        feats = np.concatenate([r[0][i] for r in part])
        labels = np.concatenate([r[1] for r in part])
        keep = (slice(None) if below is None else labels[:, 0] < below / 75.0 - 1.0)
        return feats[keep], labels[keep]
    data = [(rows(runs[:half], i), rows(runs[half:], i)) for i in range(len(names))]
    where = "all decisions" if below is None else f"payload below {below:g} m"
    print(f"\n{where}: {len(data[0][0][1])} decisions fit, {len(data[0][1][1])} scored")
    print("held-out R^2 of a linear probe | " + " | ".join(names))
    for group, cols in GROUPS.items():
        cells = [ridge_r2(x_fit, y_fit[:, cols], x_test, y_test[:, cols], alpha)
                 for (x_fit, y_fit), (x_test, y_test) in data]
        print(f"{group} | " + " | ".join(f"{c:.3f}" for c in cells))


if __name__ == "__main__":
    main()
