"""Diagnostic (it chooses nothing; it reads the simulator for the truth only): variants of the
frames-only wind estimate (``baselines.drift.DriftEstimate``) replayed on the same recorded
flights of a policy, against the true wind at the confluence point now (heading frame: ahead,
right) at every decision above 30 m, camera backend.

The flights are flown once by the policy (default: the shipped one, steering by its own
estimate); at each decision the latest pooled frame the policy's view saw and the command it
flew are kept, and every variant is run on them afterwards (an estimate reads nothing else).

    python training/diagnostics/estimate_variants.py --condition windy --seed 14400 --episodes 60
    python training/diagnostics/estimate_variants.py --condition calm --seed 14460 --episodes 40

Session 16 (these two commands, the shipped policy of session 15): |estimate - wind now| median
(90th percentile) windy: plain 2.39 (4.89) m/s, STEADY 2.06 (4.50), each refinement alone 2.24-2.39;
calm: plain 1.09 (2.41), STEADY 1.00 (2.11), the running start alone 1.29 (it takes early noisy
samples whole); the windy condition's turbulence puts the wind now a median 2.42 m/s from the
episode's mean wind, so the mean wind is not the target.
"""

import argparse

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import alhat_mj
from alhat_mj.baselines.drift import DriftEstimate, heading_frame
from alhat_mj.learning.policies import load_policy
from alhat_mj.learning.view import pool_frames
from alhat_mj.results import policy_task

#: the variants compared: the plain estimate, the refined one and each refinement alone
VARIANTS = {
    "plain": {},
    "STEADY": DriftEstimate.STEADY,
    "baseline 1.2 s (rotation_steps 4)": dict(baseline=1.2, rotation_steps=4),
    "correlate_values": dict(correlate_values=True),
    "arc_air": dict(arc_air=True),
    "running_start": dict(running_start=True),
}


def record(condition: str, seed: int, episodes: int, policy=None) -> list[dict]:
    """Per episode: its task config, decision period, and per decision the pooled latest frame,
    the command flown, the true height and the true wind now and the mean wind (heading
    frame)."""
    kw = policy_task(policy, {"condition": condition})     # the policy's own camera
    agent, env = load_policy(policy, kw), gym.make(alhat_mj.ENV_ID, **kw)
    flights = []
    for i in tqdm(range(episodes), desc=f"flights ({condition})", unit="episode"):
        obs, _ = env.reset(seed=seed + i)
        agent.reset(env.unwrapped)
        physics, cfg = env.unwrapped.physics, env.unwrapped.task.config
        field = physics.flight.wind
        rec = dict(frames=[], actions=[], height=[], now=[], mean=[])
        k, done = 0, False
        while not done:
            action = agent.act(obs)
            if k % agent.action_repeat == 0:
                c, heading = physics.confluence_position(), physics.heading()
                rec["frames"].append(pool_frames(np.asarray(obs), agent.view.pool)[-1].copy())
                rec["actions"].append(np.clip(np.asarray(action, float), 0.0, 1.0))
                rec["height"].append(float(c[2]))
                rec["now"].append(heading_frame(physics.flight.wind_at(c), heading))
                # the mean wind: the sheared mean of the field, without turbulence or gust
                s = field.shear_factor(float(c[2]))[0] if field.speed else 0.0
                d = field._d if field.speed else (0.0, 0.0)
                mean = (field.steady[0] + s * field.speed * d[0],
                        field.steady[1] + s * field.speed * d[1])
                rec["mean"].append(heading_frame(mean, heading))
            obs, _, terminated, truncated, _ = env.step(action)
            done, k = terminated or truncated, k + 1
        rec = {key: np.array(v) for key, v in rec.items()}
        rec["task"], rec["period"] = cfg, cfg.control_timestep * agent.action_repeat
        flights.append(rec)
    env.close()
    return flights


def errors(flights: list[dict], params: dict, target: str = "now") -> np.ndarray:
    """|estimate - truth| [m/s] at every decision above 30 m with an estimate."""
    out = []
    for f in flights:
        estimate = DriftEstimate(**params)
        estimate.reset(f["task"], f["period"])
        for k, (frame, action) in enumerate(zip(f["frames"], f["actions"])):
            estimate.update(frame)
            if estimate.wind is not None and f["height"][k] >= 30.0:
                out.append(np.linalg.norm(np.asarray(estimate.wind) - f[target][k]))
            estimate.record(action)
    return np.array(out)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--condition", default="windy")
    parser.add_argument("--seed", type=int, default=14400)
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--policy", default=None,
                        help="a policy with wind_estimate (default: the shipped one)")
    args = parser.parse_args()
    flights = record(args.condition, args.seed, args.episodes, args.policy)
    gap = np.concatenate([np.linalg.norm(f["now"] - f["mean"], axis=1)[f["height"] >= 30]
                          for f in flights])
    print(f"{args.condition}: the wind now lies a median {np.median(gap):.2f} m/s from the "
          f"mean wind (turbulence)")
    for name, params in VARIANTS.items():
        e = errors(flights, params)
        print(f"  {name:36s} |estimate - wind now| median {np.median(e):.2f} m/s "
              f"(90th percentile {np.percentile(e, 90):.2f}), {len(e)} decisions")


if __name__ == "__main__":
    main()
