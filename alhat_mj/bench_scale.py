"""The scale-out figures of ``alhat bench`` (issue 17), each a ratio of two wall times measured
in one run on the same cores:

* ``evaluation_bench``: one evaluation serially, over ``workers`` local processes
  (``parallel.evaluate_parallel``, worker start-up included) and as Ray tasks on a local Ray
  instance (``distributed.evaluate_ray``; the instance's start is timed apart, the first Ray
  evaluation pays the workers' imports, the second finds them warm), and whether the records
  are identical;
* ``collection_bench``: transitions per second the training env delivers with ``n_envs`` 1
  and 2, per observation backend (``view.make_train_vec_env``, random brakes, no learning);
* ``sweep_bench``: a 5-seed sweep of a tiny config (``sweep.run_sweep``, Ray Tune, as many
  trials at once as there are CPUs) against five sequential ``train`` runs of it in this
  process.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

__all__ = ["evaluation_bench", "collection_bench", "sweep_bench", "format_scale"]

#: the tiny config of ``sweep_bench`` (fields of ``TrainConfig``)
TINY = dict(learning_starts=50, buffer_size=1000, batch_size=32, eval_episodes=2,
            demo_policy="", bc_weight=0.0, history=(),
            env={"observation_backend": "analytic", "image_size": [32, 32]})


def _timed(fn):
    t0 = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - t0


def evaluation_bench(episodes: int = 48, workers: int = 2) -> dict:
    """Wall times of one evaluation (``episodes`` windy episodes of the image heuristic,
    analytic backend): serial, local processes, Ray (cold and warm workers)."""
    from . import distributed
    from .baselines import make_baseline
    from .evaluation import evaluate
    from .parallel import evaluate_parallel

    kwargs = dict(observation_backend="analytic", condition="windy")
    serial, t_serial = _timed(lambda: evaluate(make_baseline("image-heuristic"),
                                               episodes=episodes, seed=0, env_kwargs=kwargs))
    split, t_proc = _timed(lambda: evaluate_parallel("image-heuristic", episodes, 0, kwargs,
                                                     workers=workers, progress=False))
    records = serial.to_dict()["records"]
    out = {"episodes": episodes, "workers": workers, "serial_s": t_serial,
           "processes_s": t_proc, "processes_over_serial": t_proc / t_serial,
           "processes_records_identical": split.to_dict()["records"] == records}
    if distributed.available():
        _, t_start = _timed(lambda: distributed.connect(cpus=workers))
        runs = []
        for _ in range(2):
            result, t = _timed(lambda: distributed.evaluate_ray(
                "image-heuristic", episodes, 0, kwargs, workers=workers, progress=False))
            runs.append(t)
        out.update(ray_start_s=t_start, ray_cold_s=runs[0], ray_warm_s=runs[1],
                   ray_cold_over_serial=runs[0] / t_serial,
                   ray_warm_over_serial=runs[1] / t_serial,
                   ray_records_identical=result.to_dict()["records"] == records)
    return out


def collection_bench(steps: int = 300, n_envs=(1, 2),
                     backends=("analytic", "camera")) -> dict:
    """Transitions per second of the base recipe's training env for each ``n_envs`` and
    observation backend (``steps`` vector steps of random brakes after a reset; process
    start-up excluded)."""
    import numpy as np
    from stable_baselines3.common.vec_env import DummyVecEnv

    from .learning import TrainConfig
    from .learning.view import make_train_vec_env

    out = {"steps": steps, "transitions_per_s": {}, "speedup": {}}
    for backend in backends:
        rates = {}
        for n in n_envs:
            cfg = TrainConfig(n_envs=n, env={"observation_backend": backend})
            env = make_train_vec_env(cfg)
            vec = DummyVecEnv([lambda env=env: env]) if n == 1 else env
            actions = np.random.default_rng(0).uniform(0, 1, (steps, n, 2)).astype(np.float32)
            try:
                vec.seed(0)
                vec.reset()
                t0 = time.perf_counter()
                for a in actions:
                    vec.step(a)
                rates[n] = steps * n / (time.perf_counter() - t0)
            finally:
                vec.close()
        base = rates[min(rates)]
        out["transitions_per_s"][backend] = {str(n): r for n, r in rates.items()}
        out["speedup"][backend] = {str(n): r / base for n, r in rates.items()}
    return out


def sweep_bench(decisions: int = 200, seeds: int = 5) -> dict:
    """A ``seeds``-seed sweep of ``TINY`` at ``decisions`` decisions against ``seeds``
    sequential ``train`` runs of it in this process (Ray's start timed apart)."""
    from . import distributed
    from .learning import TrainConfig, train
    from .sweep import Sweep, run_sweep

    if not distributed.available():
        return {"skipped": distributed.MISSING}
    config = TrainConfig(**TINY, total_steps=decisions, eval_every=decisions,
                         checkpoint_every=decisions)
    with tempfile.TemporaryDirectory() as tmp:
        _, t_seq = _timed(lambda: [train(config.replace(seed=s), Path(tmp) / f"seq{s}",
                                         progress=False) for s in range(seeds)])
        _, t_start = _timed(lambda: distributed.connect(cpus=os.cpu_count()))
        sweep = Sweep(config=config.to_dict(), recipe="tiny", seeds=tuple(range(seeds)),
                      test_episodes=0)
        summary, t_sweep = _timed(lambda: run_sweep(sweep, Path(tmp) / "sweep", progress=False))
    return {"decisions": decisions, "seeds": seeds, "cpus": os.cpu_count(),
            "sequential_s": t_seq, "sweep_s": t_sweep, "ray_start_s": t_start,
            "sweep_over_sequential": t_sweep / t_seq,
            "sweep_with_start_over_sequential": (t_sweep + t_start) / t_seq,
            "trials_complete": not summary["missing"]}


def format_scale(result: dict) -> list[str]:
    """The report lines of the three sections present in ``result``."""
    lines = []
    if "evaluation" in result:
        e = result["evaluation"]
        lines += [f"evaluation ({e['episodes']} windy episodes, image heuristic, analytic)",
                  f"  serial                   {e['serial_s']:8.1f} s",
                  f"  {e['workers']} local processes      {e['processes_s']:8.1f} s "
                  f"(x{e['processes_over_serial']:.2f}; records identical: "
                  f"{e['processes_records_identical']})"]
        if "ray_warm_s" in e:
            lines += [f"  {e['workers']} Ray tasks, cold      {e['ray_cold_s']:8.1f} s "
                      f"(x{e['ray_cold_over_serial']:.2f}; Ray start {e['ray_start_s']:.1f} s "
                      f"apart)",
                      f"  {e['workers']} Ray tasks, warm      {e['ray_warm_s']:8.1f} s "
                      f"(x{e['ray_warm_over_serial']:.2f}; records identical: "
                      f"{e['ray_records_identical']})"]
    if "collection" in result:
        c = result["collection"]
        lines.append("training-env collection (base recipe's env, random brakes)")
        for backend, rates in c["transitions_per_s"].items():
            for n, rate in rates.items():
                lines.append(f"  {backend:8s} n_envs {n}        {rate:8.0f} transitions/s "
                             f"(x{c['speedup'][backend][n]:.2f})")
    if "sweep" in result:
        s = result["sweep"]
        if "skipped" in s:
            lines.append(f"sweep: skipped ({s['skipped']})")
        else:
            lines += [f"sweep ({s['seeds']} seeds of a {s['decisions']}-decision config, "
                      f"{s['cpus']} CPUs)",
                      f"  sequential runs          {s['sequential_s']:8.1f} s",
                      f"  Ray Tune sweep           {s['sweep_s']:8.1f} s "
                      f"(x{s['sweep_over_sequential']:.2f}; with the {s['ray_start_s']:.1f} s "
                      f"of Ray's start, if this run paid it, "
                      f"x{s['sweep_with_start_over_sequential']:.2f})"]
    return lines
