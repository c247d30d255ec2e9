"""The one place that installs MuJoCo callbacks.

MuJoCo's callbacks are process-global: one ``mjcb_passive`` fires for every model stepped in
the process (docs/platform.md).  This module installs a single dispatcher that looks up a handler by
the address of the ``MjData`` it is handed; data nobody registered pass through untouched, so
several models in one process do not affect each other.

When every registered handler is compiled (``physics.native``), the C dispatcher is installed
instead and MuJoCo calls it with no Python in the loop; a Python handler beside them, or a
callback someone else installed, brings back the Python dispatcher (which calls a compiled
handler through ctypes).

The dispatcher is installed only while one of our models steps (``installed()``, re-entrant,
restoring whatever callback was there before, even on exceptions, as dm_control's
``callback_context`` does).  Compiling a model while a Python callback is installed fails in
MuJoCo (google-deepmind/mujoco#1376, still in 4.0.1); ``suspended()`` removes the callback for
the duration of a compile, and ``compile_spec`` / ``model_from_xml`` use it.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable

import mujoco

__all__ = ["register", "unregister", "installed", "suspended", "compile_spec", "model_from_xml",
           "set_native_dispatcher"]

Handler = Callable[[mujoco.MjModel, mujoco.MjData], None]

_handlers: dict[int, Handler] = {}
_lock = threading.RLock()
_depth = 0
_previous = None
#: a C function MuJoCo can call itself (``physics.native``: it dispatches by ``mjData`` in C),
#: installed instead of ``_dispatch`` while every registered handler is native
_native_dispatcher = None
_python_handlers = 0


def _dispatch(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    handler = _handlers.get(d._address)
    if handler is not None:
        handler(m, d)
    elif _previous is not None:
        _previous(m, d)


def register(data: mujoco.MjData, handler: Handler) -> None:
    """Route passive callbacks of ``data`` to ``handler(model, data)`` (a handler with
    ``native = True`` is also in the C dispatcher's table: ``physics.native``)."""
    global _python_handlers
    with _lock:
        unregister(data)
        _handlers[data._address] = handler
        _python_handlers += not getattr(handler, "native", False)


def unregister(data: mujoco.MjData) -> None:
    """Stop routing callbacks of ``data`` (no error if it was not registered)."""
    global _python_handlers
    with _lock:
        handler = _handlers.pop(data._address, None)
        if handler is not None and not getattr(handler, "native", False):
            _python_handlers -= 1


def set_native_dispatcher(function) -> None:
    """The C dispatcher to install when no Python handler is registered (``physics.native``)."""
    global _native_dispatcher
    _native_dispatcher = function


@contextlib.contextmanager
def installed():
    """Install the dispatcher as ``mjcb_passive`` for the duration of the block (re-entrant)."""
    global _depth, _previous
    with _lock:
        if _depth == 0:
            current = mujoco.get_mjcb_passive()
            _previous = None if current is _dispatch or current is _native_dispatcher else current
            native = (_native_dispatcher is not None and _previous is None
                      and _python_handlers == 0)
            mujoco.set_mjcb_passive(_native_dispatcher if native else _dispatch)
        _depth += 1
        try:
            yield
        finally:
            _depth -= 1
            if _depth == 0:
                mujoco.set_mjcb_passive(_previous)
                _previous = None


@contextlib.contextmanager
def suspended():
    """Remove any passive/control callback for the block and restore it afterwards.

    Works around mujoco#1376: compiling while a Python callback is installed raises
    "engine error: Python exception raised".
    """
    with _lock:
        passive = mujoco.get_mjcb_passive()
        control = mujoco.get_mjcb_control()
        mujoco.set_mjcb_passive(None)
        mujoco.set_mjcb_control(None)
        try:
            yield
        finally:
            mujoco.set_mjcb_passive(passive)
            mujoco.set_mjcb_control(control)


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """``spec.compile()`` with callbacks suspended."""
    with suspended():
        return spec.compile()


def model_from_xml(xml: str) -> mujoco.MjModel:
    """``MjModel.from_xml_string`` with callbacks suspended."""
    with suspended():
        return mujoco.MjModel.from_xml_string(xml)
