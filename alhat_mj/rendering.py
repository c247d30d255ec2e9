"""Plots of flights (matplotlib, headless).  Videos come with the task and policy issues."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_glide_tracks"]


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
