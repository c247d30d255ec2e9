"""alhat_mj's tasks in the dm_control suite pattern (public as ``alhat_mj.suite``).

    from alhat_mj import suite
    env = suite.load("parafoil", "alhat", task_kwargs={"random": 0, "n_hazards": 50})
    timestep = env.reset()

``dm_control.suite.load`` cannot see domains outside dm_control, so this package has its own
``load`` with the same signature; every domain module has a ``SUITE`` of tagged tasks.
"""

from __future__ import annotations

from . import parafoil

__all__ = ["load", "ALL_TASKS", "DOMAINS"]

DOMAINS = {"parafoil": parafoil}
ALL_TASKS = tuple((name, task) for name, module in DOMAINS.items() for task in module.SUITE)


def load(domain_name: str, task_name: str, task_kwargs: dict | None = None,
         environment_kwargs: dict | None = None, visualize_reward: bool = False):
    """A ``dm_control.rl.control.Environment`` for ``domain_name`` / ``task_name``.

    ``task_kwargs`` holds ``random`` (seed or RandomState), ``params`` (a ``ParafoilParams``)
    and any ``TaskConfig`` field; ``environment_kwargs`` goes to ``control.Environment``.
    """
    if domain_name not in DOMAINS:
        raise ValueError(f"unknown domain_name {domain_name!r}; known: {sorted(DOMAINS)}")
    suite = DOMAINS[domain_name].SUITE
    if task_name not in suite:
        raise ValueError(f"unknown task_name {task_name!r} for domain {domain_name!r}; "
                         f"known: {sorted(suite)}")
    if visualize_reward:
        raise ValueError("visualize_reward is not supported by the parafoil domain")
    kwargs = dict(task_kwargs or {})
    return suite[task_name](environment_kwargs=environment_kwargs, **kwargs)
