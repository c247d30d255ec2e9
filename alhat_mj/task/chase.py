"""The chase view of the landing task (``env.render()``): canopy and payload over the hazard
field, seen from behind, rendered at video resolution by its own ``mujoco.Renderer``."""

from __future__ import annotations

import math

import mujoco
import numpy as np

__all__ = ["ChaseCamera"]


class ChaseCamera:
    """A chase view of canopy and payload over the hazard field, rendered at video resolution
    by its own ``mujoco.Renderer`` (not upscaled agent frames).

    The free camera looks at the canopy from ``distance`` [m] behind it along its heading,
    ``elevation`` [deg] below the horizon."""

    def __init__(self, model: mujoco.MjModel, height: int = 480, width: int = 640,
                 distance: float = 6.0, elevation: float = -20.0):
        if height < 16 or width < 16:
            raise ValueError(f"render size must be at least 16 x 16, got {height} x {width}")
        self.model = model
        self.renderer = mujoco.Renderer(model, height=height, width=width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance = distance
        self.camera.elevation = elevation
        self.option = mujoco.MjvOption()          # the default groups: the hazards are drawn

    def render(self, data: mujoco.MjData, position, heading) -> np.ndarray:
        """RGB uint8 (height, width, 3) looking at the point 0.5 m above C."""
        self.camera.lookat[:] = (position[0], position[1], position[2] + 0.5)
        self.camera.azimuth = math.degrees(math.atan2(heading[1], heading[0]))
        self.renderer.update_scene(data, camera=self.camera, scene_option=self.option)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()
