"""Ray: the same evaluation and sweep commands on this machine and on a cluster (issue 17).

Ray is the optional extra ``[distributed]`` (``pip install 'alhat_mj[distributed]'``).
``connect(address, cpus)`` joins the cluster at ``address`` (``host:port``, ``"auto"``, or the
``RAY_ADDRESS`` environment variable when ``address`` is None) or, with neither, starts a local
Ray instance with ``cpus`` CPUs; it is called once per process and later calls reuse the
connection.  An address that cannot be reached is a ``ValueError`` within seconds (Ray itself
retries for minutes), naming the address.

``evaluate_ray`` splits an evaluation's seeds into chunks (``parallel.chunks``), one Ray task
each (1 CPU); every episode depends only on its seed, so the records are those of the serial
run, put back in seed order.  A task whose worker process dies (killed, out of memory, node
lost) is run again by Ray up to ``retries`` times; if it still fails, the evaluation fails with
an error saying how many episodes were not run: never a table with episodes missing.

Workers need the package installed, at the same version as the driver (checked: a mismatch is
an error naming both); on a cluster install the wheel on every node.  Each worker task sets
``MUJOCO_GL`` (EGL unless the driver's environment says otherwise) and one torch thread.
"""

from __future__ import annotations

import os
import socket

from .checks import integer_parameter
from .evaluation import EvaluationResult

__all__ = ["available", "connect", "evaluate_ray", "address_from_env", "MISSING",
           "NOT_INSTALLED"]

#: what is missing, for errors and notices of the commands that would use Ray
MISSING = "Ray is not installed (pip install 'alhat_mj[distributed]')"
#: the one-line notice of an evaluation that falls back to local processes
NOT_INSTALLED = f"{MISSING}: running on local processes"


def available() -> bool:
    """Whether Ray can be imported."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def address_from_env(address: str | None) -> str | None:
    """``address``, else ``RAY_ADDRESS``, else None (a local instance)."""
    return address or os.environ.get("RAY_ADDRESS") or None


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """A ValueError naming ``address`` unless a TCP connection to it opens within ``timeout``
    seconds (``"auto"`` and ``ray://`` client addresses are left to Ray)."""
    if address == "auto":
        return
    host_port = address.split("://", 1)[-1]
    host, sep, port = host_port.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"--address must be HOST:PORT (or auto), got {address!r}")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as exc:
        raise ValueError(f"cannot reach the Ray cluster at --address {address!r} ({exc}); "
                         f"start it with `ray start --head` or check the address") from None


def connect(address: str | None = None, cpus: int | None = None) -> dict:
    """Join the Ray cluster at ``address`` (or ``RAY_ADDRESS``) or start a local instance with
    ``cpus`` CPUs; reuses an existing connection.  Returns Ray's cluster resources."""
    import ray
    if not ray.is_initialized():
        address = address_from_env(address)
        env = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "OMP_NUM_THREADS": "1"}
        if address is None:
            ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False,
                     configure_logging=False, runtime_env={"env_vars": env})
        else:
            _check_reachable(address)
            ray.init(address=address, log_to_driver=False, configure_logging=False,
                     runtime_env={"env_vars": env})
    return ray.cluster_resources()


def _chunk_task(name, start: int, count: int, env_kwargs: dict, version: str):
    """The Ray task body: the episodes ``start`` .. ``start+count-1`` of the policy ``name``."""
    from . import __version__
    if version != __version__:
        raise RuntimeError(f"the Ray worker has alhat_mj {__version__}, the driver {version}: "
                           f"install the same version on every node")
    from .parallel import _run_chunk
    return _run_chunk(name, start, count, env_kwargs)


def evaluate_ray(name, episodes: int, seed: int, env_kwargs: dict | None = None,
                 workers: int = 2, address: str | None = None, progress: bool = True,
                 retries: int = 2) -> EvaluationResult:
    """``evaluate(policy_named(name), episodes, seed, env_kwargs)`` as Ray tasks on the cluster
    at ``address`` (or a local instance of ``workers`` CPUs); the same result as the serial run.
    A task whose worker dies is retried ``retries`` times, then the evaluation fails."""
    import ray
    from ray.exceptions import RayError

    from . import __version__
    from .parallel import chunks, gathered, progress_bar
    workers = integer_parameter("workers", workers, 1)
    connect(address, cpus=workers)
    env_kwargs = dict(env_kwargs or {})
    task = ray.remote(_chunk_task).options(num_cpus=1, max_retries=retries,
                                           name="alhat_evaluate_chunk")
    pending = {task.remote(name, start, count, env_kwargs, __version__): count
               for start, count in chunks(episodes, seed, workers)}
    bar = progress_bar(name, episodes, f"Ray, {workers} workers") if progress else None
    records, policy, task_params, done = [], None, None, 0
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            count = pending.pop(ready[0])
            try:
                policy, task_params, rows = ray.get(ready[0])
            except RayError as exc:
                for ref in pending:
                    ray.cancel(ref, force=True)
                lost = episodes - done
                raise RuntimeError(f"evaluate: a Ray task failed after {retries} retries; "
                                   f"{lost} of {episodes} episodes were not run (no partial "
                                   f"result is reported): {type(exc).__name__}: "
                                   f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
            records.extend(rows)
            done += count
            if bar is not None:
                bar.update(count)
    finally:
        if bar is not None:
            bar.close()
    return gathered(records, policy, seed, episodes, task_params)
