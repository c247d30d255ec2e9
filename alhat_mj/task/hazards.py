"""Ellipse hazard fields on the ground (paper eq. 14): sampling, exact membership, clearance
and coverage.

Frames and units: ground points are (x, y) in the MuJoCo world frame [m] (x, y horizontal, the
ground is z = 0); ellipse orientations theta [rad] are measured from world +x towards +y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["HazardField"]


@dataclass(frozen=True)
class HazardField:
    """N ellipses: centres (N, 2) [m], semi-axes (N, 2) = (a, b) [m], angles (N,) [rad]."""

    centers: np.ndarray
    semi_axes: np.ndarray
    angles: np.ndarray

    def __post_init__(self):
        c = np.asarray(self.centers, dtype=float).reshape(-1, 2)
        s = np.asarray(self.semi_axes, dtype=float).reshape(-1, 2)
        a = np.asarray(self.angles, dtype=float).reshape(-1)
        if not (len(c) == len(s) == len(a)):
            raise ValueError(f"HazardField: centers, semi_axes and angles must have the same "
                             f"length, got {len(c)}, {len(s)}, {len(a)}")
        if len(s) and not (np.all(s > 0) and np.all(np.isfinite(s))):
            raise ValueError(f"HazardField: semi-axes must be finite and > 0, got {s.min()}")
        for name, value in (("centers", c), ("semi_axes", s), ("angles", a)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def sample(cls, rng: np.random.Generator, count: int, half_extent: float,
               axis_range: tuple[float, float]) -> HazardField:
        """Paper eq. 14 / Table 1: centres ~ U([-W, W]^2), a, b ~ U(axis_range), theta ~
        U(-pi, pi), from ``rng``."""
        lo, hi = axis_range
        centers = rng.uniform(-half_extent, half_extent, size=(count, 2))
        semi_axes = rng.uniform(lo, hi, size=(count, 2))
        angles = rng.uniform(-math.pi, math.pi, size=count)
        return cls(centers, semi_axes, angles)

    def __len__(self) -> int:
        return len(self.angles)

    # -- geometry -------------------------------------------------------------------------------
    def local_coordinates(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points (M, 2) in every ellipse's own axes: x', y' of shape (M, N)."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        dx = p[:, None, 0] - self.centers[None, :, 0]
        dy = p[:, None, 1] - self.centers[None, :, 1]
        c, s = np.cos(self.angles), np.sin(self.angles)
        return c * dx + s * dy, -s * dx + c * dy

    def membership(self, points) -> np.ndarray:
        """Exact membership of eq. 14 per ellipse: (x'/a)^2 + (y'/b)^2 <= 1; (M, N) bool."""
        xl, yl = self.local_coordinates(points)
        return (xl / self.semi_axes[:, 0]) ** 2 + (yl / self.semi_axes[:, 1]) ** 2 <= 1.0

    def contains(self, points) -> np.ndarray:
        """Exact membership of eq. 14 in some ellipse; (M,) bool."""
        if len(self) == 0:
            return np.zeros(np.asarray(points).reshape(-1, 2).shape[0], dtype=bool)
        return np.any(self.membership(points), axis=1)

    def subset(self, mask) -> HazardField:
        """The ellipses selected by the boolean mask or index array ``mask``."""
        return HazardField(self.centers[mask], self.semi_axes[mask], self.angles[mask])

    def boundary_distance(self, point) -> np.ndarray:
        """Euclidean distance [m] from one point to each ellipse's boundary, (N,).

        Minimises |(a cos t, b sin t) - p'| over t: a dense scan, then Newton steps on the
        derivative (exact to ~1e-9 m)."""
        xl, yl = self.local_coordinates(np.asarray(point, dtype=float).reshape(1, 2))
        xl, yl = xl[0], yl[0]
        a, b = self.semi_axes[:, 0], self.semi_axes[:, 1]
        t = np.linspace(-math.pi, math.pi, 720, endpoint=False)
        d2 = (a[:, None] * np.cos(t) - xl[:, None]) ** 2 + (
            b[:, None] * np.sin(t) - yl[:, None]
        ) ** 2
        tt = t[np.argmin(d2, axis=1)]
        for _ in range(8):
            ct, st = np.cos(tt), np.sin(tt)
            # g(t) = d/dt (1/2 |e(t) - p|^2), g'(t)
            g = (a * ct - xl) * (-a * st) + (b * st - yl) * (b * ct)
            dg = (a * st) ** 2 - (a * ct - xl) * a * ct + (b * ct) ** 2 - (b * st - yl) * b * st
            step = np.where(np.abs(dg) > 1e-12, g / np.where(dg == 0, 1.0, dg), 0.0)
            tt = tt - np.clip(step, -0.05, 0.05)
        return np.hypot(a * np.cos(tt) - xl, b * np.sin(tt) - yl)

    def clearance(self, point) -> float:
        """Signed distance [m] to the nearest hazard boundary: outside every hazard, the
        distance to the nearest ellipse (> 0); inside, minus the largest depth inside a
        containing ellipse (< 0).  +inf for an empty field."""
        if len(self) == 0:
            return math.inf
        dist = self.boundary_distance(point)
        xl, yl = self.local_coordinates(np.asarray(point, dtype=float).reshape(1, 2))
        inside = ((xl[0] / self.semi_axes[:, 0]) ** 2 + (yl[0] / self.semi_axes[:, 1]) ** 2) <= 1.0
        if inside.any():
            return -float(dist[inside].max())
        return float(dist.min())

    def raster(self, half_extent: float, resolution: int) -> np.ndarray:
        """Hazard map (resolution x resolution, bool) of the square [-W, W]^2, sampled at cell
        centres; row 0 is y = -W + cell/2, column 0 is x = -W + cell/2 (exact eq. 14 test)."""
        cell = 2.0 * half_extent / resolution
        coords = -half_extent + cell * (np.arange(resolution) + 0.5)
        out = np.zeros((resolution, resolution), dtype=bool)
        for (cx, cy), (a, b), th in zip(self.centers, self.semi_axes, self.angles):
            r = max(a, b)
            i0, i1 = np.searchsorted(coords, [cy - r, cy + r])
            j0, j1 = np.searchsorted(coords, [cx - r, cx + r])
            if i0 >= i1 or j0 >= j1:
                continue
            dx = coords[None, j0:j1] - cx
            dy = coords[i0:i1, None] - cy
            c, s = math.cos(th), math.sin(th)
            xl = c * dx + s * dy
            yl = -s * dx + c * dy
            out[i0:i1, j0:j1] |= (xl / a) ** 2 + (yl / b) ** 2 <= 1.0
        return out

    def kernel_table(self) -> np.ndarray:
        """(N, 7) C-contiguous float64 rows (cx, cy, a, b, cos, sin, max(a, b)): the hazards
        as the compiled camera kernel reads them (``physics.native.hazard_mask``)."""
        return np.ascontiguousarray(np.column_stack([
            self.centers, self.semi_axes, np.cos(self.angles), np.sin(self.angles),
            self.semi_axes.max(axis=1)]), dtype=np.float64)

    def coverage(self, half_extent: float, resolution: int = 500) -> float:
        """Fraction of the square [-W, W]^2 covered by hazards (cell-centre raster, 1 m cells
        at the default 500 m world).  Computed at every reset: the raster in C where the
        kernel is compiled (a straight-down view of the square, one pixel per cell, about
        1 ms), else ``raster`` (about 12 ms); the two differ only where a cell centre lies on
        an ellipse's edge to rounding."""
        from ..physics import native

        if len(self) and native.library() is not None:
            grid = np.zeros((resolution, resolution), dtype=bool)
            table = self.kernel_table()
            cell = 2.0 * half_extent / resolution
            # C at the centre, heading +y: pixel (i, j) sees (-W + cell (j + 1/2),
            # W - cell (i + 1/2)), the raster's cells upside down; no culling (reach 1e300)
            native.hazard_mask(grid, (0.0, 0.0, 1.0), (0.0, 1.0), cell, 1e300, table)
            return float(grid.mean())
        return float(self.raster(half_extent, resolution).mean())
