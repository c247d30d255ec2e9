"""Benchmark figures, reported as ratios measured in one run (``alhat bench``).

Timings on shared machines are noisy: each figure is the median of ``repeats`` interleaved
measurements, and what is meant to be compared is the ratio of two figures from the same run,
never an absolute number against a threshold.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import platform
import statistics
import time

import mujoco

from .physics import FlightConfig, FlightModel, ReferenceModel

__all__ = ["physics_bench", "task_bench", "training_bench", "run", "SECTIONS"]


def _time_per_call(fn, n: int) -> float:
    t0 = time.perf_counter()
    fn(n)
    return (time.perf_counter() - t0) / n


def _implementations() -> tuple[str, ...]:
    """The passive-callback implementations that can run here (native first)."""
    from .physics.native import available
    return ("native", "python") if available()[0] else ("python",)


@contextlib.contextmanager
def _callback(choice: str):
    """Every flight model built inside the block uses the ``choice`` implementation."""
    old = os.environ.get("ALHAT_CALLBACK")
    os.environ["ALHAT_CALLBACK"] = choice
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("ALHAT_CALLBACK", None)
        else:
            os.environ["ALHAT_CALLBACK"] = old


def physics_bench(steps: int = 2000, repeats: int = 5, config: FlightConfig | None = None) -> dict:
    """µs per physics step of the full model with each callback implementation (native and
    Python, in the same run) and of a bare ``mj_step`` of the same MJCF; the top-level figures
    are those of the implementation ``FlightConfig`` chooses by default (native where it
    builds)."""
    config = config if config is not None else FlightConfig(scene=False)
    out = {}
    for impl in _implementations():
        out[impl] = _physics_one(steps, repeats, dataclasses.replace(config, callback=impl))
    default = out[_implementations()[0]]
    result = dict(default, implementations=out)
    if "python" in out and "native" in out:
        result["python_over_native"] = out["python"]["full_step_us"] / out["native"]["full_step_us"]
    return result


def _physics_one(steps: int, repeats: int, config: FlightConfig) -> dict:
    sim = FlightModel(config=config)
    bare_model = sim.model            # the same compiled MJCF, stepped with no callback
    bare_data = mujoco.MjData(bare_model)
    mujoco.mj_resetDataKeyframe(bare_model, bare_data, 0)
    rng_brakes = [(0.0, 0.0), (0.3, 0.0), (0.0, 0.6), (0.5, 0.5)]

    def full(n):
        for k in range(n // 100):
            sim.set_brakes(*rng_brakes[k % 4])
            sim.step(100)

    def bare(n):
        for _ in range(n):
            mujoco.mj_step(bare_model, bare_data)

    ref = ReferenceModel(sim.params, config)
    ref.set_state_from_mujoco(sim.data.qpos, sim.data.qvel, sim.data.act)

    def reference(n):
        ref.step(n)

    full(200)
    bare(200)
    t_full, t_bare, t_ref = [], [], []
    for _ in range(repeats):
        sim.reset()
        t_full.append(_time_per_call(full, steps))
        t_bare.append(_time_per_call(bare, steps))
        t_ref.append(_time_per_call(reference, max(20, steps // 20)))
    full_us = statistics.median(t_full) * 1e6
    bare_us = statistics.median(t_bare) * 1e6
    ref_us = statistics.median(t_ref) * 1e6
    sim.close()
    return {
        "callback": config.callback,
        "integrator": config.integrator,
        "timestep_s": config.timestep,
        "full_step_us": full_us,
        "bare_step_us": bare_us,
        "full_over_bare": full_us / bare_us,
        "physics_seconds_per_wall_second": config.timestep / (full_us * 1e-6),
        "reference_step_us": ref_us,
        "reference_over_full": ref_us / full_us,
    }


def task_bench(steps: int = 600, repeats: int = 3) -> dict:
    """``_task_one`` for each callback implementation (native and Python, in the same run);
    the top-level figures are the default implementation's, with the limit of this machine:
    ``n_substeps`` bare ``mj_step`` plus one frame per env step."""
    out = {}
    for impl in _implementations():
        with _callback(impl):
            out[impl] = _task_one(steps, repeats)
    result = dict(out[_implementations()[0]], implementations=out)
    bare_us = physics_bench(steps=500, repeats=3)["bare_step_us"]
    from .task import TaskConfig
    n_sub = TaskConfig().n_substeps
    for backend, frame_ms in (("camera", result["render_ms_per_frame"]),
                              ("analytic", result["analytic_frame_ms"])):
        limit = 1.0 / (n_sub * bare_us * 1e-6 + frame_ms * 1e-3)
        result[f"limit_steps_per_s_{backend}"] = limit
        result[f"{backend}_of_limit"] = result[f"env_steps_per_s_{backend}"] / limit
    return result


def _task_one(steps: int, repeats: int) -> dict:
    """Env steps per second with each observation backend (default task settings, random
    brakes, resets included) and where a camera-backend step spends its time."""
    import numpy as np

    from . import suite

    envs = {b: suite.load("parafoil", "alhat", task_kwargs=dict(random=0, observation_backend=b))
            for b in ("camera", "analytic")}
    rng = np.random.default_rng(0)
    actions = rng.uniform(0, 1, size=(steps, 2))

    def run_env(env, n):
        env.reset()
        for k in range(n):
            if env.step(actions[k % steps]).last():
                env.reset()

    for env in envs.values():
        run_env(env, 50)
    per_step = {b: [] for b in envs}
    for _ in range(repeats):
        for b, env in envs.items():
            per_step[b].append(_time_per_call(lambda n, e=env: run_env(e, n), steps))
    s_phys, s_frame, s_reward, t_frame, t_analytic = _step_parts(envs, actions,
                                                                 max(50, steps // 4), repeats)
    cfg = envs["camera"].task.config
    cam = statistics.median(per_step["camera"])
    ana = statistics.median(per_step["analytic"])
    return {
        "image_size": list(cfg.image_size),
        "n_hazards": cfg.n_hazards,
        "env_steps_per_s_camera": 1.0 / cam,
        "env_steps_per_s_analytic": 1.0 / ana,
        "camera_over_analytic_step_cost": cam / ana,
        "render_ms_per_frame": t_frame * 1e3,
        "analytic_frame_ms": t_analytic * 1e3,
        "share_physics": s_phys,
        "share_render": s_frame,
        "share_reward": s_reward,
        "share_other": max(0.0, 1.0 - (s_phys + s_frame + s_reward)),
    }


def _step_parts(envs: dict, actions, n: int, repeats: int) -> tuple[float, ...]:
    """Where a camera-backend env step's time goes, measured inside real episodes (timers
    around the physics and the frame of each step, so the frame is rendered for the changing
    scene it really sees): the shares of physics (the control step's substeps), frame and
    reward (eqs. 18-21, timed alone) in the step, then the seconds of one camera frame and of
    one analytic frame (each written into the frame stack with its eq. 18 sum:
    ``frame_measure``)."""
    from .task.reward import logistic

    def timed_run(env, k):
        spent = {"physics": 0.0, "frame": 0.0}
        physics, task = env.physics, env.task
        # each backend's camera writes its frame into the stack with eq. 18's sum
        # (frame_measure: the render and its read, or the analytic frame)
        camera = (task._agent_camera(physics) if task.config.observation_backend == "camera"
                  else task._analytic)
        step, frame = physics.step, camera.frame_measure

        def timed(fn, key):
            def call(*args):
                t0 = time.perf_counter()
                out = fn(*args)
                spent[key] += time.perf_counter() - t0
                return out
            return call

        physics.step, camera.frame_measure = timed(step, "physics"), timed(frame, "frame")
        try:
            env.reset()
            t0 = time.perf_counter()
            for i in range(k):
                if env.step(actions[i % len(actions)]).last():
                    env.reset()
            total = time.perf_counter() - t0
        finally:
            del physics.step, camera.frame_measure
        return spent["physics"] / k, spent["frame"] / k, total / k

    cam = [timed_run(envs["camera"], n) for _ in range(repeats)]
    ana = [timed_run(envs["analytic"], n) for _ in range(repeats)]
    task = envs["camera"].task
    cfg, frame = task.config, task.stack.latest

    def reward_only(k):
        for _ in range(k):
            logistic(task.measure(frame), cfg.epsilon, cfg.logistic_scale, cfg.logistic_slope)

    t_reward = statistics.median(_time_per_call(reward_only, n) for _ in range(repeats))
    best = min(cam, key=lambda c: c[2])          # the least disturbed of the timed runs
    return best[0] / best[2], best[1] / best[2], t_reward / best[2], best[1], \
        statistics.median(a[1] for a in ana)


def training_bench(decisions: int = 400, gradient_steps: int = 60,
                   config_path: str | None = None) -> dict:
    """A recipe's gradient steps per second and env steps per second while training
    (decisions after the warm-up, each with its share of gradient steps), one process.
    ``config_path``: a TOML recipe; None: the base recipe (the ``TrainConfig`` defaults)."""
    from pathlib import Path

    from .learning import TrainConfig, build_model, make_train_env
    from .learning.demonstrations import add_demonstrations
    from .learning.replay import BehaviourCloning
    cfg = TrainConfig.from_file(config_path) if config_path else TrainConfig()
    name = Path(config_path).name if config_path else "default.toml"
    warm = max(cfg.batch_size + cfg.n_steps + 10, 300)
    cfg = cfg.replace(learning_starts=warm, buffer_size=max(5_000, warm + decisions + 10))
    env = make_train_env(cfg)
    model = build_model(cfg, env)
    demo_rate = None
    if cfg.demo_policy:                                  # the recipe's batches mix demonstrations
        t0 = time.perf_counter()
        demos = add_demonstrations(cfg.replace(demo_episodes=2), model, progress=False)
        episodes = demos["episodes"]
        demo_rate = episodes / (time.perf_counter() - t0)
    if cfg.bc_weight > 0:
        BehaviourCloning(model, cfg.bc_weight)
    model.learn(warm)  # fill the buffer, no updates
    t_grad = _time_per_call(
        lambda n: model.train(gradient_steps=n, batch_size=cfg.batch_size), gradient_steps
    )
    t0 = time.perf_counter()
    model.learn(decisions, reset_num_timesteps=False)
    t_dec = (time.perf_counter() - t0) / decisions
    return {
        "config": name,
        "gradient_steps_per_s": 1.0 / t_grad,
        "decisions_per_s_training": 1.0 / t_dec,
        "env_steps_per_s_training": cfg.action_repeat / t_dec,
        "torch_threads": cfg.torch_threads,
        "demo_episodes_per_s": demo_rate,
    }


#: the sections of ``alhat bench``, in the order they run
SECTIONS = ("physics", "task", "training", "evaluation", "collection", "sweep")


def run(quick: bool = False, sections=SECTIONS) -> dict:
    """All benchmark sections (the last three: ``bench_scale``)."""
    from .bench_scale import collection_bench, evaluation_bench, sweep_bench
    steps, repeats = (500, 3) if quick else (3000, 7)
    out = {
        "machine": {
            "python": platform.python_version(),
            "mujoco": mujoco.__version__,
            "processor": platform.machine(),
        }
    }
    if "physics" in sections:
        out["physics"] = physics_bench(steps=steps, repeats=repeats)
    if "task" in sections:
        out["task"] = task_bench(steps=200 if quick else 800, repeats=repeats if quick else 5)
    if "evaluation" in sections:
        out["evaluation"] = evaluation_bench(episodes=12 if quick else 48)
    if "collection" in sections:
        out["collection"] = collection_bench(steps=100 if quick else 400)
    if "sweep" in sections:
        out["sweep"] = sweep_bench(decisions=100 if quick else 300)
    if "training" in sections:
        out["training"] = training_bench(
            decisions=100 if quick else 400, gradient_steps=20 if quick else 60
        )
    return out


def format_text(result: dict) -> str:
    """The figures of ``run`` as the plain-text report of ``alhat bench``."""
    lines = []
    if "physics" in result:
        p = result["physics"]
        lines.append(f"physics ({p['integrator']}, dt = {p['timestep_s'] * 1e3:.1f} ms)")
        for impl, q in p.get("implementations", {p.get("callback", "?"): p}).items():
            lines += [f"  full model step, {impl:6s}  {q['full_step_us']:8.1f} us "
                      f"(x{q['full_over_bare']:.2f} the bare step)"]
        lines += [f"  bare mj_step, same MJCF  {p['bare_step_us']:8.1f} us",
                  f"  physics s per wall s     {p['physics_seconds_per_wall_second']:8.1f}",
                  f"  reference engine step    {p['reference_step_us']:8.1f} us "
                  f"({p['reference_over_full']:.1f}x the MuJoCo model)"]
    if "task" in result:
        t = result["task"]
        lines += [f"landing task ({t['image_size'][0]}x{t['image_size'][1]} frames, "
                  f"{t['n_hazards']} hazards)"]
        for impl, q in t.get("implementations", {}).items():
            lines.append(f"  env steps/s, {impl:6s}     camera {q['env_steps_per_s_camera']:6.0f}, "
                         f"analytic {q['env_steps_per_s_analytic']:6.0f}")
        lines += [f"  env steps/s, camera      {t['env_steps_per_s_camera']:8.0f}"
                  + (f" ({t['camera_of_limit']:.0%} of the limit "
                     f"{t['limit_steps_per_s_camera']:.0f})" if "camera_of_limit" in t else ""),
                  f"  env steps/s, analytic    {t['env_steps_per_s_analytic']:8.0f}"
                  + (f" ({t['analytic_of_limit']:.0%} of the limit "
                     f"{t['limit_steps_per_s_analytic']:.0f})" if "analytic_of_limit" in t
                     else ""),
                  f"  camera / analytic cost   {t['camera_over_analytic_step_cost']:8.2f}",
                  f"  render ms per frame      {t['render_ms_per_frame']:8.2f} "
                  f"(analytic frame {t['analytic_frame_ms']:.2f} ms)",
                  f"  camera step shares       physics {t['share_physics']:.0%}, "
                  f"render {t['share_render']:.0%}, reward {t['share_reward']:.0%}, "
                  f"other {t['share_other']:.0%}"]
    if "training" in result:
        r = result["training"]
        lines += [f"training ({r['config']}, {r['torch_threads']} torch thread(s))",
                  f"  gradient steps/s         {r['gradient_steps_per_s']:8.1f}",
                  f"  env steps/s in training  {r['env_steps_per_s_training']:8.1f} "
                  f"({r['decisions_per_s_training']:.1f} decisions/s)"]
        if r.get("demo_episodes_per_s"):
            lines.append(f"  demonstration episodes/s {r['demo_episodes_per_s']:8.2f}")
    from .bench_scale import format_scale
    lines += format_scale(result)
    return "\n".join(lines)
