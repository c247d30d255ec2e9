"""Plots of flights for people: ground tracks over the hazard map and 3-D trajectories of an
episode recording (``alhat_mj.rendering.EpisodeRecording``; paper Figs. 5-7), and the ground
tracks of open-loop glides.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .rendering import EpisodeRecording
from .task.hazards import HazardField

__all__ = ["plot_glide_tracks", "plot_episode", "plot_episodes", "plot_sweep_curves",
           "wind_bins", "plot_wind_bins"]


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
    styles = {
        "mujoco": dict(lw=2.5, color="tab:blue"),
        "reference": dict(lw=1.2, ls="--", color="tab:orange"),
    }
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
    fig.suptitle(
        "Snowflake parafoil, open-loop brake schedule: MuJoCo model vs reference (paper eq. 4)"
    )
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def _clip_polygon(poly: np.ndarray, lo, hi) -> np.ndarray:
    """Sutherland-Hodgman clip of a polygon (M, 2) to the box [lo, hi]^2 (per axis)."""
    pts = [tuple(p) for p in poly]
    for axis in (0, 1):
        for bound, keep in ((lo[axis], lambda v, b: v >= b), (hi[axis], lambda v, b: v <= b)):
            if not pts:
                return np.zeros((0, 2))
            new = []
            for i, cur in enumerate(pts):
                prev = pts[i - 1]
                cin, pin = keep(cur[axis], bound), keep(prev[axis], bound)
                if cin != pin:
                    s = (bound - prev[axis]) / (cur[axis] - prev[axis])
                    new.append((prev[0] + s * (cur[0] - prev[0]), prev[1] + s * (cur[1] - prev[1])))
                if cin:
                    new.append(cur)
            pts = new
    return np.array(pts).reshape(-1, 2)


def _ellipse_polygons(hazards: HazardField, lo, hi, n: int = 72) -> list[np.ndarray]:
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    polys = []
    for (cx, cy), (a, b), th in zip(hazards.centers, hazards.semi_axes, hazards.angles):
        c, s = math.cos(th), math.sin(th)
        x, y = a * np.cos(t), b * np.sin(t)
        poly = np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=1)
        clipped = _clip_polygon(poly, lo, hi)
        if len(clipped) >= 3:
            polys.append(clipped)
    return polys


_HAZARD_FACE = (0.85, 0.25, 0.2, 0.55)
_HAZARD_EDGE = (0.6, 0.1, 0.05, 0.9)


def _touchdown(rec: EpisodeRecording):
    """(x, y) of the payload touchdown, or None."""
    td = rec.touchdown_position
    return None if td is None else (float(td[0]), float(td[1]))


def _draw_map(ax, rec: EpisodeRecording, title: str | None = None, legend: bool = True) -> None:
    """2D ground track of C over the hazard map, world square, 50 m grid."""
    from matplotlib.patches import Ellipse, Rectangle
    from matplotlib.ticker import MultipleLocator

    W = rec.world_half_extent
    world = Rectangle((-W, -W), 2 * W, 2 * W, fill=False, lw=1.5, ec="k", zorder=4)
    ax.add_patch(world)
    for (cx, cy), (a, b), th in zip(rec.hazards.centers, rec.hazards.semi_axes, rec.hazards.angles):
        e = Ellipse(
            (cx, cy),
            2 * a,
            2 * b,
            angle=math.degrees(th),
            fc=_HAZARD_FACE,
            ec=_HAZARD_EDGE,
            lw=0.6,
            zorder=1,
        )
        ax.add_patch(e)
        e.set_clip_path(world)
    xy = rec.confluence[:, :2]
    ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:blue", lw=1.8, zorder=5, label="track of C")
    ax.plot(*xy[0], "^", color="tab:blue", mec="k", ms=8, zorder=6, label="start")
    td = _touchdown(rec)
    if td is not None and rec.outcome == "safe_landing":
        ax.plot(
            *td,
            "o",
            mfc="none",
            mec="limegreen",
            mew=2.5,
            ms=11,
            zorder=7,
            label="touchdown (safe)",
        )
    elif td is not None:
        ax.plot(*td, "x", color="red", mew=3, ms=11, zorder=7, label="touchdown (hazard)")
    else:
        ax.plot(*xy[-1], "s", color="gray", mec="k", ms=7, zorder=7, label=f"end ({rec.outcome})")
    _draw_wind(ax, rec, W)
    m = 0.03 * W
    ax.set_xlim(-W - m, W + m)
    ax.set_ylim(-W - m, W + m)
    ax.set_aspect("equal")
    ax.xaxis.set_major_locator(MultipleLocator(50.0))
    ax.yaxis.set_major_locator(MultipleLocator(50.0))
    ax.tick_params(labelsize=7)
    for label in ax.get_xticklabels():
        label.set_rotation(90)
    ax.grid(True, lw=0.5, alpha=0.5)
    ax.set_axisbelow(True)
    ax.set(xlabel="x [m]", ylabel="y [m]")
    if title:
        ax.set_title(title, fontsize=9)
    if legend:
        ax.legend(
            loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, fontsize=7, frameon=False
        )


def _draw_wind(ax, rec: EpisodeRecording, half_extent: float) -> None:
    """An arrow in the map's upper-left corner the way the episode's mean wind blows (task
    info ``wind_speed`` [m/s] at the reference height, ``wind_direction`` [deg] counter-clockwise
    from world +x, towards; ``physics.wind``), 10 m of arrow per m/s; nothing in calm air."""
    speed, direction = rec.info.get("wind_speed"), rec.info.get("wind_direction")
    if not speed or direction is None:
        return
    a = math.radians(float(direction))
    length = 10.0 * float(speed)
    x0, y0 = -0.78 * half_extent, 0.78 * half_extent
    ax.annotate("", xy=(x0 + length * math.cos(a), y0 + length * math.sin(a)), xytext=(x0, y0),
                arrowprops=dict(arrowstyle="-|>", color="navy", lw=2), zorder=8)
    ax.text(x0, y0 - 0.1 * half_extent, f"wind {float(speed):.1f} m/s", color="navy",
            fontsize=8, ha="center", zorder=8,
            bbox=dict(fc="white", ec="none", alpha=0.7, pad=1))


def _draw_3d(ax, rec: EpisodeRecording) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    W = rec.world_half_extent
    xyz = rec.confluence
    pad = 60.0
    lo = np.maximum(xyz[:, :2].min(axis=0) - pad, -W)
    hi = np.minimum(xyz[:, :2].max(axis=0) + pad, W)
    # a square ground patch around the flight (clipped to the world)
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))
    lo = np.maximum(centre - half, -W)
    hi = np.minimum(centre + half, W)
    polys = _ellipse_polygons(rec.hazards, lo, hi)
    if polys:
        verts = [np.column_stack([p, np.zeros(len(p))]) for p in polys]
        ax.add_collection3d(
            Poly3DCollection(
                verts, facecolors=_HAZARD_FACE, edgecolors=_HAZARD_EDGE, linewidths=0.4, zorder=1
            )
        )
    # (the axes draw in zorder: ground, then its track, then the flight above it)
    ax.plot(
        xyz[:, 0],
        xyz[:, 1],
        np.zeros(len(xyz)),
        color="tab:blue",
        lw=0.9,
        ls="--",
        alpha=0.8,
        zorder=2,
    )
    ax.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], color="tab:blue", lw=1.8, zorder=3)
    ax.scatter(*xyz[0], marker="^", color="tab:blue", edgecolor="k", s=50, zorder=4)
    td = _touchdown(rec)
    if td is not None:
        safe = rec.outcome == "safe_landing"
        ax.scatter(
            [td[0]],
            [td[1]],
            [0.0],
            marker="o" if safe else "x",
            s=90,
            color="limegreen" if safe else "red",
            linewidths=2.5,
            depthshade=False,
            zorder=5,
        )
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(0.0, max(1.0, float(xyz[:, 2].max()) * 1.05))
    ax.set_box_aspect((1.0, float((hi[1] - lo[1]) / max(hi[0] - lo[0], 1e-9)), 0.6))
    ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]")
    ax.tick_params(labelsize=7)
    ax.view_init(elev=28, azim=-60)


def _title(rec: EpisodeRecording) -> str:
    return f"seed {rec.seed}, {rec.policy_name}: {rec.outcome_text()}"


def plot_episode(recording: EpisodeRecording, path) -> Path:
    """Paper Figs. 5-7 style: ground track over the hazard map (left) and the 3D trajectory
    over the hazards on the ground (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(13, 6.2))
    ax2 = fig.add_subplot(1, 2, 1)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d", computed_zorder=False)
    _draw_map(ax2, recording)
    _draw_3d(ax3, recording)
    fig.suptitle(
        _title(recording) + f"   (return {recording.episode_return:.1f}, "
        f"{recording.times[-1]:.1f} s)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_episodes(recordings, path, ncols: int = 3) -> Path:
    """A grid of 2D ground-track panels, one per recording."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recordings = list(recordings)
    if not recordings:
        raise ValueError("plot_episodes needs at least one recording")
    ncols = max(1, min(ncols, len(recordings)))
    nrows = math.ceil(len(recordings) / ncols)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 4.8 * nrows), squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k < len(recordings):
            _draw_map(ax, recordings[k], title=_title(recordings[k]), legend=False)
        else:
            ax.set_visible(False)
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color="tab:blue", lw=1.8, label="track of C"),
        Line2D([], [], ls="", marker="^", color="tab:blue", mec="k", label="start"),
        Line2D(
            [],
            [],
            ls="",
            marker="o",
            mfc="none",
            mec="limegreen",
            mew=2.5,
            label="touchdown (safe)",
        ),
        Line2D([], [], ls="", marker="x", color="red", mew=3, label="touchdown (hazard)"),
        Line2D([], [], ls="", marker="s", color="gray", mec="k", label="end (no landing)"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, 0.3 / (4.8 * nrows), 1.0, 1.0))
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_sweep_curves(curves: dict, path) -> Path:
    """Validation curves of a sweep (``alhat_mj.sweep``): per group, each seed's curve (thin)
    and the mean over seeds with the band between the lowest and highest seed.  ``curves``
    maps a group name to a list of curves, each a list of {decisions, safe_landing} rows."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for k, (group, runs) in enumerate(curves.items()):
        color = f"C{k}"
        for run in runs:
            ax.plot([r["decisions"] for r in run], [100 * r["safe_landing"] for r in run],
                    color=color, lw=0.8, alpha=0.35)
        steps = sorted(set.intersection(*({r["decisions"] for r in run} for run in runs)))
        if not steps:
            continue
        table = np.array([[100 * {r["decisions"]: r["safe_landing"] for r in run}[n]
                           for n in steps] for run in runs])
        ax.plot(steps, table.mean(axis=0), color=color, lw=2.2,
                label=f"{group} (mean of {len(runs)} seeds)")
        ax.fill_between(steps, table.min(axis=0), table.max(axis=0), color=color, alpha=0.15)
    ax.set_xlabel("agent decisions")
    ax.set_ylabel("validation safe landings [%]")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def wind_bins(records, top: float, width: float = 1.0) -> list[dict]:
    """Safe landings of evaluation ``records`` (dicts with ``outcome`` and ``wind_speed``, the
    episode's mean wind [m/s] at the reference height) in bins [k w, (k + 1) w) up to ``top``
    (the last bin closed): per bin its centre, episodes, safe rate and 95 % Wilson interval.
    Records without a wind speed are left out."""
    from .evaluation import wilson_interval

    if not width > 0 or not top > 0:
        raise ValueError(f"wind_bins: width and top must be > 0, got {width!r} and {top!r}")
    edges = np.arange(0.0, top + 1e-9, width)
    speeds = np.array([r["wind_speed"] for r in records if r.get("wind_speed") is not None])
    safe = np.array([r["outcome"] == "safe_landing" for r in records
                     if r.get("wind_speed") is not None])
    rows = []
    for k, low in enumerate(edges[:-1]):
        high = edges[k + 1]
        inside = (speeds >= low) & ((speeds < high) | (k == len(edges) - 2) & (speeds <= high))
        n, hits = int(inside.sum()), int(safe[inside].sum())
        if n:
            lo, hi = wilson_interval(hits, n)
            rows.append(dict(centre=0.5 * (low + high), episodes=n, safe=hits / n, low=lo,
                             high=hi))
    return rows


def plot_wind_bins(panels: dict, path, width: float = 1.0) -> Path:
    """Safe landings against the episode's mean wind speed: one panel per condition,
    ``panels`` mapping its title to (top wind speed [m/s], {policy: evaluation records}); a
    line per policy through its bins' rates (``wind_bins``), the shipped policy's ("sac") with
    its 95 % Wilson band."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2), squeeze=False)
    for ax, (title, (top, policies)) in zip(axes[0], panels.items()):
        for k, (name, records) in enumerate(policies.items()):
            rows = wind_bins(records, top, width)
            x = [r["centre"] for r in rows]
            main = name == "sac"
            ax.plot(x, [100 * r["safe"] for r in rows], marker="o", ms=3.5 if main else 2.5,
                    lw=2.2 if main else 1.0, color="k" if main else f"C{k}", label=name)
            if main:
                ax.fill_between(x, [100 * r["low"] for r in rows],
                                [100 * r["high"] for r in rows], color="k", alpha=0.12)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("episode's mean wind speed [m/s] (bins of 1 m/s)")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("safe landings [%]")
    axes[0][-1].legend(fontsize=7, loc="lower left", ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_ledger(panels: dict, window: int, path) -> Path:
    """A policy's fresh-seed flights (``alhat pool --plot``): one panel per condition,
    ``panels`` mapping it to ``dict(rates=..., safe=k, episodes=n, test=rate or None,
    test_label=str)``.  The histogram of its ``window``-episode windows' safe rates
    (``ledger.window_rates``), the binomial spread that ``window`` episodes at the pooled rate
    k / n would give (scaled to the number of windows), the pooled rate, and, where given, the
    rate of a test table (``test``, e.g. the robustness table's cell)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import binom

    path = Path(path)
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.8), squeeze=False)
    for ax, (condition, panel) in zip(axes[0], panels.items()):
        rates, pooled = np.asarray(panel["rates"]), panel["safe"] / panel["episodes"]
        test = panel.get("test")
        k = np.arange(window + 1)
        edges = 100 * (np.arange(window + 2) - 0.5) / window
        ax.hist(100 * rates, bins=edges, color="C0", alpha=0.6,
                label=f"{len(rates)} windows of {window} episodes")
        expected = len(rates) * binom.pmf(k, window, pooled)
        shown = expected > 0.05 * max(expected.max(), 1e-12)
        ax.plot(100 * k[shown] / window, expected[shown], color="k", lw=1.2,
                label=f"binomial, {window} episodes at the pooled rate")
        ax.axvline(100 * pooled, color="k", lw=2,
                   label=f"pooled: {100 * pooled:.1f} % of {panel['episodes']}")
        if test is not None:
            ax.axvline(100 * test, color="C3", ls="--", lw=1.8,
                       label=f"{panel.get('test_label') or 'test'}: {100 * test:.1f} %")
        marks = [100 * rates, 100 * k[shown] / window, [100 * (pooled if test is None else test)]]
        lo, hi = float(np.min(np.hstack(marks))), float(np.max(np.hstack(marks)))
        ax.set_xlim(max(0.0, lo - 1.5), min(100.5, hi + 1.5))
        ax.set_title(condition, fontsize=10)
        ax.set_xlabel(f"safe landings in a window of {window} episodes [%]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, loc="best", framealpha=0.85)
    axes[0][0].set_ylabel("windows")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
