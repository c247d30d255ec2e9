"""Where the agent camera's pixels look: the ground geometry of eq. 16's pinhole camera.

The camera sits at the confluence point C, looks straight down (gimbal-stabilised) and turns
with the canopy heading only (eq. 16 rotates by psi_P alone).  Image convention: row 0 is the
top of the image = ahead along the canopy heading, column 0 is the left; so the pixel centre
(i, j) of a V x U image sees the ground point

    p = C_xy + (h / f) * ((j + 1/2 - U/2) * right + (V/2 - i - 1/2) * ahead)        (eq. 16)

with h the height of C above the ground [m], f = (V/2) / tan(fovy/2) the focal length [px],
``ahead`` the unit horizontal heading of the canopy x-axis and ``right`` = ahead rotated
90 deg clockwise (world frame, z up).

Beyond the paper, the camera may be tilted forward by ``pitch`` tau [deg] (``TaskConfig.
camera_pitch``; 0: eq. 16 as it is): its axis turns from straight down towards ``ahead`` by tau
about ``right``, image up becoming cos(tau) ahead + sin(tau) z.  With u = (j + 1/2 - U/2) / f,
v = (V/2 - i - 1/2) / f, the ray of pixel (i, j) meets the ground at

    p = C_xy + h / (cos tau - v sin tau) * (u * right + (sin tau + v cos tau) * ahead)

(tau = 0: eq. 16), so the frame reaches tan(tau + fovy/2) h ahead and tan(fovy/2 - tau) h
behind; tau + fovy/2 must stay below 90 deg (every pixel sees the ground).
"""

from __future__ import annotations

import math

import numpy as np

from .hazards import HazardField

__all__ = ["heading_vector", "focal_length", "footprint_reach", "footprint_candidates",
           "ground_footprint", "ground_points", "outside_world", "nadir_resampling"]


def heading_vector(canopy_rotation: np.ndarray) -> tuple[float, float]:
    """Unit horizontal direction of the canopy x-axis in the world frame."""
    hx, hy = float(canopy_rotation[0, 0]), float(canopy_rotation[1, 0])
    n = math.hypot(hx, hy)
    if n < 1e-9:
        raise ValueError("canopy x-axis is vertical: the heading is undefined")
    return hx / n, hy / n


def focal_length(height_px: int, fovy_deg: float) -> float:
    """Pinhole focal length [px] for a vertical angle of view ``fovy_deg``."""
    return 0.5 * height_px / math.tan(math.radians(fovy_deg) / 2.0)


def footprint_reach(size: tuple[int, int], fovy_deg: float, pitch_deg: float = 0.0) -> float:
    """The farthest ground point of the footprint from below C, per metre of height [m/m]: a
    hazard whose centre is farther from C than this times h plus its largest semi-axis cannot
    appear in the frame.  Nadir: the half-diagonal; tilted by ``pitch_deg`` (module
    docstring): the farther of the footprint trapezoid's far and near corners."""
    if pitch_deg == 0.0:
        return math.hypot(*ground_footprint(size, fovy_deg, 1.0))
    rows, cols = size
    t = math.tan(math.radians(fovy_deg) / 2.0)
    c, s = math.cos(math.radians(pitch_deg)), math.sin(math.radians(pitch_deg))
    return max(math.hypot((s + v * c) / (c - v * s), t * cols / rows / (c - v * s))
               for v in (t, -t))


def footprint_candidates(hazards: HazardField, size: tuple[int, int], fovy_deg: float,
                         position, pitch_deg: float = 0.0) -> np.ndarray:
    """(N,) bool: the hazards that can reach the footprint of a frame taken from ``position``
    (x, y, h) [m] — the culling test of ``footprint_reach``, whatever the heading."""
    reach = np.linalg.norm(hazards.centers - np.asarray(position[:2], dtype=float), axis=1)
    return reach <= (float(position[2]) * footprint_reach(size, fovy_deg, pitch_deg)
                     + hazards.semi_axes.max(axis=1))


def ground_footprint(size: tuple[int, int], fovy_deg: float, height: float) -> tuple[float, float]:
    """Half-extents [m] of the ground a V x U frame of the nadir camera covers from ``height``
    [m]: (along the heading, across it) = (h tan(fovy/2), h tan(fovy/2) U/V) (the pixel grid's
    outer edges; a tilted camera's footprint is a trapezoid, ``footprint_reach``)."""
    rows, cols = size
    half = float(height) * math.tan(math.radians(fovy_deg) / 2.0)
    return half, half * cols / rows


def ground_points(size: tuple[int, int], fovy_deg: float, position, heading,
                  pitch_deg: float = 0.0) -> np.ndarray:
    """World (x, y) [m] seen by every pixel centre, shape (V, U, 2), of the camera at C =
    ``position`` (x, y, h) [m] with the unit ``heading``, tilted forward by ``pitch_deg``
    (module docstring: eq. 16 at 0)."""
    rows, cols = size
    x, y, h = (float(v) for v in position)
    ax, ay = heading
    rx, ry = ay, -ax
    f = focal_length(rows, fovy_deg)
    if pitch_deg == 0.0:
        scale = h / f
        ju = (np.arange(cols) + 0.5 - cols / 2.0) * scale
        iv = (rows / 2.0 - np.arange(rows) - 0.5) * scale
        px = x + ju[None, :] * rx + iv[:, None] * ax
        py = y + ju[None, :] * ry + iv[:, None] * ay
        return np.stack([px, py], axis=-1)
    c, s = math.cos(math.radians(pitch_deg)), math.sin(math.radians(pitch_deg))
    v = (rows / 2.0 - np.arange(rows) - 0.5) / f
    reach = h / (c - v * s)                                  # (V,) [m per unit of u]
    ju = (np.arange(cols) + 0.5 - cols / 2.0)[None, :] / f * reach[:, None]
    iv = ((s + v * c) * reach)[:, None]
    return np.stack([x + ju * rx + iv * ax, y + ju * ry + iv * ay], axis=-1)


def outside_world(size: tuple[int, int], fovy_deg: float, position, heading,
                  half_extent: float, pitch_deg: float = 0.0) -> np.ndarray | None:
    """(V, U) bool: the pixels whose ground point lies beyond the world edge (|x| or |y| >
    ``half_extent`` [m]), the ``edge_visible`` hazard; None (nothing to add, nothing computed)
    when the frame's footprint from ``position`` (x, y, h) [m] cannot reach the edge."""
    x, y, h = (float(v) for v in position)
    if max(abs(x), abs(y)) + h * footprint_reach(size, fovy_deg, pitch_deg) <= half_extent:
        return None
    pts = ground_points(size, fovy_deg, position, heading, pitch_deg)
    return np.abs(pts).max(axis=-1) > half_extent


def nadir_resampling(size: tuple[int, int], fovy_deg: float,
                     pitch_deg: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(rows, cols, fovy_n): index arrays (V, U) that resample a V x U frame of the camera
    tilted by ``pitch_deg`` onto a nadir camera of angle of view fovy_n = fovy - 2 pitch [deg]
    (nearest pixel): ``frame[rows, cols]`` is the frame that nadir camera would show.  Its
    footprint (tan(fovy/2 - pitch) h each way) lies inside the tilted one's, so every pixel is
    known.  The frames-only estimates (``baselines.drift``), which assume eq. 16's nadir
    geometry, read tilted frames through it."""
    rows, cols = size
    fovy_n = float(fovy_deg) - 2.0 * float(pitch_deg)
    if not fovy_n > 0.0:
        raise ValueError(f"camera_pitch {pitch_deg!r} leaves no nadir view (fovy {fovy_deg!r})")
    c, s = math.cos(math.radians(pitch_deg)), math.sin(math.radians(pitch_deg))
    f_n, f = focal_length(rows, fovy_n), focal_length(rows, fovy_deg)
    ahead = (rows / 2.0 - np.arange(rows) - 0.5)[:, None] / f_n     # ground offsets per h
    right = (np.arange(cols) + 0.5 - cols / 2.0)[None, :] / f_n
    depth = ahead * s + c                       # the ray (ahead, right, -1) along the axis
    v, u = f * (ahead * c - s) / depth, f * right / depth
    src_i = np.clip(np.rint(rows / 2.0 - 0.5 - v), 0, rows - 1).astype(np.intp)
    src_j = np.clip(np.rint(u + cols / 2.0 - 0.5), 0, cols - 1).astype(np.intp)
    return np.broadcast_to(src_i, size).copy(), np.broadcast_to(src_j, size).copy(), fovy_n
