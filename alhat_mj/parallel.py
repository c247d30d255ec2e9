"""An evaluation split over local worker processes (``alhat evaluate --workers N``).

The episodes S .. S+N-1 are cut into contiguous chunks; each worker builds the policy from its
name or path (``results.policy_named``) and its own env, and evaluates its chunks with
``evaluation.evaluate``.  Every episode depends only on its seed (the env is re-seeded and the
policy reset at each), so the records are those of the serial run, put back in seed order.
Workers start from a fork server that has imported this package but holds no OpenGL context and
no torch threads (``multiprocessing`` "forkserver"), so they start in well under a second and
share nothing that breaks after a fork.  A worker that dies (killed, out of memory) fails the
whole evaluation with an error saying how many episodes were not run: never a table with
episodes missing.

This is the local half of issue 17's scale-out; a Ray backend for clusters is not built yet.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

from .evaluation import EpisodeRecord, EvaluationResult

__all__ = ["evaluate_parallel", "evaluate_named", "chunks"]


def chunks(episodes: int, seed: int, workers: int) -> list[tuple[int, int]]:
    """(first seed, count) of contiguous chunks covering seeds seed .. seed+episodes-1, about
    four per worker (so a slow chunk does not hold the others up)."""
    n = max(1, min(episodes, 4 * workers))
    size, extra = divmod(episodes, n)
    out, start = [], seed
    for k in range(n):
        count = size + (k < extra)
        out.append((start, count))
        start += count
    return out


def _run_chunk(name, start: int, count: int, env_kwargs: dict):
    from .evaluation import evaluate
    from .results import policy_named

    result = evaluate(policy_named(name, env_kwargs), episodes=count, seed=start,
                      env_kwargs=env_kwargs)
    return result.policy, result.task, [r.__dict__.copy() for r in result.records]


def evaluate_parallel(name, episodes: int, seed: int, env_kwargs: dict | None = None,
                      workers: int = 2, progress: bool = True) -> EvaluationResult:
    """``evaluate(policy_named(name), episodes, seed, env_kwargs)`` over ``workers`` local
    processes; the same result as the serial run."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    env_kwargs = dict(env_kwargs or {})
    parts = chunks(episodes, seed, workers)
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["alhat_mj", "alhat_mj.evaluation"])
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=episodes, desc=f"{name or 'sac'} ({workers} workers)", unit="ep")
    records, policy, task, done = [], None, None, 0
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            futures = {pool.submit(_run_chunk, name, start, count, env_kwargs): count
                       for start, count in parts}
            for future in as_completed(futures):
                policy, task, rows = future.result()
                records.extend(rows)
                done += futures[future]
                if bar is not None:
                    bar.update(futures[future])
    except BrokenProcessPool:
        raise RuntimeError(f"evaluate: a worker process died; {episodes - done} of {episodes} "
                           f"episodes were not run (no partial result is reported)") from None
    finally:
        if bar is not None:
            bar.close()
    records.sort(key=lambda r: r["seed"])
    return EvaluationResult(policy=policy, seed=seed, episodes=episodes,
                            records=[EpisodeRecord(**r) for r in records], task=task)


def evaluate_named(name, episodes: int, seed: int, env_kwargs: dict | None = None,
                   workers: int = 1, progress: bool = True) -> EvaluationResult:
    """``evaluate`` of the policy called ``name`` (``results.policy_named``) in this process
    (``workers`` 1) or split over ``workers`` local processes (``evaluate_parallel``)."""
    if workers == 1:
        from .evaluation import evaluate
        from .results import policy_named
        return evaluate(policy_named(name, env_kwargs), episodes=episodes, seed=seed,
                        env_kwargs=env_kwargs, progress=progress)
    return evaluate_parallel(name, episodes, seed, env_kwargs, workers=workers,
                             progress=progress)
