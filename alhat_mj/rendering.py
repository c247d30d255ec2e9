"""Videos of episodes for people: ``record_episode`` flies a policy through the Gymnasium env
and keeps its states, agent frame stacks and chase views (``alhat_mj.task.chase``);
``write_video`` turns a recording into an MP4 (chase view, the agent's frame stack beside it, a
text overlay).  Trajectory plots of a recording: ``alhat_mj.plots``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import atomic_write
from .task.hazards import HazardField

__all__ = ["EpisodeRecording", "record_episode", "compose_frame", "video_frames",
           "hold_frame_count", "write_video"]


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


def record_episode(
    env, policy, seed: int | None, video: bool = True, max_steps: int | None = None
) -> EpisodeRecording:
    """Fly one episode of ``policy`` (``name``, ``reset(env)``, ``act(obs, env)``; ``env`` the
    unwrapped env) in the Gymnasium env ``env`` from ``env.reset(seed=seed)`` until it is
    terminated or truncated, or after ``max_steps`` actions.

    With ``video`` the env must have ``render_mode="rgb_array"``: every sample gets the chase
    view from the env's own renderer (at its ``render_size``)."""
    base = env.unwrapped
    if video and getattr(base, "render_mode", None) != "rgb_array":
        raise ValueError(
            "record_episode(video=True) needs an env made with "
            "render_mode='rgb_array' (or pass video=False)"
        )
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
    except TypeError:  # Pillow < 10.1: a fixed bitmap font
        return ImageFont.load_default()


def _draw_text_box(draw, xy, lines, font, pad: int, fill=(255, 255, 255)) -> None:
    x, y = xy
    if not lines:
        return
    boxes = [draw.textbbox((0, 0), line, font=font) for line in lines]
    line_h = max(b[3] for b in boxes) + pad // 2 + 1
    width = max(b[2] for b in boxes)
    draw.rectangle([x, y, x + width + 2 * pad, y + line_h * len(lines) + pad], fill=(0, 0, 0, 150))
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
    size = max(8, height // 28)  # text size [px]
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
        canvas[y0 : y0 + tile_h, x0 : x0 + tile_w] = np.asarray(tile)[..., None]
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
    lines = [
        f"{rec.policy_name}  seed {rec.seed}",
        f"t = {rec.times[k]:5.1f} s   altitude {rec.confluence[k, 2]:6.1f} m",
        f"brakes L {rec.brakes[k, 0]:.2f}  R {rec.brakes[k, 1]:.2f}",
    ]
    return lines


def video_frames(recording: EpisodeRecording, hold_frames: int = 0) -> list[np.ndarray]:
    """The composed frames of ``write_video``: one per sample, the last with the outcome,
    repeated ``hold_frames`` more times."""
    if recording.frames is None or len(recording.frames) == 0:
        raise ValueError(
            "the recording has no video frames: record it with video=True from an "
            "env made with render_mode='rgb_array'"
        )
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


#: video file suffixes and their ffmpeg codec (mediapy)
VIDEO_CODECS = {".mp4": "h264", ".gif": "gif"}


def check_video_path(path) -> Path:
    """``path`` as a Path if its suffix is a video format ``write_video`` writes, else a
    ValueError naming it (checked before an episode is flown)."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_CODECS:
        raise ValueError(f"video path {str(path)!r}: the suffix must be one of "
                         f"{sorted(VIDEO_CODECS)}")
    return path


def write_video(
    recording: EpisodeRecording, path, fps: float | None = None, hold_seconds: float = 1.5
) -> Path:
    """MP4 (H.264) or GIF (mediapy, by the suffix of ``path``) of the recording: ``n_steps + 1``
    frames at ``fps`` (default: the control rate) and then the final frame with the outcome
    held ``hold_seconds`` (``hold_frame_count(fps, hold_seconds)`` frames).  Written under a
    temporary name first, so a failure leaves no partial file."""
    import imageio_ffmpeg
    import mediapy

    path = check_video_path(path)
    if fps is None:
        fps = 1.0 / recording.control_timestep
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    frames = video_frames(recording, hold_frame_count(fps, hold_seconds))
    path.parent.mkdir(parents=True, exist_ok=True)
    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())
    codec = VIDEO_CODECS[path.suffix.lower()]
    return atomic_write(path, lambda tmp: mediapy.write_video(tmp, frames, fps=fps, codec=codec))
