"""Diagnostic (it chooses nothing; it reads the simulator's truth): the last seconds of a
policy's episodes, to see how a flip comes about (session 32).

It flies ``--policy`` on each of ``--seeds`` (camera backend and the policy's own camera unless
``--set`` says otherwise) and prints, every ``--every`` control steps (0.1 s each) over the last
``--last`` seconds, the payload's height [m], the canopy's roll, pitch and yaw [deg]
(``Physics.canopy_euler``, world frame) and the brake deflections (0..1).

    python training/diagnostics/flip_tracks.py --policy shipped --condition windy \\
        --set edge_visible=true --seeds 53127 53282
"""

from __future__ import annotations

import argparse

import numpy as np

from alhat_mj.cli import _add_task_options, _task_kwargs
from alhat_mj.evaluation import SampledPolicy, evaluate
from alhat_mj.results import policy_named, policy_task


def step_sample(env) -> tuple:
    """(height [m], roll, pitch, yaw [deg], left brake, right brake) at one control step."""
    roll, pitch, yaw = np.degrees(env.physics.canopy_euler())
    left, right = np.asarray(env.physics.brake_deflection(), dtype=float).reshape(2)
    return (env.physics.payload_position()[2], roll, pitch, yaw, left, right)


def tracks(policy: str, env_kwargs: dict, seeds) -> list[tuple[str, np.ndarray, float]]:
    """(outcome, the (T, 6) per-step samples of ``step_sample``, control timestep [s]) of the
    episode of each of ``seeds``, the policy loaded once."""
    import torch
    torch.set_num_threads(1)
    env_kwargs = policy_task(policy, env_kwargs)
    recorder = SampledPolicy(policy_named(policy, env_kwargs), step_sample)
    episodes = []
    for seed in seeds:
        result = evaluate(recorder, 1, seed, env_kwargs=env_kwargs, progress=False)
        episodes.append((result.records[0].outcome, np.asarray(recorder.tracks[-1], dtype=float),
                         float(result.task["control_timestep"])))
    return episodes


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default="shipped", help="a baseline, a policy folder or a "
                        "run model (default: the shipped policy)")
    parser.add_argument("--seeds", type=int, nargs="+", required=True)
    parser.add_argument("--last", type=float, default=6.0, help="seconds before the end shown")
    parser.add_argument("--every", type=int, default=4, help="show every N-th control step")
    _add_task_options(parser)
    args = parser.parse_args(argv)
    if args.last <= 0 or args.every < 1:
        parser.error(f"--last must be > 0 and --every >= 1, got {args.last} and {args.every}")
    policy = None if args.policy == "shipped" else args.policy
    for seed, (outcome, track, dt) in zip(args.seeds,
                                          tracks(policy, _task_kwargs(args), args.seeds)):
        print(f"seed {seed}: {outcome} after {len(track) * dt:.1f} s")
        for row in track[-int(round(args.last / dt))::args.every]:
            h, roll, pitch, yaw, left, right = row
            print(f"  h {h:5.1f} m  roll {roll:4.0f}  pitch {pitch:4.0f}  yaw {yaw:5.0f} deg  "
                  f"brakes {left:.2f} {right:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
