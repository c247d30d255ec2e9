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

``--low`` compares, below 30 m (15-30 m and 0-15 m, where the plain estimate takes no samples
and holds its last value), the plain estimate with ones that go on sampling lower
(``min_height``) and faster (``tau``):

    python training/diagnostics/estimate_variants.py --condition windy --seed 64840 \\
        --episodes 60 --low

Session 35 (this command, the shipped policy): the wind now lies a median 2.75 / 2.93 / 3.31 m/s
from the mean wind above 30 m / at 15-30 m / below 15 m; |estimate - wind now| medians
plain 2.43 / 2.79 / 3.57, sampling down to 5 m 2.42 / 2.55 / 3.29, down to 5 m with tau 1 s
2.22 / 2.64 / 3.65 m/s: sampling lower gains about 0.3 m/s below 30 m, against gusts of about
3 m/s, so the frames-only estimate does not follow the gusts at any height.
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
#: ``--low``: the plain estimate against ones sampling lower and faster, in height bands [m]
LOW_VARIANTS = {
    "plain": {},
    "min_height 10 m": dict(min_height=10.0),
    "min_height 5 m": dict(min_height=5.0),
    "min_height 10 m, tau 1.5 s": dict(min_height=10.0, tau=1.5),
    "min_height 5 m, tau 1 s": dict(min_height=5.0, tau=1.0),
}
LOW_BANDS = ((30.0, np.inf), (15.0, 30.0), (0.0, 15.0))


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


def errors(flights: list[dict], params: dict, target: str = "now",
           band: tuple[float, float] = (30.0, np.inf)) -> np.ndarray:
    """|estimate - truth| [m/s] at every decision with an estimate whose height [m] lies in
    ``band`` = [low, high) (default: above 30 m)."""
    out = []
    for f in flights:
        estimate = DriftEstimate(**params)
        estimate.reset(f["task"], f["period"])
        for k, (frame, action) in enumerate(zip(f["frames"], f["actions"])):
            estimate.update(frame)
            if estimate.wind is not None and band[0] <= f["height"][k] < band[1]:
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
    parser.add_argument("--low", action="store_true",
                        help="compare estimates that sample lower and faster, in height bands")
    args = parser.parse_args()
    flights = record(args.condition, args.seed, args.episodes, args.policy)
    variants, bands = (LOW_VARIANTS, LOW_BANDS) if args.low else (VARIANTS, LOW_BANDS[:1])
    for band in bands:
        gap = np.concatenate([np.linalg.norm(f["now"] - f["mean"], axis=1)[
            (f["height"] >= band[0]) & (f["height"] < band[1])] for f in flights])
        print(f"{args.condition}, heights [{band[0]:g}, {band[1]:g}) m: the wind now lies a "
              f"median {np.median(gap):.2f} m/s from the mean wind (turbulence)")
        for name, params in variants.items():
            e = errors(flights, params, band=band)
            print(f"  {name:36s} |estimate - wind now| median {np.median(e):.2f} m/s "
                  f"(90th percentile {np.percentile(e, 90):.2f}), {len(e)} decisions")


if __name__ == "__main__":
    main()
