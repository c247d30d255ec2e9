"""alhat-mj: MuJoCo parafoil simulator and RL pipeline for autonomous landing hazard avoidance.

Importing the package registers the Gymnasium environments ``alhat_mj/ParafoilALHAT-v0``
(calm air) and ``alhat_mj/ParafoilALHATBreezy-v0`` / ``alhat_mj/ParafoilALHATWindy-v0``
(Gymnasium 1.x loads no entry-point plugins, so registration happens here).

Offscreen rendering: on Linux without a display, ``MUJOCO_GL`` defaults to ``egl`` (set before
MuJoCo or dm_control is imported; they read it once); an explicit ``MUJOCO_GL`` is kept.
``LP_NUM_THREADS`` (Mesa's software rasteriser, llvmpipe, which EGL uses on a machine without a
GPU) defaults to 0: frames are rasterised in the calling thread.  For the agent's 64 x 64
frames llvmpipe's worker threads cost more than they give (camera env step 1.35-1.41 ms with
them, 0.91-1.02 ms without, on 2 cores; a 640 x 480 chase frame goes 17-18 -> 26-28 ms:
docs/platform.md).  Mesa reads it when the first context is made; an explicit value is kept,
and GPU drivers ignore it.
"""

__version__ = "0.1.0"

import os as _os
import sys as _sys

if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY"):
    _os.environ.setdefault("MUJOCO_GL", "egl")
_os.environ.setdefault("LP_NUM_THREADS", "0")

import gymnasium as _gym  # noqa: E402

from .task.envs import ENV_ID, ENV_IDS  # noqa: E402

for _id, _condition in ENV_IDS.items():
    if _id not in _gym.registry:
        _gym.register(id=_id, entry_point="alhat_mj.task.envs:ParafoilALHATEnv",
                      kwargs={"condition": _condition})

__all__ = ["ENV_ID", "ENV_IDS", "__version__"]
