"""Diagnostic (it chooses nothing; it reads the simulator for the truth only): how right the
seen-ground plane (``alhat_mj.baselines.seen_ground.GroundMap``) is on a policy's flights.

A policy flies (default: the shipped one); beside it a view with ``ground_map`` (the policy's
own recipe plus the map) takes the same frames and commands, so its wind estimate is the
policy's.  At every decision each plane pixel the map has marked is checked against the truth
at the ground point it stands for: the point at its offset (``reach`` x the frame's pixel
offsets, module docstring of ``seen_ground``) from the *true* confluence point along the *true*
heading at the *true* height, hazard if a hazard contains it or, with ``edge_visible``, if it
lies beyond the world edge.  Pixels are split into the latest frame's footprint (the plane's
central half) and the rest (memory).  Also: the dead-reckoned displacement over the last 10 s
against the true one, as a share of the height (the plane's scale).

    python training/diagnostics/ground_map_truth.py --condition windy --seed 30700 --episodes 8

``--figure F.png`` also draws the first episode at four heights: the latest pooled frame, the
plane, and the truth at the plane's pixels (where the plane has seen ground).
"""

import argparse
import json
import math

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import alhat_mj
from alhat_mj.baselines.seen_ground import GroundMap
from alhat_mj.learning.config import TrainConfig
from alhat_mj.learning.policies import load_policy
from alhat_mj.learning.view import agent_view
from alhat_mj.resources import SHIPPED_NAME, policy_path
from alhat_mj.results import policy_task
from alhat_mj.task.observation import focal_length


def truth(plane_shape, map_: GroundMap, position, heading, hazards, cfg) -> np.ndarray:
    """True hazard (bool (V, U)) at the ground point of every plane pixel (module docstring)."""
    rows, cols = plane_shape
    step = map_.reach * max(1.0, position[2]) / focal_length(rows, cfg.fovy)
    ahead = (rows / 2.0 - np.arange(rows) - 0.5)[:, None] * step * np.ones((1, cols))
    right = (np.arange(cols) + 0.5 - cols / 2.0)[None, :] * step * np.ones((rows, 1))
    hx, hy = heading
    x = position[0] + ahead * hx + right * hy
    y = position[1] + ahead * hy - right * hx
    points = np.stack([x.ravel(), y.ravel()], axis=1)
    hazard = hazards.contains(points).reshape(rows, cols)
    if cfg.edge_visible:
        hazard |= np.maximum(np.abs(x), np.abs(y)) > cfg.world_half_extent
    return hazard


def fly(condition: str, seed: int, episodes: int, policy=None, extra: dict | None = None,
        map_params: dict | None = None):
    """Per decision: (agreement of the footprint's marked pixels, of the memory's, their
    counts, the true hazard share of the memory's, height, the 10 s displacement error / h)."""
    kw = {**policy_task(policy, {"condition": condition}), **(extra or {})}
    agent, env = load_policy(policy, kw), gym.make(alhat_mj.ENV_ID, **kw)
    meta = json.loads((policy_path(policy or SHIPPED_NAME) / "metadata.json").read_text())
    view = agent_view(TrainConfig.from_dict({**meta["config"], "ground_map": True}))
    view.ground = GroundMap(view.wind.estimate, **(map_params or {}))
    rows, snaps = [], []
    for e in tqdm(range(episodes), desc=f"flights ({condition})", unit="episode"):
        obs, _ = env.reset(seed=seed + e)
        agent.reset(env.unwrapped)
        u = env.unwrapped
        view.set_task(u.task.config)
        physics, cfg = u.physics, u.task.config
        k, done, track = 0, False, []
        while not done:
            obs = np.asarray(obs)
            view.reset(obs) if k == 0 else view.push(obs)
            action = agent.act(obs)
            if k % view.action_repeat == 0:
                plane = view.observation(obs)[0]
                c, heading = physics.confluence_position(), physics.heading()
                track.append((view.ground.position.copy(), view.ground.heading, c.copy(),
                              heading))
                real = truth(plane.shape, view.ground, c, heading, u.task.hazards, cfg)
                marked = plane != GroundMap.UNSEEN
                centre = np.zeros_like(marked)
                q = plane.shape[0] // 4
                centre[q:-q, q:-q] = True
                agree = (plane == GroundMap.HAZARD) == real
                lag = int(round(10.0 / view.wind.estimate.period))
                drift = math.nan
                if len(track) > lag:
                    (p0, _, c0, h0), (p1, _, c1, _) = track[-lag - 1], track[-1]
                    a0 = math.atan2(h0[1], h0[0])
                    est = p1 - p0     # in the map frame, whose x is the release heading
                    # the true displacement, turned into the map frame by the heading error
                    # at the window's start (estimated heading - true heading there)
                    turn = track[-lag - 1][1] - a0
                    ct, st = math.cos(turn), math.sin(turn)
                    d = c1[:2] - c0[:2]
                    true = np.array([ct * d[0] - st * d[1], st * d[0] + ct * d[1]])
                    drift = float(np.linalg.norm(est - true) / max(1.0, c[2]))
                if e == 0 and (not snaps or c[2] < 0.5 * snaps[-1][0]):
                    snaps.append((float(c[2]), pool_latest(obs, view), plane.copy(), real))
                mem = marked & ~centre
                rows.append((agree[marked & centre].mean() if (marked & centre).any() else math.nan,
                             agree[mem].mean() if mem.any() else math.nan,
                             int((marked & centre).sum()), int(mem.sum()),
                             real[mem].mean() if mem.any() else math.nan, float(c[2]), drift))
                view.record(action)
            obs, _, terminated, truncated, _ = env.step(action)
            done, k = terminated or truncated, k + 1
    env.close()
    return np.array(rows, dtype=float), snaps


def pool_latest(obs: np.ndarray, view) -> np.ndarray:
    """The latest frame as the view pools it."""
    from alhat_mj.learning.view import pool_frames
    return pool_frames(obs[-1:], view.pool)[0]


def draw(snaps, path: str) -> None:
    """Frame, plane and truth at each snapshot's height (module docstring)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(snaps), 3, figsize=(7.5, 2.5 * len(snaps)), squeeze=False)
    for row, (h, frame, plane, real) in zip(axes, snaps):
        truth_img = np.where(plane == GroundMap.UNSEEN, GroundMap.UNSEEN,
                             np.where(real, GroundMap.HAZARD, GroundMap.CLEAR))
        q = plane.shape[0] // 4
        for ax, img, title in zip(row, (frame, plane, truth_img),
                                  (f"latest frame, h = {h:.0f} m", "seen-ground plane",
                                   "truth where seen")):
            ax.imshow(img, cmap="gray", vmin=0, vmax=255)
            ax.set_title(title, fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
            if ax is not row[0]:
                ax.add_patch(matplotlib.patches.Rectangle((q - 0.5, q - 0.5), 2 * q, 2 * q,
                                                          fill=False, ec="tab:orange", lw=1))
    fig.suptitle("heading up; the orange square is the latest frame's footprint", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--condition", default="windy")
    parser.add_argument("--seed", type=int, default=30700)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--policy", default=None,
                        help="a policy with wind_estimate (default: the shipped one)")
    parser.add_argument("--figure", default=None, help="draw the first episode into this PNG")
    parser.add_argument("--map", nargs="*", default=[], metavar="KEY=VALUE",
                        help="GroundMap arguments other than its defaults (numbers; "
                             "registration=0 turns the registration off)")
    args = parser.parse_args()
    params = {}
    for item in args.map:
        key, _, value = item.partition("=")
        params[key] = int(value) if key in ("registration", "rotation_steps") else float(value)
    r, snaps = fly(args.condition, args.seed, args.episodes, args.policy,
                   {"edge_visible": True}, params)
    if args.figure:
        draw(snaps[:4], args.figure)
    for lo, hi in ((60, 200), (30, 60), (10, 30), (0, 10)):
        s = r[(r[:, 5] >= lo) & (r[:, 5] < hi)]
        if not len(s):
            continue
        print(f"height {lo:3d}-{hi:3d} m: footprint agreement {np.nanmean(s[:, 0]):.3f} "
              f"({s[:, 2].mean():.0f} px), memory agreement {np.nanmean(s[:, 1]):.3f} "
              f"({s[:, 3].mean():.0f} px, true hazard share {np.nanmean(s[:, 4]):.3f}), "
              f"10 s displacement error {np.nanmedian(s[:, 6]):.2f} h (median), "
              f"{len(s)} decisions")


if __name__ == "__main__":
    main()
