"""The flight model's passive callback compiled: ``flight_callback.c`` (a port of
``physics.dynamics``, which stays the readable specification and the fallback).

Build: the first use compiles the C file with the system's C compiler (``$CC``, else ``cc``)
against the headers and the ``libmujoco`` shipped in the installed mujoco wheel, into a cache
folder (``$ALHAT_NATIVE_CACHE``, else ``~/.cache/alhat_mj``), one library per source, mujoco
version and flags; later uses load it (``alhat native --build`` compiles it ahead, e.g. in an
install step).  Flags: ``-O2 -ffp-contract=off`` (no fused multiply-adds, so that the C and the
Python arithmetic give the same doubles).  Without a compiler nothing fails: ``available()``
says why and the flight model uses the Python callback (``FlightConfig.callback``).

``NativeDynamics`` is the handler of one ``MjData``: it fills the C parameter struct once from
the validated Python objects (``ParafoilParams``, ``FlightConfig``, ``WindField``), registers
the data in the C dispatcher's table, and keeps the turbulence table alive.  MuJoCo then calls
``alhat_passive`` directly (``callbacks.installed`` installs it when every registered handler
is native), with no Python in the loop.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import subprocess
import threading
from pathlib import Path

import mujoco
import numpy as np

from ...atomic import atomic_write
from .. import callbacks, names

__all__ = ["available", "library", "build", "NativeDynamics", "SOURCE", "hazard_mask",
           "hazard_frame"]

SOURCE = Path(__file__).with_name("flight_callback.c")
FLAGS = ("-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-std=c11")
_lock = threading.Lock()
_state: dict = {}


def _mujoco_paths() -> tuple[Path, Path]:
    root = Path(mujoco.__file__).resolve().parent
    libs = sorted(root.glob("libmujoco.so*")) or sorted(root.glob("libmujoco*.dylib"))
    if not libs:
        raise OSError(f"no libmujoco shared library in {root}")
    return root / "include", libs[0]


def _target() -> Path:
    include, lib = _mujoco_paths()
    key = hashlib.sha256(SOURCE.read_bytes() + mujoco.__version__.encode()
                         + " ".join(FLAGS).encode() + str(lib).encode()).hexdigest()[:16]
    cache = Path(os.environ.get("ALHAT_NATIVE_CACHE") or Path.home() / ".cache" / "alhat_mj")
    return cache / f"flight_callback-{key}.so"


def build(force: bool = False) -> Path:
    """Compile the library (if not cached, or ``force``); returns its path.  OSError /
    CalledProcessError when there is no compiler or the build fails."""
    include, lib = _mujoco_paths()
    target = _target()
    if target.is_file() and not force:
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    cc = os.environ.get("CC", "cc")

    def compile_to(tmp):
        subprocess.run([cc, *FLAGS, f"-I{include}", str(SOURCE), "-o", str(tmp), str(lib),
                        f"-Wl,-rpath,{lib.parent}", "-lm"],
                       check=True, capture_output=True, text=True, timeout=300)

    return atomic_write(target, compile_to)


def library():
    """The loaded library (ctypes), compiling it on first use; None if it cannot be built
    (``available()`` gives the reason)."""
    with _lock:
        if "lib" not in _state:
            try:
                lib = ctypes.CDLL(str(build()))
                _declare(lib)
                if lib.alhat_params_size() != ctypes.sizeof(Params):
                    raise OSError("the C and Python parameter structs differ in size")
                _state.update(lib=lib, reason="")
                callbacks.set_native_dispatcher(lib.alhat_passive)
            except (OSError, subprocess.SubprocessError) as exc:
                lines = (getattr(exc, "stderr", "") or str(exc)).strip().splitlines()
                first = next((ln for ln in lines if "error" in ln), lines[0] if lines else "")
                _state.update(lib=None, reason=f"{type(exc).__name__}: {first.strip()}")
        return _state["lib"]


def available() -> tuple[bool, str]:
    """(whether the compiled callback can be used, why not)."""
    return library() is not None, _state.get("reason", "")


def _declare(lib) -> None:
    p = ctypes.c_void_p
    lib.alhat_params_size.restype = ctypes.c_int
    lib.alhat_register.argtypes = [p, ctypes.POINTER(Params)]
    lib.alhat_register.restype = ctypes.c_int
    lib.alhat_unregister.argtypes = [p]
    lib.alhat_registered.argtypes = [p]
    lib.alhat_take_divergence.argtypes = [p, ctypes.POINTER(ctypes.c_double)]
    lib.alhat_passive.argtypes = [p, p]
    lib.alhat_passive.restype = None
    d, i = ctypes.c_double, ctypes.c_int
    lib.alhat_hazard_mask.argtypes = [i, i, d, d, d, d, d, d, d, i, p, p]
    lib.alhat_hazard_mask.restype = None
    lib.alhat_hazard_frame.argtypes = [i, i, d, d, d, d, d, d, d, i, p, i, p]
    lib.alhat_hazard_frame.restype = None
    lib.alhat_gated_dot.argtypes = [i, p, p, i]
    lib.alhat_gated_dot.restype = d
    lib.alhat_hazard_frame_measure.argtypes = [i, i, d, d, d, d, d, d, d, i, p, i, p, p, i]
    lib.alhat_hazard_frame_measure.restype = d
    lib.alhat_cull_geoms.argtypes = [i, i, p, p, d, d, d, i, i, p]
    lib.alhat_cull_geoms.restype = i
    lib.alhat_segment_frame_measure.argtypes = [i, i, p, i, i, p, p, i]
    lib.alhat_segment_frame_measure.restype = d


def hazard_mask(mask: np.ndarray, position, heading, scale: float, reach: float,
                hazards: np.ndarray, addresses: tuple[int, int] | None = None) -> bool:
    """The task's analytic camera (``task.observation.AnalyticCamera.hazard_mask``) in one
    call: OR into the C-contiguous (V, U) bool ``mask`` the pixels whose ground point lies in a
    hazard, rows of the C-contiguous float64 (n, 7) ``hazards`` = (cx, cy, a, b, cos, sin,
    max(a, b)); each hazard culled by the footprint (``reach`` [m per m of height] = the
    footprint's half-diagonal) and tested on its pixel box, with the same arithmetic as the
    numpy path.  ``position`` (x, y, h) [m], ``heading`` (ax, ay), ``scale`` [m per px].
    ``addresses``: the data addresses of (``hazards``, ``mask``) if the caller keeps them
    (numpy's ``.ctypes`` costs microseconds a call).  False (nothing done) when the library is
    not available."""
    lib = library()
    if lib is None:
        return False
    rows, cols = mask.shape
    table, out = addresses or (hazards.ctypes.data, mask.ctypes.data)
    lib.alhat_hazard_mask(rows, cols, position[0], position[1], position[2], heading[0],
                          heading[1], scale, reach, len(hazards), table, out)
    return True


def hazard_frame(frame: np.ndarray, position, heading, scale: float, reach: float,
                 hazards: np.ndarray, value: int, table_address: int) -> bool:
    """``hazard_mask``'s pixels written as eq. 16 intensities into the C-contiguous (V, U)
    uint8 ``frame``: ``value`` on hazard, 1 elsewhere (``task.observation.frame_from_mask``),
    in one call.  ``position``, ``heading``, ``scale``: Python floats; ``table_address``: the
    data address of ``hazards``.  False (nothing done) when the library is not available."""
    lib = _state.get("lib") or library()
    if lib is None:
        return False
    rows, cols = frame.shape
    lib.alhat_hazard_frame(rows, cols, position[0], position[1], position[2], heading[0],
                           heading[1], scale, reach, len(hazards), table_address, value,
                           frame.ctypes.data)
    return True


def hazard_frame_measure(frame_address: int, shape: tuple[int, int], position, heading,
                         scale: float, reach: float, hazards: np.ndarray, value: int,
                         table_address: int, weights_address: int, floor: int) -> float | None:
    """``hazard_frame`` into the C-contiguous (V, U) uint8 frame at ``frame_address``, then
    ``gated_dot`` on it, in one call; returns the eq. 18 sum (None, nothing done, when the
    library is not available)."""
    lib = _state.get("lib") or library()
    if lib is None:
        return None
    return lib.alhat_hazard_frame_measure(
        shape[0], shape[1], position[0], position[1], position[2], heading[0], heading[1],
        scale, reach, len(hazards), table_address, value, frame_address, weights_address,
        floor)


def cull_geoms(first: int, last: int, addresses: tuple[int, int, int], x: float, y: float,
               limit: float, on: int, off: int) -> int | None:
    """The rendered camera's culling (``task.observation.MujocoCamera``): geoms ``first`` ..
    ``last - 1`` whose centre lies within ``limit`` [m] + their bounding radius of (x, y) get
    group ``on`` in the int32 array of groups, the others ``off``; returns how many are drawn.
    ``addresses``: data addresses of the model's ``geom_pos`` (ngeom x 3 float64),
    ``geom_rbound`` (float64) and the groups array.  None when the library is not
    available."""
    lib = _state.get("lib") or library()
    if lib is None:
        return None
    pos, rbound, groups = addresses
    return lib.alhat_cull_geoms(first, last, pos, rbound, x, y, limit, on, off, groups)


def segment_frame_measure(rgb_address: int, shape: tuple[int, int], flip: bool, value: int,
                          frame_address: int, weights_address: int, floor: int) -> float | None:
    """Eq. 16's frame from a segmentation render holding only hazards (every pixel whose id is
    not 0 is hazard): the (V, U, 3) uint8 RGB buffer at ``rgb_address`` (bottom row first when
    ``flip``) written as ``value`` / 1 into the top-row-first (V, U) uint8 frame at
    ``frame_address``; returns ``gated_dot`` of it.  None when the library is not
    available."""
    lib = _state.get("lib") or library()
    if lib is None:
        return None
    return lib.alhat_segment_frame_measure(shape[0], shape[1], rgb_address, int(flip), value,
                                           frame_address, weights_address, floor)


def gated_dot(frame: np.ndarray, weights_address: int, floor: int) -> float | None:
    """Eq. 18's numerator on the C-contiguous uint8 ``frame``: the sum of x W over its pixels
    with x > ``floor``, W the C-contiguous float64 weights (one per pixel) at
    ``weights_address``, summed in pixel order (``task.reward.HazardMeasure``).  None when the
    library is not available."""
    lib = _state.get("lib") or library()
    if lib is None:
        return None
    return lib.alhat_gated_dot(frame.size, frame.ctypes.data, weights_address, floor)


_D = ctypes.c_double
_I = ctypes.c_int


class Params(ctypes.Structure):
    """Mirror of ``alhat_params`` in ``flight_callback.c`` (same order and types)."""

    _fields_ = [
        *[(n, _D) for n in ("h", "d_pl", "A", "B", "C", "P", "Q", "R", "bh", "ah", "rot0",
                            "rot1", "rot2", "span", "chord", "area", "rho", "payload_cds",
                            "C_L0", "C_La", "C_Lds", "C_D0", "C_Da2", "C_Dds", "C_Yb", "C_lb",
                            "C_lp", "C_lr", "C_lda", "C_m0", "C_ma", "C_mq", "C_nb", "C_np",
                            "C_nr", "C_nda", "yaw_k", "yaw_c")],
        ("steady", _D * 3), ("speed", _D), ("dx", _D), ("dy", _D), ("ref_h", _D),
        ("shear_exp", _D), ("z0", _D), ("z_floor", _D), ("tdt", _D), ("gust_start", _D),
        ("gust_dur", _D), ("gust", _D * 3), ("uniform", _D * 3),
        ("tx", ctypes.POINTER(_D)), ("ty", ctypes.POINTER(_D)), ("tz", ctypes.POINTER(_D)),
        *[(n, _I) for n in ("ntab", "shear", "is_uniform", "aerodynamics", "apparent_mass",
                            "yaw_joint", "steady_munk", "act_left", "act_right", "qpos_ball",
                            "canopy_id")],
        ("m_pos", _I * 21),
    ]


_SHEARS = {"none": 0, "power": 1, "log": 2}


class NativeDynamics:
    """The compiled passive callback of one ``MjData`` (the counterpart of
    ``dynamics.PassiveDynamics``, from which it takes every parameter)."""

    native = True

    def __init__(self, python_dynamics, model: mujoco.MjModel):
        self.lib = library()
        if self.lib is None:
            raise RuntimeError(f"the compiled flight callback is not available: "
                               f"{available()[1]}")
        self.spec = python_dynamics            # the Python handler: parameters, and the spec
        self.p = Params()
        self.d = None
        self._fill(model)

    def _fill(self, model) -> None:
        py, p = self.spec, self.p
        am, params, cfg = py.am, py.params, py.config
        for name in ("h", "d_pl", "bh", "ah"):
            setattr(p, name, float(getattr(py, name)))
        for name in ("A", "B", "C", "P", "Q", "R"):
            setattr(p, name, float(getattr(am, name)))
        p.rot0, p.rot1, p.rot2 = (float(v) for v in py.rot_diag)
        p.span, p.chord, p.area = float(params.span), float(params.chord), float(params.area)
        p.rho, p.payload_cds = float(params.air_density), float(params.payload_drag_area)
        p.yaw_k, p.yaw_c = float(params.yaw_stiffness), float(params.yaw_damping)
        self.set_aero(params.aero)
        p.aerodynamics, p.apparent_mass = int(cfg.aerodynamics), int(cfg.apparent_mass)
        p.yaw_joint, p.steady_munk = int(cfg.yaw_joint), int(bool(py.steady_munk))
        p.act_left, p.act_right = int(py.act_left), int(py.act_right)
        p.qpos_ball, p.canopy_id = int(py.qpos_ball), int(py.canopy_id)
        p.m_pos[:] = [int(k) for k in py.m_pos]
        if int(model.joint(names.ROOT_JOINT).dofadr[0]) != 0:
            raise RuntimeError("unexpected DOF layout")
        self.set_wind(py.wind)

    def set_aero(self, aero) -> None:
        """The eq. 8 coefficients (``AeroCoefficients``)."""
        for name, _ in Params._fields_:
            if name.startswith("C_"):
                setattr(self.p, name, float(getattr(aero, name)))

    def set_wind(self, wind) -> None:
        """Fly in ``wind`` (a ``WindField``) from now on."""
        p = self.p
        p.steady[:] = [float(v) for v in wind.steady]
        p.speed = float(wind.speed)
        p.dx, p.dy = (float(v) for v in wind._d)
        p.ref_h, p.shear_exp = float(wind.reference_height), float(wind.shear_exponent)
        p.z0, p.shear = float(wind.roughness_length), _SHEARS[wind.shear]
        from ..wind import _Z_FLOOR
        p.z_floor = float(_Z_FLOOR)
        p.tdt = float(wind.turbulence_dt)
        p.gust_start, p.gust_dur = float(wind.gust_start), float(wind.gust_duration)
        p.gust[:] = [float(v) for v in wind.gust_amplitude]
        uniform = wind.uniform_vector
        p.is_uniform = int(uniform is not None)
        p.uniform[:] = [float(v) for v in (uniform or (0.0, 0.0, 0.0))]
        table = wind._table
        if table:
            self._table = [np.ascontiguousarray(np.asarray(c, dtype=np.float64)) for c in table]
            ptr = ctypes.POINTER(_D)
            p.tx, p.ty, p.tz = (a.ctypes.data_as(ptr) for a in self._table)
            p.ntab = len(self._table[0])
        else:
            self._table = []
            p.tx = p.ty = p.tz = None
            p.ntab = 0

    def bind(self, d: mujoco.MjData) -> None:
        """File ``d`` in the C dispatcher's table (its parameters: this handler's struct)."""
        if self.lib.alhat_register(d._address, ctypes.byref(self.p)) != 0:
            raise RuntimeError("the compiled flight callback's table of MjData is full")
        self.d = d

    def release(self, d: mujoco.MjData) -> None:
        self.lib.alhat_unregister(d._address)

    def take_divergence(self, d: mujoco.MjData) -> float | None:
        """The time [s] the callback met a non-finite velocity at since the last call."""
        t = ctypes.c_double(math.nan)
        return t.value if self.lib.alhat_take_divergence(d._address, ctypes.byref(t)) else None

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        """The callback through the Python dispatcher (when a Python handler is installed
        beside it): one ctypes call."""
        self.lib.alhat_passive(m._address, d._address)
