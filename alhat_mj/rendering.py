"""Rendering for people: the chase view of the landing task and plots of flights.

``record_episode`` flies a policy through the Gymnasium env and keeps its states, agent frame
stacks and chase views; ``write_video`` turns a recording into an MP4 (chase view, the agent's
4-frame stack beside it, a text overlay), ``plot_episode`` / ``plot_episodes`` draw ground tracks
over the hazard map (paper Figs. 5-7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .hazards import HazardField

__all__ = ["ChaseCamera", "plot_glide_tracks", "EpisodeRecording", "record_episode",
           "compose_frame", "write_video", "plot_episode", "plot_episodes"]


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


# -- episodes: recording, video, plots -------------------------------------------------------

@dataclass
class EpisodeRecording:
    """One flight, sampled at the control rate: index 0 is the state after ``reset``, index k
    the state after the k-th action (so ``n_steps + 1`` samples of every state array).

    times (T+1,) [s]; confluence, payload (T+1, 3) world [m]; heading (T+1,) [rad]
    (counter-clockwise from world +x); brakes (T+1, 2) actual deflections; actions (T, 2) the
    policy's commands; rewards (T,); observations (T+1, n_o, V, U) uint8 agent stacks; frames
    (T+1, H, W, 3) uint8 chase views, or None when recorded without video."""

    seed: int | None
    policy_name: str
    times: np.ndarray
    confluence: np.ndarray
    payload: np.ndarray
    heading: np.ndarray
    brakes: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    observations: np.ndarray
    frames: np.ndarray | None
    hazards: HazardField
    world_half_extent: float
    control_timestep: float
    info: dict
    terminated: bool
    truncated: bool

    @property
    def n_steps(self) -> int:
        return len(self.actions)

    @property
    def episode_return(self) -> float:
        return float(np.sum(self.rewards))

    @property
    def outcome(self) -> str | None:
        return self.info.get("outcome")

    @property
    def touchdown_position(self):
        return self.info.get("touchdown_position")

    @property
    def touchdown_clearance(self):
        return self.info.get("touchdown_clearance")

    def outcome_text(self) -> str:
        """E.g. "SAFE LANDING, clearance 12.3 m", "HAZARD LANDING, 3.1 m inside"."""
        outcome, clr = self.outcome, self.touchdown_clearance
        if outcome == "safe_landing":
            return f"SAFE LANDING, clearance {clr:.1f} m"
        if outcome == "hazard_landing":
            return f"HAZARD LANDING, {-clr:.1f} m inside" if clr is not None else "HAZARD LANDING"
        if outcome is None:
            return f"STOPPED AFTER {self.n_steps} STEPS (in flight)"
        return outcome.replace("_", " ").upper()


def record_episode(env, policy, seed: int | None, video: bool = True,
                   max_steps: int | None = None) -> EpisodeRecording:
    """Fly one episode of ``policy`` (``name``, ``reset(env)``, ``act(obs, env)``; ``env`` the
    unwrapped env) in the Gymnasium env ``env`` from ``env.reset(seed=seed)`` until it is
    terminated or truncated, or after ``max_steps`` actions.

    With ``video`` the env must have ``render_mode="rgb_array"``: every sample gets the chase
    view from the env's own renderer (at its ``render_size``)."""
    base = env.unwrapped
    if video and getattr(base, "render_mode", None) != "rgb_array":
        raise ValueError("record_episode(video=True) needs an env made with "
                         "render_mode='rgb_array' (or pass video=False)")
    if max_steps is not None and max_steps < 0:
        raise ValueError(f"max_steps must be >= 0 or None, got {max_steps}")
    obs, info = env.reset(seed=seed)
    policy.reset(base)
    physics, task = base.physics, base.task

    times, conf, pay, head, brakes, stacks, frames = [], [], [], [], [], [], []
    actions, rewards = [], []

    def sample(o):
        times.append(float(physics.data.time))
        conf.append(physics.confluence_position())
        pay.append(physics.payload_position())
        hx, hy = physics.heading()
        head.append(math.atan2(hy, hx))
        brakes.append(np.array(physics.brake_deflection(), dtype=float).reshape(2))
        stacks.append(np.array(o, dtype=np.uint8, copy=True))
        if video:
            frames.append(np.asarray(env.render(), dtype=np.uint8))

    sample(obs)
    terminated = truncated = False
    while not (terminated or truncated) and (max_steps is None or len(actions) < max_steps):
        action = np.asarray(policy.act(obs, base), dtype=np.float32).reshape(2)
        obs, reward, terminated, truncated, info = env.step(action)
        actions.append(action)
        rewards.append(float(reward))
        sample(obs)

    return EpisodeRecording(
        seed=seed, policy_name=str(getattr(policy, "name", type(policy).__name__)),
        times=np.array(times), confluence=np.array(conf), payload=np.array(pay),
        heading=np.array(head), brakes=np.array(brakes),
        actions=np.array(actions, dtype=np.float32).reshape(-1, 2),
        rewards=np.array(rewards, dtype=float), observations=np.stack(stacks),
        frames=np.stack(frames) if video else None, hazards=task.hazards,
        world_half_extent=float(task.config.world_half_extent),
        control_timestep=float(task.config.control_timestep), info=dict(info),
        terminated=bool(terminated), truncated=bool(truncated))


def _font(size: int):
    from PIL import ImageFont
    try:
        return ImageFont.load_default(size=size)
    except TypeError:                                   # Pillow < 10.1: a fixed bitmap font
        return ImageFont.load_default()


def _draw_text_box(draw, xy, lines, font, pad: int, fill=(255, 255, 255)) -> None:
    x, y = xy
    if not lines:
        return
    boxes = [draw.textbbox((0, 0), line, font=font) for line in lines]
    line_h = max(b[3] for b in boxes) + pad // 2 + 1
    width = max(b[2] for b in boxes)
    draw.rectangle([x, y, x + width + 2 * pad, y + line_h * len(lines) + pad],
                   fill=(0, 0, 0, 150))
    for k, line in enumerate(lines):
        draw.text((x + pad, y + pad // 2 + k * line_h), line, font=font, fill=fill)


def compose_frame(chase_rgb: np.ndarray, obs_stack: np.ndarray, text_lines=()) -> np.ndarray:
    """The chase view (H, W, 3) with the agent's frame stack (n_o, V, U) as a column of
    nearest-neighbour-scaled grayscale tiles on its right (oldest ``t-3`` at the top, current
    ``t`` at the bottom) and ``text_lines`` in the top-left corner.  RGB uint8 with even height
    and width (H.264)."""
    from PIL import Image, ImageDraw

    chase = np.asarray(chase_rgb, dtype=np.uint8)
    stack = np.asarray(obs_stack, dtype=np.uint8)
    if chase.ndim != 3 or chase.shape[2] != 3:
        raise ValueError(f"chase_rgb must be (H, W, 3), got {chase.shape}")
    if stack.ndim != 3:
        raise ValueError(f"obs_stack must be (n_frames, V, U), got {stack.shape}")
    height, width = chase.shape[:2]
    n, rows, cols = stack.shape
    size = max(8, height // 28)                        # text size [px]
    font, small = _font(size), _font(max(8, int(size * 0.85)))
    gap = max(2, height // 80)
    label_h = int(size * 0.85) + 3
    avail = (height - gap - n * (label_h + gap)) // n  # tile height that fits the column
    if avail < 4:
        raise ValueError(f"chase view of height {height} is too small for {n} tiles")
    # an integer scale where it loses at most a quarter of the room, else fill it
    k = avail // rows
    tile_h = k * rows if k >= 1 and k * rows >= 0.75 * avail else avail
    tile_w = max(1, int(round(tile_h * cols / rows)))
    panel_w = tile_w + 2 * gap
    out_h = height + height % 2
    out_w = width + panel_w
    out_w += out_w % 2
    canvas = np.full((out_h, out_w, 3), 32, dtype=np.uint8)
    canvas[:height, :width] = chase
    top = (height - n * (tile_h + label_h + gap) + gap) // 2
    positions = []
    for k in range(n):
        tile = Image.fromarray(stack[k]).resize((tile_w, tile_h), Image.NEAREST)
        y0 = top + k * (tile_h + label_h + gap) + label_h
        x0 = width + gap
        canvas[y0:y0 + tile_h, x0:x0 + tile_w] = np.asarray(tile)[..., None]
        positions.append((x0, y0))

    image = Image.fromarray(canvas).convert("RGBA")
    overlay = Image.new("RGBA", image.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(overlay)
    for k, (x0, y0) in enumerate(positions):
        label = "t" if k == n - 1 else f"t-{n - 1 - k}"
        draw.rectangle([x0 - 1, y0 - 1, x0 + tile_w, y0 + tile_h], outline=(110, 110, 110, 255))
        draw.text((x0, y0 - label_h), label, font=small, fill=(255, 220, 80, 255))
    _draw_text_box(draw, (gap, gap), [str(s) for s in text_lines], font, pad=max(2, size // 3))
    image = Image.alpha_composite(image, overlay).convert("RGB")
    return np.asarray(image)


def _frame_text(rec: EpisodeRecording, k: int) -> list[str]:
    lines = [f"{rec.policy_name}  seed {rec.seed}",
             f"t = {rec.times[k]:5.1f} s   altitude {rec.confluence[k, 2]:6.1f} m",
             f"brakes L {rec.brakes[k, 0]:.2f}  R {rec.brakes[k, 1]:.2f}"]
    return lines


def video_frames(recording: EpisodeRecording, hold_frames: int = 0) -> list[np.ndarray]:
    """The composed frames of ``write_video``: one per sample, the last with the outcome,
    repeated ``hold_frames`` more times."""
    if recording.frames is None or len(recording.frames) == 0:
        raise ValueError("the recording has no video frames: record it with video=True from an "
                         "env made with render_mode='rgb_array'")
    out = []
    last = len(recording.frames) - 1
    for k in range(last + 1):
        lines = _frame_text(recording, k)
        if k == last:
            lines.append(recording.outcome_text())
        out.append(compose_frame(recording.frames[k], recording.observations[k], lines))
    out.extend([out[-1]] * hold_frames)
    return out


def hold_frame_count(fps: float, hold_seconds: float = 1.5) -> int:
    return int(round(hold_seconds * fps))


def write_video(recording: EpisodeRecording, path, fps: float | None = None,
                hold_seconds: float = 1.5) -> Path:
    """MP4 (H.264, mediapy) of the recording: ``n_steps + 1`` frames at ``fps`` (default: the
    control rate) and then the final frame with the outcome held ``hold_seconds``
    (``hold_frame_count(fps, hold_seconds)`` frames)."""
    import imageio_ffmpeg
    import mediapy

    if fps is None:
        fps = 1.0 / recording.control_timestep
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    frames = video_frames(recording, hold_frame_count(fps, hold_seconds))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    mediapy.write_video(path, frames, fps=fps)
    return path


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
        e = Ellipse((cx, cy), 2 * a, 2 * b, angle=math.degrees(th), fc=_HAZARD_FACE,
                    ec=_HAZARD_EDGE, lw=0.6, zorder=1)
        ax.add_patch(e)
        e.set_clip_path(world)
    xy = rec.confluence[:, :2]
    ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:blue", lw=1.8, zorder=5, label="track of C")
    ax.plot(*xy[0], "^", color="tab:blue", mec="k", ms=8, zorder=6, label="start")
    td = _touchdown(rec)
    if td is not None and rec.outcome == "safe_landing":
        ax.plot(*td, "o", mfc="none", mec="limegreen", mew=2.5, ms=11, zorder=7,
                label="touchdown (safe)")
    elif td is not None:
        ax.plot(*td, "x", color="red", mew=3, ms=11, zorder=7, label="touchdown (hazard)")
    else:
        ax.plot(*xy[-1], "s", color="gray", mec="k", ms=7, zorder=7, label=f"end ({rec.outcome})")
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
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, fontsize=7,
                  frameon=False)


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
        ax.add_collection3d(Poly3DCollection(verts, facecolors=_HAZARD_FACE,
                                             edgecolors=_HAZARD_EDGE, linewidths=0.4, zorder=1))
    # (the axes draw in zorder: ground, then its track, then the flight above it)
    ax.plot(xyz[:, 0], xyz[:, 1], np.zeros(len(xyz)), color="tab:blue", lw=0.9, ls="--",
            alpha=0.8, zorder=2)
    ax.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], color="tab:blue", lw=1.8, zorder=3)
    ax.scatter(*xyz[0], marker="^", color="tab:blue", edgecolor="k", s=50, zorder=4)
    td = _touchdown(rec)
    if td is not None:
        safe = rec.outcome == "safe_landing"
        ax.scatter([td[0]], [td[1]], [0.0], marker="o" if safe else "x", s=90,
                   color="limegreen" if safe else "red", linewidths=2.5, depthshade=False,
                   zorder=5)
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
    fig.suptitle(_title(recording) + f"   (return {recording.episode_return:.1f}, "
                 f"{recording.times[-1]:.1f} s)")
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
    handles = [Line2D([], [], color="tab:blue", lw=1.8, label="track of C"),
               Line2D([], [], ls="", marker="^", color="tab:blue", mec="k", label="start"),
               Line2D([], [], ls="", marker="o", mfc="none", mec="limegreen", mew=2.5,
                      label="touchdown (safe)"),
               Line2D([], [], ls="", marker="x", color="red", mew=3, label="touchdown (hazard)"),
               Line2D([], [], ls="", marker="s", color="gray", mec="k", label="end (no landing)")]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, 0.3 / (4.8 * nrows), 1.0, 1.0))
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path
