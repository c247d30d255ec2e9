"""Diagnostic (it chooses nothing): a policy deciding every N control steps (session 37).

The learnt agent decides every ``action_repeat`` = 2 control steps (0.2 s) and holds its
command in between; the baselines decide at every control step (0.1 s).  This flies a policy
with each of ``--holds`` N control steps between decisions on the same seeds, so that what the
decision rate costs it can be read against the same episodes flown at another N.  A baseline's
command is held (zero-order hold: it is asked at steps 0, N, 2N, ... and sees the env only
then; a baseline that counts time itself, the circle heuristic, is refused).  A trained policy
(``shipped``, a policy folder or a run model) is flown with its view's decision period set to N
(``AgentView.action_repeat``, and its wind estimate's period with it: the frame stack and the
history lags are per control step, so nothing else changes) — a network trained at another
period, flown untrained at this one.

    python training/diagnostics/decision_rate.py --policy vector-field --condition windy \\
        --set edge_visible=true --backend analytic --seed 71500 --episodes 400 --holds 1 2 \\
        --json-prefix DIR/vf_hold
    python training/diagnostics/decision_rate.py --policy shipped --condition windy \\
        --set edge_visible=true --seed 71500 --episodes 400 --holds 1 --json-prefix DIR/sac_hold
"""

from __future__ import annotations

import argparse

import numpy as np

from alhat_mj.baselines import BASELINES
from alhat_mj.checks import integer_parameter
from alhat_mj.cli import _add_task_options, _task_kwargs
from alhat_mj.evaluation import evaluate_side_by_side
from alhat_mj.results import policy_named, policy_task

#: baselines whose command depends on how often they are asked (they count decisions)
COUNTS_TIME = ("circle-heuristic",)


def control_steps(hold) -> int:
    """``hold`` as a count of control steps, an integer >= 1; else a ValueError naming it."""
    return integer_parameter("hold", hold, 1)


class HeldPolicy:
    """``agent`` asked every ``hold`` control steps, its command flown in between."""

    def __init__(self, agent, hold: int):
        self.agent, self.hold = agent, control_steps(hold)
        self.name = f"{getattr(agent, 'name', type(agent).__name__)} (hold {self.hold})"
        self._step, self._action = 0, None

    def reset(self, env=None) -> None:
        self.agent.reset(env)
        self._step, self._action = 0, None

    def act(self, obs, env=None):
        if self._step % self.hold == 0:
            self._action = np.asarray(self.agent.act(obs, env), dtype=np.float32)
        self._step += 1
        return self._action


def with_period(policy: str, hold: int, env_kwargs: dict, seed: int):
    """``policy`` (a name) deciding every ``hold`` control steps (module docstring)."""
    agent = policy_named(None if policy == "shipped" else policy, env_kwargs, seed=seed)
    view = getattr(agent, "view", None)
    if view is None:
        return HeldPolicy(agent, hold)
    view.set_decision_period(control_steps(hold))
    agent.name = f"{agent.name} (every {view.action_repeat})"
    return agent


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default="vector-field",
                        help="a baseline (default vector-field), shipped, a policy folder or a "
                        "run model")
    parser.add_argument("--seed", type=int, default=71500)
    parser.add_argument("--episodes", type=int, default=400)
    parser.add_argument("--holds", type=int, nargs="+", default=[1, 2],
                        help="control steps each command is held (default 1 2)")
    parser.add_argument("--json-prefix", default=None,
                        help="write each flight to PREFIX{N}.json (alhat evaluate's format)")
    _add_task_options(parser)
    args = parser.parse_args(argv)
    if args.policy in COUNTS_TIME:
        parser.error(f"--policy {args.policy}: it counts its own decisions; a hold would "
                     "confuse its clock")
    if any(h < 1 for h in args.holds) or args.episodes < 1:
        parser.error(f"--holds must be >= 1 and --episodes >= 1, got {args.holds} and "
                     f"{args.episodes}")
    if len(set(args.holds)) != len(args.holds):
        parser.error(f"--holds must not repeat one, got {args.holds}")
    env_kwargs = _task_kwargs(args)
    if args.policy not in BASELINES:
        import torch
        torch.set_num_threads(1)
        env_kwargs = policy_task(None if args.policy == "shipped" else args.policy, env_kwargs)
    policies = {hold: with_period(args.policy, hold, env_kwargs, args.seed)
                for hold in args.holds}
    evaluate_side_by_side(
        policies, args.episodes, args.seed, env_kwargs, args.json_prefix,
        label=lambda hold, r: f"hold {hold} ({hold * r.task['control_timestep']:.1f} s)",
        head=lambda first, hold: f"hold {first} against {hold}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
