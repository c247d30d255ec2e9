"""The one place that installs MuJoCo callbacks.

MuJoCo's callbacks are process-global: one ``mjcb_passive`` fires for every model stepped in
the process (docs/platform.md).  This module installs a single dispatcher that looks up a handler by
the address of the ``MjData`` it is handed; data nobody registered pass through untouched, so
several models in one process do not affect each other.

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

__all__ = ["register", "unregister", "installed", "suspended", "compile_spec", "model_from_xml"]

Handler = Callable[[mujoco.MjModel, mujoco.MjData], None]

_handlers: dict[int, Handler] = {}
_lock = threading.RLock()
_depth = 0
_previous = None


def _dispatch(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    handler = _handlers.get(d._address)
    if handler is not None:
        handler(m, d)
    elif _previous is not None:
        _previous(m, d)


def register(data: mujoco.MjData, handler: Handler) -> None:
    """Route passive callbacks of ``data`` to ``handler(model, data)``."""
    _handlers[data._address] = handler


def unregister(data: mujoco.MjData) -> None:
    """Stop routing callbacks of ``data`` (no error if it was not registered)."""
    _handlers.pop(data._address, None)


@contextlib.contextmanager
def installed():
    """Install the dispatcher as ``mjcb_passive`` for the duration of the block (re-entrant)."""
    global _depth, _previous
    with _lock:
        if _depth == 0:
            current = mujoco.get_mjcb_passive()
            _previous = None if current is _dispatch else current
            mujoco.set_mjcb_passive(_dispatch)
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
