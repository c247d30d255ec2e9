"""Eq. 16 frames of the down-looking camera, two backends, and the frame stack of eq. 17.

Where each pixel looks (eq. 16's pinhole geometry, nadir or tilted forward by ``camera_pitch``)
is ``task.geometry``'s; its functions are importable from here too.  The frame is G = ceil(255
(1 - eta h_bar)) where a pixel's ground point lies in a hazard and 1 elsewhere, h_bar = h / h_0
clipped to [0, 1].

Backends:
* ``MujocoCamera`` renders the hazards (thin ellipsoid geoms) with MuJoCo's offscreen renderer
  (``MUJOCO_GL=egl``; osmesa is the documented fallback) using segmentation rendering, so a
  pixel is hazard iff the geom it sees is a hazard geom, independent of lighting.
* ``AnalyticCamera`` evaluates the same pinhole model exactly (ray to ground, eq. 14 test).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ..physics import native
from .geometry import (
    focal_length,
    footprint_candidates,
    footprint_reach,
    ground_footprint,
    ground_points,
    heading_vector,
    nadir_resampling,
    outside_world,
)
from .hazards import HazardField

_GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)   # a plain int: comparing arrays with the enum is slow

__all__ = ["pool_frames", "ground_points", "ground_footprint", "footprint_reach",
           "footprint_candidates", "frame_from_mask", "outside_world", "nadir_resampling",
           "frame_value",
           "AnalyticCamera", "MujocoCamera", "FrameStack", "heading_vector"]


def pool_frames(obs: np.ndarray, factor: int) -> np.ndarray:
    """(c, h, w) uint8 -> (c, h/f, w/f) uint8 by block means (rounded): the agent's view of
    the frames (``learning.view``) and the map heuristic's."""
    if factor == 1:
        return obs
    c, h, w = obs.shape
    blocks = obs.reshape(c, h // factor, factor, w // factor, factor).astype(np.float32)
    return np.rint(blocks.mean(axis=(2, 4))).astype(np.uint8)


def frame_value(h_bar: float, eta: float) -> int:
    """Eq. 16's hazard intensity ceil(255 (1 - eta h_bar)), h_bar clipped to [0, 1], kept in
    [2, 255] so that a hazard stays distinguishable from the 1 of free ground."""
    h_bar = min(1.0, max(0.0, h_bar))
    value = int(math.ceil(255.0 * (1.0 - eta * h_bar) - 1e-9))
    return max(2, min(255, value))


def frame_from_mask(mask: np.ndarray, h_bar: float, eta: float) -> np.ndarray:
    """Eq. 16 intensities: ``frame_value(h_bar, eta)`` on hazard, 1 elsewhere; uint8."""
    value = frame_value(h_bar, eta)
    frame = mask.astype(np.uint8)        # 1 on hazard, 0 elsewhere (a bool mask is 0 / 1)
    frame *= value - 1
    frame += 1
    return frame


class AnalyticCamera:
    """Eq. 16 without rendering: exact ellipse membership of each pixel's ground point, the
    camera looking straight down or tilted forward by ``pitch_deg`` (``task.geometry``)."""

    def __init__(self, size: tuple[int, int], fovy_deg: float = 60.0, native: bool = True,
                 pitch_deg: float = 0.0):
        self.size = size
        self.fovy = fovy_deg
        self.pitch = float(pitch_deg)
        #: use the compiled kernel (``physics.native.hazard_mask``) where it is available; it
        #: draws the nadir camera only, so a tilted one takes the numpy path
        self.native = native and self.pitch == 0.0
        self._reach = footprint_reach(size, fovy_deg, self.pitch)
        self._focal = focal_length(size[0], fovy_deg)
        self._table = (None, None)           # (hazard field, its (n, 7) table for the kernel)
        self._buffer = np.zeros(size, dtype=bool)          # the kernel's output, then copied
        self._buffer_address = self._buffer.ctypes.data

    def _native_table(self, hazards: HazardField) -> np.ndarray:
        """(n, 7) float64 rows (cx, cy, a, b, cos, sin, max(a, b)) of ``hazards``, computed once
        per hazard field (a field is fixed for its episode)."""
        field, table = self._table
        if field is not hazards:
            table = hazards.kernel_table()
            self._table = (hazards, table)
            self._table_address = table.ctypes.data
        return table

    def frame(self, hazards: HazardField, position, heading, h_bar: float,
              eta: float) -> np.ndarray:
        """Eq. 16's (V, U) uint8 frame from ``position`` (x, y, h) [m] looking down with the
        unit ``heading``: ``frame_from_mask(self.hazard_mask(...), h_bar, eta)``, mask and
        intensities in one compiled call where the kernel is available (the step's hot path;
        measured 42.7 -> 39.6 us a frame against the two calls, of which the kernel itself is
        about 26 us)."""
        if self.native and len(hazards):
            x, y, h = (float(v) for v in position)
            out = np.empty(self.size, dtype=np.uint8)
            table = self._native_table(hazards)
            if native.hazard_frame(out, (x, y, h), (float(heading[0]), float(heading[1])),
                                   h / self._focal, self._reach, table,
                                   frame_value(h_bar, eta), self._table_address):
                return out
        return frame_from_mask(self.hazard_mask(hazards, position, heading), h_bar, eta)

    def frame_measure(self, hazards: HazardField, position, heading, h_bar: float, eta: float,
                      out: np.ndarray, out_address: int, measure) -> float:
        """Write ``frame(hazards, position, heading, h_bar, eta)`` into ``out`` (a C-contiguous
        (V, U) uint8 array whose data address ``out_address`` the caller keeps, e.g. the frame
        stack's newest slot) and return ``measure(out)`` (a ``task.reward.HazardMeasure``, eq.
        18): frame and sum in one compiled call where the kernel is available, without a new
        array or an address lookup (the analytic env step's hot path; the same arguments as
        ``MujocoCamera.frame_measure`` with the hazard field for the scene)."""
        if self.native and measure.native and len(hazards):
            x, y, h = (float(v) for v in position)
            table = self._native_table(hazards)
            total = native.hazard_frame_measure(
                out_address, self.size, (x, y, h), (float(heading[0]), float(heading[1])),
                h / self._focal, self._reach, table, frame_value(h_bar, eta),
                self._table_address, measure.weights_address, measure.floor)
            if total is not None:
                return total * measure.scale
        out[...] = self.frame(hazards, position, heading, h_bar, eta)
        return measure(out)

    def hazard_mask(self, hazards: HazardField, position, heading) -> np.ndarray:
        """(V, U) bool: pixels whose ground point lies in a hazard.  Each hazard that can reach
        the footprint is tested only on the pixels of its bounding circle's box (plus one
        pixel), with the same arithmetic as ``HazardField.contains`` on every pixel: the same
        mask, several times faster; in C, culling and boxes included (``physics.native``),
        where it is compiled."""
        rows, cols = self.size
        if len(hazards) == 0:
            return np.zeros(self.size, dtype=bool)
        x, y, h = (float(v) for v in position)
        ax, ay = float(heading[0]), float(heading[1])
        scale = h / self._focal
        if self.native:
            table, out = self._native_table(hazards), self._buffer
            out.fill(False)
            if native.hazard_mask(out, (x, y, h), (ax, ay), scale, self._reach, table,
                                  (self._table_address, self._buffer_address)):
                return out.copy()
        mask = np.zeros(self.size, dtype=bool)
        keep = np.flatnonzero(footprint_candidates(hazards, self.size, self.fovy, position,
                                                   self.pitch))
        if len(keep) == 0:
            return mask
        if self.pitch != 0.0:
            # a tilted frame's scale varies along it, so the pixel boxes below do not apply:
            # the candidates' exact membership test on every pixel's ground point
            pts = ground_points(self.size, self.fovy, position, heading, self.pitch)
            return hazards.subset(keep).contains(pts.reshape(-1, 2)).reshape(self.size)
        centers, axes = hazards.centers[keep], hazards.semi_axes[keep]
        cos, sin = np.cos(hazards.angles[keep]), np.sin(hazards.angles[keep])
        # each hazard's box of pixels: its bounding circle (plus one pixel) around its centre
        # in pixel coordinates, column j (right) and row i (row 0 ahead)
        reach = axes.max(axis=1) / scale + 1.0           # [px]
        dx, dy = centers[:, 0] - x, centers[:, 1] - y
        j = (dx * ay - dy * ax) / scale + (cols / 2.0 - 0.5)
        i = (rows / 2.0 - 0.5) - (dx * ax + dy * ay) / scale
        boxes = np.empty((len(keep), 4), dtype=np.intc)
        boxes[:, 0] = np.maximum(np.floor(i - reach), 0)
        boxes[:, 1] = np.minimum(np.ceil(i + reach) + 1, rows)
        boxes[:, 2] = np.maximum(np.floor(j - reach), 0)
        boxes[:, 3] = np.minimum(np.ceil(j + reach) + 1, cols)
        pts = ground_points(self.size, self.fovy, position, heading)
        for k, (i0, i1, j0, j1) in enumerate(boxes):
            if i0 >= i1 or j0 >= j1:
                continue
            dx = pts[i0:i1, j0:j1, 0] - centers[k, 0]
            dy = pts[i0:i1, j0:j1, 1] - centers[k, 1]
            xl, yl = cos[k] * dx + sin[k] * dy, -sin[k] * dx + cos[k] * dy
            mask[i0:i1, j0:j1] |= (xl / axes[k, 0]) ** 2 + (yl / axes[k, 1]) ** 2 <= 1.0
        return mask


class _SegmentRenderer(mujoco.Renderer):
    """``mujoco.Renderer`` with a lean segmentation read for the agent camera: which pixels
    show a geom of a given id range.  ``Renderer.render`` remaps every pixel to (object id,
    type) through a Python loop over the scene's geoms and copies the flags each frame; here
    the segmentation flags are set once, the scene's few geoms give a lookup table by
    segmentation id, and one indexing gives the mask (``tests/test_task.py`` checks it against
    ``Renderer.render``)."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int):
        super().__init__(model, height=height, width=width)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)

        #: data address of the RGB buffer ``read`` fills (for ``physics.native``)
        self.rgb_address = self._rgb.ctypes.data

    def read(self) -> np.ndarray:
        """Render the scene last built by ``update_scene`` and read its segmentation colours
        into the (height, width, 3) buffer returned (OpenGL's row order: bottom row first when
        ``flipped``; the buffer is reused by the next read)."""
        if self._gl_context:
            self._gl_context.make_current()
        mujoco.mjr_render(self._rect, self._scene, self._mjr_context)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._mjr_context)
        return self._rgb

    @property
    def flipped(self) -> bool:
        """Whether ``read``'s rows run bottom to top (an OpenGL context's)."""
        return bool(self._gl_context)

    def mask_of_geoms(self, first: int, last: int, drawn: int | None = None) -> np.ndarray:
        """(height, width) bool: pixels showing a geom with id in [first, last), for the scene
        last built by ``update_scene`` (``read``, then ``mask_of_pixels``)."""
        self.read()
        return self.mask_of_pixels(first, last, drawn)

    def mask_of_pixels(self, first: int, last: int, drawn: int | None = None) -> np.ndarray:
        """``mask_of_geoms`` of the pixels the last ``read`` gave; row 0 is the image's top.
        ``drawn``: how many geoms of that range the caller let into the scene; when the scene
        holds exactly that many, every drawn pixel is one of them and the per-geom table (a
        Python loop over the scene) is skipped: the mask is then every pixel not background
        (segmentation id 0)."""
        n = self._scene.ngeom
        rgb = self._rgb
        if n < 255:                                 # ids fit the red channel
            seg = rgb[:, :, 0]
        else:
            seg = (rgb[:, :, 0].astype(np.int64) + (rgb[:, :, 1].astype(np.int64) << 8)
                   + (rgb[:, :, 2].astype(np.int64) << 16))
        if drawn is not None and n == drawn:
            mask = seg != 0
        else:
            table = np.zeros(n + 1, dtype=bool)    # segmentation id (geom index + 1) -> hazard
            for g in self._scene.geoms[:n]:
                if g.segid != -1 and g.objtype == _GEOM and first <= g.objid < last:
                    table[g.segid + 1] = True
            mask = table[np.minimum(seg, n)]
        return np.flipud(mask) if self.flipped else mask


class MujocoCamera:
    """The down-looking camera rendered by MuJoCo (segmentation) at ``size`` = (V, U) pixels.

    ``camera_id`` is a world-fixed camera whose pose is written into ``data.cam_xpos`` /
    ``cam_xmat`` before each render; ``hazard_geoms`` the ids of the hazard geoms.  Only the
    hazards that can reach the footprint are drawn, so there is no ground plane to depth-fight
    with and every drawn pixel is hazard: for the render alone they are put in ``AGENT_GROUP``
    and every other geom in ``CULLED_GROUP``, and the model's geom groups are restored right
    after, so that other cameras (viewer, chase view, ``physics.render``) see the model as
    it is."""

    #: geom groups used during the agent camera's render only (drawn / not drawn)
    AGENT_GROUP, CULLED_GROUP = 3, 5
    #: stacks of the ellipsoids in this camera's rendering context (MuJoCo builds the sphere
    #: mesh when the context is made; the model's own setting is restored right after, so the
    #: chase view and the viewer keep theirs).  Seen from above, a hazard's outline is its
    #: ellipsoid's equator, which 2 stacks (two cones meeting there) draw as the model's 4 do:
    #: the same pixels in 300 random agent frames, 0.90 -> 0.66 ms a frame
    #: (docs/platform.md); 1 stack has no equator and draws nothing
    NUMSTACKS = 2

    def __init__(self, model: mujoco.MjModel, size: tuple[int, int], camera_id: int,
                 hazard_geoms: tuple[int, int], fovy_deg: float = 60.0, native: bool = True,
                 pitch_deg: float = 0.0):
        rows, cols = size
        #: forward tilt of the camera [deg] (``task.geometry``; 0: straight down)
        self.pitch = float(pitch_deg)
        self._tilt = (math.cos(math.radians(self.pitch)), math.sin(math.radians(self.pitch)))
        #: cull and read the frame with the compiled helpers (``physics.native``) where they
        #: are available (the same groups and pixels as the numpy path)
        self.native = native
        self.model = model
        self.size = size
        self.camera_id = camera_id
        self.first, self.last = hazard_geoms
        quality = model.vis.quality
        saved, quality.numstacks = quality.numstacks, self.NUMSTACKS
        try:
            self.renderer = _SegmentRenderer(model, height=rows, width=cols)
        finally:
            quality.numstacks = saved
        self.option = mujoco.MjvOption()
        for g in range(len(self.option.geomgroup)):
            self.option.geomgroup[g] = 1 if g == self.AGENT_GROUP else 0
        # nothing else is drawn: the vehicle's sites sit at C, i.e. at the camera, and drawn
        # (groups 0-2 are on by default) they occlude a wedge of the frame (the camera-analytic
        # agreement test of tests/test_task.py fails then)
        for other in (self.option.sitegroup, self.option.jointgroup, self.option.tendongroup,
                      self.option.actuatorgroup, self.option.flexgroup, self.option.skingroup):
            other[:] = 0
        self._groups = np.full(model.ngeom, self.CULLED_GROUP, dtype=model.geom_group.dtype)
        # the model's arrays are views of its memory: their addresses hold for its lifetime
        self._cull_addresses = (model.geom_pos.ctypes.data, model.geom_rbound.ctypes.data,
                                self._groups.ctypes.data)
        # the footprint's farthest point per metre of height, for culling far hazards
        self._reach = footprint_reach(size, fovy_deg, self.pitch)

    def hazard_mask(self, data: mujoco.MjData, position, heading) -> np.ndarray:
        """(V, U) bool: the pixels that show a hazard from ``position`` (x, y, h) [m] looking
        down with the unit ``heading`` (row 0 ahead)."""
        drawn = self._build_scene(data, position, heading)
        return self.renderer.mask_of_geoms(self.first, self.last, drawn)

    def frame_measure(self, data: mujoco.MjData, position, heading, h_bar: float, eta: float,
                      out: np.ndarray, out_address: int, measure) -> float:
        """Write eq. 16's frame (``frame_from_mask(hazard_mask(...), h_bar, eta)``) into
        ``out`` (C-contiguous (V, U) uint8 at ``out_address``, e.g. the frame stack's newest
        slot) and return ``measure(out)`` (eq. 18): when the scene holds only hazards, the
        segmentation read, eq. 16 and eq. 18's sum are one compiled call
        (``physics.native.segment_frame_measure``)."""
        drawn = self._build_scene(data, position, heading)
        renderer = self.renderer
        renderer.read()
        if self.native and measure.native and renderer.scene.ngeom == drawn:
            total = native.segment_frame_measure(
                renderer.rgb_address, self.size, renderer.flipped, frame_value(h_bar, eta),
                out_address, measure.weights_address, measure.floor)
            if total is not None:
                return total * measure.scale
        out[...] = frame_from_mask(renderer.mask_of_pixels(self.first, self.last, drawn),
                                   h_bar, eta)
        return measure(out)

    def _build_scene(self, data: mujoco.MjData, position, heading) -> int:
        """Place the camera and build the renderer's scene of the hazards that can reach the
        footprint; returns how many were let in."""
        x, y, h = (float(v) for v in position)
        ax, ay = heading
        data.cam_xpos[self.camera_id] = (x, y, h)
        # camera axes (columns): x = image right, y = image up = cos(pitch) ahead + sin(pitch)
        # up, z = -(the view axis) (nadir: y = ahead, z = up, looking down -z)
        c, s = self._tilt
        data.cam_xmat[self.camera_id] = (ay, c * ax, -s * ax, -ax, c * ay, -s * ay, 0.0, s, c)
        # draw only the hazards that can reach the footprint (the same test as the analytic
        # backend's culling): leaving the others out saves most of the render
        m = self.model
        first, last = self.first, self.last
        groups = self._groups
        drawn = 0
        if last > first:
            drawn = (native.cull_geoms(first, last, self._cull_addresses, x, y, h * self._reach,
                                       self.AGENT_GROUP, self.CULLED_GROUP)
                     if self.native else None)
            if drawn is None:                  # numpy: the same test, the same groups
                centers = m.geom_pos[first:last, 0:2]
                dist = np.hypot(centers[:, 0] - x, centers[:, 1] - y)
                near = dist <= h * self._reach + m.geom_rbound[first:last]
                groups[first:last] = np.where(near, self.AGENT_GROUP, self.CULLED_GROUP)
                drawn = int(np.count_nonzero(near))
        saved = m.geom_group.copy()
        m.geom_group[:] = groups
        try:
            self.renderer.update_scene(data, camera=self.camera_id, scene_option=self.option)
        finally:
            m.geom_group[:] = saved
        return drawn

    def close(self) -> None:
        self.renderer.close()


class FrameStack:
    """The last ``n`` frames on the channel axis, uint8 (n, V, U) (eq. 17); filled with the
    first frame at reset.  ``observation()`` returns a new array each call (no aliasing).
    The frames live in one (n, V, U) array, oldest first, shifted by one at each push (a copy
    of n - 1 small frames costs less than stacking n of them anew for every observation)."""

    def __init__(self, n: int):
        self.n = n
        self._frames: np.ndarray | None = None

    def reset(self, frame: np.ndarray) -> None:
        self._frames = np.repeat(np.asarray(frame)[None], self.n, axis=0)
        #: data address of the newest slot (``advance``'s), fixed until the next reset
        self.latest_address = self._frames.ctypes.data + (self.n - 1) * self._frames[0].nbytes

    def push(self, frame: np.ndarray) -> None:
        self.advance()[...] = frame

    def advance(self) -> np.ndarray:
        """Shift the frames by one and return the newest slot (a C-contiguous view at
        ``latest_address``) for the caller to write the new frame into: ``push`` without the
        frame's copy."""
        self._frames[:-1] = self._frames[1:]
        return self._frames[-1]

    def observation(self) -> np.ndarray:
        return self._frames.copy()

    @property
    def latest(self) -> np.ndarray:
        """The latest frame (a view, valid until the next push)."""
        return self._frames[-1]
