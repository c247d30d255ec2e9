"""The trim (steady straight glide) state and the MJCF keyframe that stores it.

``find_trim`` flies the MuJoCo model with zero brakes from the current keyframe until it has
settled, and returns the state with C put back at (0, 0, ``TRIM_ALTITUDE``) heading along world
+x.  ``alhat trim --write`` stores it as the ``trim`` keyframe of ``models/parafoil/parafoil.xml``;
a test checks that the stored keyframe still is the trim of the default parameters.
"""

from __future__ import annotations

import math
import re

import mujoco
import numpy as np

from . import names
from .flight import FlightModel
from .model import FlightConfig
from .params import ParafoilParams

__all__ = ["TRIM_ALTITUDE", "find_trim", "write_keyframe"]

#: altitude of C in the trim keyframe [m] (above the scene's ground plane at z = 0)
TRIM_ALTITUDE = 500.0


def find_trim(params: ParafoilParams | None = None, settle_time: float = 120.0):
    """Settle the glide with zero brakes; return (qpos, qvel, act) of the trim state."""
    sim = FlightModel(params, FlightConfig(scene=False))
    sim.set_brakes(0.0, 0.0)
    sim.step(int(round(settle_time / sim.config.timestep)))
    qpos = sim.data.qpos.copy()
    qvel = sim.data.qvel.copy()
    act = sim.data.act.copy()
    sim.close()
    # undo any residual heading so the keyframe flies along +x: rotate about world z
    yaw = math.atan2(qvel[1], qvel[0])
    c, s = math.cos(-yaw / 2), math.sin(-yaw / 2)
    qz = np.array([c, 0.0, 0.0, s])
    rotated = np.zeros(4)
    mujoco.mju_mulQuat(rotated, qz, qpos[3:7])
    qpos[3:7] = rotated / np.linalg.norm(rotated)
    rot = np.array(
        [[math.cos(-yaw), -math.sin(-yaw), 0], [math.sin(-yaw), math.cos(-yaw), 0], [0, 0, 1]]
    )
    qvel[0:3] = rot @ qvel[0:3]
    qpos[0:3] = (0.0, 0.0, TRIM_ALTITUDE)
    return qpos, qvel, act


def _fmt(values) -> str:
    return " ".join(f"{v:.9g}" if abs(v) > 1e-12 else "0" for v in values)


def write_keyframe(path=names.PARAFOIL_XML, params: ParafoilParams | None = None) -> str:
    """Rewrite the ``trim`` keyframe in the MJCF at ``path``; return the new ``<key>`` line."""
    qpos, qvel, act = find_trim(params)
    line = (
        f'<key name="{names.TRIM_KEY}" qpos="{_fmt(qpos)}" qvel="{_fmt(qvel)}" act="{_fmt(act)}"/>'
    )
    text = path.read_text()
    new, count = re.subn(rf'<key name="{names.TRIM_KEY}"[^>]*/>', line, text)
    if count != 1:
        raise RuntimeError(f"expected one trim keyframe in {path}, found {count}")
    path.write_text(new)
    return line
