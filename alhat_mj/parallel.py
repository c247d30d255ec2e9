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

``evaluate_named`` chooses: serial, Ray tasks (``distributed.evaluate_ray``, local or on a
cluster) where Ray is installed, else these local processes.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from functools import partial

from .checks import integer_parameter
from .evaluation import EpisodeRecord, EvaluationResult

__all__ = ["evaluate_parallel", "evaluate_named", "map_chunks", "chunks", "progress_bar",
           "gathered", "ENGINES"]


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


def progress_bar(name, episodes: int, label: str):
    """The progress bar over all ``episodes`` of a split evaluation (``label``: what runs
    them): a ``tqdm``."""
    from tqdm.auto import tqdm
    return tqdm(total=episodes, desc=f"{name or 'sac'} ({label})", unit="ep")


def gathered(rows: list[dict], policy, seed: int, episodes: int, task) -> EvaluationResult:
    """The ``EvaluationResult`` of the chunks' record dicts ``rows``, in seed order."""
    rows = sorted(rows, key=lambda r: r["seed"])
    return EvaluationResult(policy=policy, seed=seed, episodes=episodes,
                            records=[EpisodeRecord(**r) for r in rows], task=task)


def _run_chunk(name, start: int, count: int, env_kwargs: dict):
    from .evaluation import evaluate
    from .results import policy_named

    result = evaluate(policy_named(name, env_kwargs), episodes=count, seed=start,
                      env_kwargs=env_kwargs)
    return result.policy, result.task, [r.__dict__.copy() for r in result.records]


def map_chunks(run, episodes: int, seed: int, workers: int, bar: str | None = None,
               what: str = "evaluate") -> list:
    """``run(start, count)`` (a picklable callable: a module-level function or a
    ``functools.partial`` of one) for every chunk of ``chunks(episodes, seed, workers)``, over
    ``workers`` local processes from a fork server; the results in chunk order.  ``bar``: the
    name on a progress bar over the episodes (``progress_bar``), None for none.  A worker that dies
    fails the whole run with a ``RuntimeError`` (``what`` names the run) saying how many
    episodes were not run: never a partial result."""
    workers = integer_parameter("workers", workers, 1)
    parts = chunks(episodes, seed, workers)
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["alhat_mj", "alhat_mj.evaluation"])
    results, done = [None] * len(parts), 0
    if bar is not None:
        bar = progress_bar(bar, episodes, f"{workers} workers")
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            futures = {pool.submit(run, start, count): k for k, (start, count) in enumerate(parts)}
            for future in as_completed(futures):
                k = futures[future]
                results[k] = future.result()
                done += parts[k][1]
                if bar is not None:
                    bar.update(parts[k][1])
    except BrokenProcessPool:
        raise RuntimeError(f"{what}: a worker process died; {episodes - done} of {episodes} "
                           f"episodes were not run (no partial result is reported)") from None
    finally:
        if bar is not None:
            bar.close()
    return results


def evaluate_parallel(name, episodes: int, seed: int, env_kwargs: dict | None = None,
                      workers: int = 2, progress: bool = True) -> EvaluationResult:
    """``evaluate(policy_named(name), episodes, seed, env_kwargs)`` over ``workers`` local
    processes (``map_chunks``); the same result as the serial run."""
    env_kwargs = dict(env_kwargs or {})
    parts = map_chunks(partial(_run_chunk, name, env_kwargs=env_kwargs), episodes, seed,
                       workers, bar=(name or "sac") if progress else None)
    records = [row for _, _, rows in parts for row in rows]
    policy, task = parts[-1][0], parts[-1][1]
    return gathered(records, policy, seed, episodes, task)


#: how ``evaluate_named`` spreads the episodes when ``workers`` > 1
ENGINES = ("auto", "ray", "processes")
_NOTICE_SHOWN = False


def _engine(engine: str, address: str | None) -> str:
    """The engine an evaluation runs on: "ray" where Ray is installed (or an address names a
    cluster), else "processes" (with a one-line notice, once per process)."""
    global _NOTICE_SHOWN
    from . import distributed
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if address is not None and engine == "processes":
        raise ValueError(f"--address {address!r} needs the Ray engine, not local processes")
    if engine == "processes":
        return engine
    if distributed.available():
        return "ray"
    if address is not None or engine == "ray":
        raise ValueError(f"--address / the Ray engine: {distributed.MISSING}")
    if not _NOTICE_SHOWN:
        import sys
        print(distributed.NOT_INSTALLED, file=sys.stderr)
        _NOTICE_SHOWN = True
    return "processes"


def evaluate_named(name, episodes: int, seed: int, env_kwargs: dict | None = None,
                   workers: int = 1, progress: bool = True, address: str | None = None,
                   engine: str = "auto") -> EvaluationResult:
    """``evaluate`` of the policy called ``name`` (``results.policy_named``): in this process
    (``workers`` 1, no cluster address), else split over ``workers`` Ray tasks (on the cluster
    at ``address`` or ``RAY_ADDRESS``, or a local Ray instance) or, without Ray or with
    ``engine="processes"``, over local processes (``evaluate_parallel``).  Every way gives the
    records of the serial run.  The policy flies the camera it was trained with where
    ``env_kwargs`` set no ``fovy`` (``results.policy_task``)."""
    from .distributed import address_from_env, evaluate_ray
    from .results import policy_task
    env_kwargs = policy_task(name, env_kwargs)
    address = address_from_env(address)
    if workers == 1 and address is None:
        from .evaluation import evaluate
        from .results import policy_named
        return evaluate(policy_named(name, env_kwargs), episodes=episodes, seed=seed,
                        env_kwargs=env_kwargs, progress=progress)
    if _engine(engine, address) == "ray":
        return evaluate_ray(name, episodes, seed, env_kwargs, workers=workers, address=address,
                            progress=progress)
    return evaluate_parallel(name, episodes, seed, env_kwargs, workers=workers,
                             progress=progress)
