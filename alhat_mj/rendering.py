"""Rendering for people: the chase view of the landing task and plots of flights.

Videos (mediapy) and trajectory plots of episodes come with the policy issue.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

__all__ = ["ChaseCamera", "plot_glide_tracks"]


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
        self.option = mujoco.MjvOption()
        for g in range(len(self.option.geomgroup)):
            self.option.geomgroup[g] = 1 if g <= 5 else 0    # 5: hazards culled by the agent camera

    def render(self, data: mujoco.MjData, position, heading) -> np.ndarray:
        """RGB uint8 (height, width, 3) looking at the point 0.5 m above C."""
        self.camera.lookat[:] = (position[0], position[1], position[2] + 0.5)
        self.camera.azimuth = math.degrees(math.atan2(heading[1], heading[0]))
        self.renderer.update_scene(data, camera=self.camera, scene_option=self.option)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


def plot_glide_tracks(tracks: dict, schedule, out: Path) -> Path:
    """Ground track (world x, y [m]), altitude and brakes against time for each engine.

    ``tracks`` maps an engine name to the dict returned by ``glide.fly``.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    styles = {"mujoco": dict(lw=2.5, color="tab:blue"), "reference": dict(lw=1.2, ls="--", color="tab:orange")}
    for name, tr in tracks.items():
        pos = tr["position"]
        st = styles.get(name, {})
        axes[0].plot(pos[:, 0], pos[:, 1], label=name, **st)
        axes[1].plot(tr["t"], pos[:, 2], label=name, **st)
    ref = next(iter(tracks.values()))
    axes[0].plot(*ref["position"][0, :2], "go", label="start")
    axes[0].set(xlabel="x [m] (world)", ylabel="y [m] (world)", title="ground track of C")
    axes[0].set_aspect("equal", adjustable="datalim")
    axes[0].grid(True, alpha=0.4)
    axes[0].legend()
    axes[1].set(xlabel="t [s]", ylabel="altitude of C [m]", title="altitude")
    axes[1].grid(True, alpha=0.4)
    axes[2].plot(ref["t"], ref["brakes"][:, 0], label="left (actual)")
    axes[2].plot(ref["t"], ref["brakes"][:, 1], label="right (actual)")
    axes[2].set(xlabel="t [s]", ylabel="deflection [-]", title="brakes", ylim=(-0.05, 1.05))
    axes[2].grid(True, alpha=0.4)
    axes[2].legend()
    fig.suptitle("Snowflake parafoil, open-loop brake schedule: MuJoCo model vs reference (paper eq. 4)")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out
