"""The dm_control-style tasks, where users find them: ``alhat_mj.suite.load(domain, task, ...)``.

The implementation lives in ``alhat_mj.task.suite`` (the task layer); this module is its public
name, as ``dm_control.suite`` is dm_control's.
"""

from .task.suite import ALL_TASKS, DOMAINS, load, parafoil

__all__ = ["load", "ALL_TASKS", "DOMAINS", "parafoil"]
