"""A saved policy flown with a camera it was not trained with (session 18).

``alhat evaluate`` flies a saved policy with the camera it was trained with and refuses another
(``load_policy``'s camera check). This diagnostic flies it anyway (``any_camera=True``) in the
task the command line gives, e.g. the wide-camera candidate of ``windy_wide.toml`` with the world
edge visible, or the shipped 60 deg policy with it, and writes the ``alhat evaluate --json``
file, which ``alhat compare`` pairs with any other on the same seeds. It chooses nothing.

    python training/diagnostics/other_camera.py --policy runs/windy_wide/model_6000.zip \\
        --condition windy --set fovy=120 --set edge_visible=true --seed 18000 --episodes 200 \\
        --workers 2 --json cand_edge_windy.json
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

from alhat_mj.cli import _add_task_options, _task_kwargs


def _chunk(policy, start, count, env):
    from alhat_mj.evaluation import evaluate
    from alhat_mj.learning.policies import load_policy
    result = evaluate(load_policy(policy, env, any_camera=True), episodes=count, seed=start,
                      env_kwargs=env, progress=False)
    return result.policy, result.task, [r.__dict__.copy() for r in result.records]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=None, help="a saved policy or a run's model "
                        "(default: the shipped policy)")
    parser.add_argument("--seed", type=int, required=True, help="first seed")
    parser.add_argument("--episodes", type=int, default=200, help="episodes (default 200)")
    parser.add_argument("--workers", type=int, default=1, help="local processes (default 1)")
    parser.add_argument("--json", required=True, help="the evaluate --json file to write")
    _add_task_options(parser)
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.workers < 1:
        parser.error(f"--episodes and --workers must be >= 1, got {args.episodes}, "
                     f"{args.workers}")
    from alhat_mj.evaluation import format_table
    from alhat_mj.parallel import chunks, gathered
    env = _task_kwargs(args)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        parts = [pool.submit(_chunk, args.policy, s, n, env)
                 for s, n in chunks(args.episodes, args.seed, args.workers)]
        outs = [p.result() for p in parts]
    records = [r for _, _, rows in outs for r in rows]
    result = gathered(records, outs[0][0], args.seed, args.episodes, outs[0][1])
    print(format_table([result]))
    print(f"written to {result.save_json(args.json)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
