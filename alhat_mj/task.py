"""The hazard-avoidance landing task: its configuration, scene and initial states.

The episode logic (observation, reward, termination) is in ``alhat_mj.suite.parafoil``; this
module holds what it is built from.  Frames and units as in ``alhat_mj.flight``: world x, y
horizontal [m], z up, heading angles [rad] counter-clockwise from world +x.

World-size reading (paper Table 1): "World size 250 x 250 m^2" is read as the half-extent,
the world is the square [-250, 250]^2 m.  Only that reading puts Table 1's spawn box
(+-150 m) inside the world and gives a plausible hazard coverage: 75 ellipses with semi-axes
U(10, 40) m cover about 45% of a 500 m square (Poisson estimate) against about 90% of a 250 m
one.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields

import mujoco
import numpy as np

from . import callbacks, names
from .flight import FlightConfig, make_spec
from .params import AeroCoefficients, ParafoilParams
from .reward import MASKS

__all__ = ["TaskConfig", "BACKENDS", "OUTCOMES", "build_task_model", "sample_initial_state",
           "randomized_aero"]

BACKENDS = ("camera", "analytic")
OUTCOMES = ("safe_landing", "hazard_landing", "flipped", "out_of_bounds", "time_limit")
HAZARD_GROUP = 3          # geom group of the hazard ellipses (the agent camera draws only it)
AGENT_CAMERA = "agent"
HAZARD_PREFIX = "hazard_"


@dataclass(frozen=True)
class TaskConfig:
    """Parameters of the landing task; defaults from paper Table 1 where it gives them.

    n_hazards            N_h, number of ellipse hazards (Table 1: 75)
    semi_axis_range      (min, max) of the semi-axes a, b [m] (Table 1: 10, 40)
    world_half_extent    W: the world is [-W, W]^2 [m] (Table 1 "250 x 250", read as W)
    image_size           (V rows, U columns) of each frame [px] (default 64 x 64; >= 16)
    fovy                 camera angle of view [deg] (Table 1: 60)
    eta                  height gain of eq. 16, in [0, 1] (Table 1: 0.5)
    epsilon, logistic_scale, logistic_slope
                         eps, L, k of the logistic reward, eq. 21 (Table 1: 0.15, 10, 7.5)
    r_fail               penalty of eq. 22 (Table 1: -1000); flipping or leaving the world
                         costs r_fail / 10
    frame_stack          n_o frames stacked on the channel axis (eq. 17: 4)
    control_timestep     agent step [s] (0.1: about 400 steps from 150 m); must be a whole
                         number of physics steps
    physics_timestep     MuJoCo step [s] (the flight model's 0.02 s RK4)
    observation_backend  "camera" (MuJoCo offscreen rendering) or "analytic" (eq. 16 exactly)
    mask_shape           "pyramid" (paper Fig. 3) or "forward" (ahead-weighted variant)
    wind                 steady wind, world frame [m/s]
    aero_randomization   relative bound r: every aerodynamic coefficient is scaled by
                         U(1 - r, 1 + r) each episode (0: off)
    spawn_height         (min, max) initial height of C [m] (Table 1: 100, 150)
    spawn_half_extent    initial x, y of C ~ U(-s, s) [m] (Table 1: 150)
    heading_noise        initial heading = towards the world centre + U(-n, n) [deg] (2.5)
    velocity_noise       U(0, n) [m/s] added to each initial velocity component (Table 1: 0.1)
    attitude_noise       U(-n, n) [deg] on canopy and payload roll and pitch (Table 1: 1)
    initial_velocity     "trim": start at the trim glide velocity along the heading (plus the
                         noise); "table1": start from the Table 1 velocity U(0, 0.1) m/s alone,
                         a parafoil released from rest
    flip_threshold       canopy |roll| or |pitch| beyond it ends the episode [deg] (60)
    time_limit           truncation [s]; 90 s outlasts the slowest Table 1 descent (150 m at
                         the slowest sink, 3.46 m/s, takes 43 s)
    """

    n_hazards: int = 75
    semi_axis_range: tuple[float, float] = (10.0, 40.0)
    world_half_extent: float = 250.0
    image_size: tuple[int, int] = (64, 64)
    fovy: float = 60.0
    eta: float = 0.5
    epsilon: float = 0.15
    logistic_scale: float = 10.0
    logistic_slope: float = 7.5
    r_fail: float = -1000.0
    frame_stack: int = 4
    control_timestep: float = 0.1
    physics_timestep: float = 0.02
    observation_backend: str = "camera"
    mask_shape: str = "pyramid"
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    aero_randomization: float = 0.0
    spawn_height: tuple[float, float] = (100.0, 150.0)
    spawn_half_extent: float = 150.0
    heading_noise: float = 2.5
    velocity_noise: float = 0.1
    attitude_noise: float = 1.0
    initial_velocity: str = "trim"
    flip_threshold: float = 60.0
    time_limit: float = 90.0

    def __post_init__(self) -> None:
        def fail(name, value, why):
            raise ValueError(f"task parameter {name} {why}, got {value!r}")

        def number(name, value):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                fail(name, value, "must be a finite number")
            return float(value)

        def pair(name, value, positive=True):
            try:
                lo, hi = (number(name, v) for v in value)
            except TypeError:
                fail(name, value, "must be a pair of numbers")
            if positive and lo <= 0:
                fail(name, value, "must be positive")
            if not lo < hi:
                fail(name, value, "must be a non-empty range (min < max)")
            object.__setattr__(self, name, (lo, hi))

        if isinstance(self.n_hazards, bool) or not isinstance(self.n_hazards, int) or self.n_hazards < 0:
            fail("n_hazards", self.n_hazards, "must be an integer >= 0")
        pair("semi_axis_range", self.semi_axis_range)
        pair("spawn_height", self.spawn_height)
        for name in ("world_half_extent", "fovy", "logistic_scale", "logistic_slope",
                     "control_timestep", "physics_timestep", "spawn_half_extent",
                     "flip_threshold", "time_limit"):
            if not number(name, getattr(self, name)) > 0:
                fail(name, getattr(self, name), "must be > 0")
        for name in ("epsilon", "heading_noise", "velocity_noise", "attitude_noise",
                     "aero_randomization"):
            if not number(name, getattr(self, name)) >= 0:
                fail(name, getattr(self, name), "must be >= 0")
        if not number("r_fail", self.r_fail) < 0:
            fail("r_fail", self.r_fail, "must be negative")
        if not 0.0 <= number("eta", self.eta) <= 1.0:
            fail("eta", self.eta, "must be in [0, 1]")
        if not self.fovy < 180:
            fail("fovy", self.fovy, "must be below 180 deg")
        if not self.aero_randomization < 1.0:
            fail("aero_randomization", self.aero_randomization, "must be below 1")
        if self.spawn_half_extent >= self.world_half_extent:
            fail("spawn_half_extent", self.spawn_half_extent,
                 f"must be inside the world (world_half_extent = {self.world_half_extent})")
        try:
            rows, cols = self.image_size
        except (TypeError, ValueError):
            fail("image_size", self.image_size, "must be (rows, columns)")
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (rows, cols)):
            fail("image_size", self.image_size, "must be two integers")
        if rows < 16 or cols < 16:
            fail("image_size", self.image_size, "must be at least 16 x 16 pixels")
        object.__setattr__(self, "image_size", (rows, cols))
        if isinstance(self.frame_stack, bool) or not isinstance(self.frame_stack, int) or self.frame_stack < 1:
            fail("frame_stack", self.frame_stack, "must be an integer >= 1")
        if self.observation_backend not in BACKENDS:
            fail("observation_backend", self.observation_backend, f"must be one of {BACKENDS}")
        if self.mask_shape not in MASKS:
            fail("mask_shape", self.mask_shape, f"must be one of {MASKS}")
        if self.initial_velocity not in ("trim", "table1"):
            fail("initial_velocity", self.initial_velocity, "must be 'trim' or 'table1'")
        try:
            wind = tuple(number("wind", w) for w in self.wind)
        except TypeError:
            fail("wind", self.wind, "must be three numbers [m/s]")
        if len(wind) != 3:
            fail("wind", self.wind, "must be three numbers [m/s]")
        object.__setattr__(self, "wind", wind)
        ratio = self.control_timestep / self.physics_timestep
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            fail("control_timestep", self.control_timestep,
                 f"must be a whole number of physics steps ({self.physics_timestep} s)")

    @property
    def n_substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.control_timestep / self.physics_timestep))

    @classmethod
    def from_kwargs(cls, **kwargs) -> "TaskConfig":
        """Like the constructor, but an unknown name is a ValueError naming it."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise ValueError(f"unknown task parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**kwargs)

    def flight_config(self) -> FlightConfig:
        return FlightConfig(timestep=self.physics_timestep, wind=self.wind, scene=True)


def build_task_model(params: ParafoilParams, config: TaskConfig) -> mujoco.MjModel:
    """The scene with ``n_hazards`` ellipse geoms (group 3, repositioned every episode) and the
    agent's down-looking camera (world-fixed; its pose is written before each frame)."""
    spec = make_spec(params, config.flight_config())
    # 48 slices draw an ellipse edge within 0.2% of its radius (agreement test: >= 99% pixels)
    spec.visual.quality.numslices = 48
    spec.visual.quality.numstacks = 4
    spec.stat.extent = 100.0
    spec.visual.map.znear = 1e-4          # x extent: 1 cm, well below any camera height
    spec.visual.map.zfar = 100.0          # x extent: 10 km
    for i in range(config.n_hazards):
        spec.worldbody.add_geom(
            name=f"{HAZARD_PREFIX}{i:03d}", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
            size=[10.0, 10.0, 0.01], pos=[0.0, 0.0, 0.0], rgba=[0.8, 0.15, 0.1, 1.0],
            group=HAZARD_GROUP, contype=0, conaffinity=0)
    spec.worldbody.add_camera(name=AGENT_CAMERA, fovy=config.fovy, pos=[0.0, 0.0, 100.0])
    model = callbacks.compile_spec(spec)
    if config.n_hazards:
        first = model.geom(f"{HAZARD_PREFIX}000").id
        # geoms compiled with an identity orientation are flagged "same frame as the body" and
        # would ignore the per-episode rotation written into geom_quat
        model.geom_sameframe[first:first + config.n_hazards] = 0
    return model


def hazard_geom_range(model: mujoco.MjModel, config: TaskConfig) -> tuple[int, int]:
    if config.n_hazards == 0:
        return (model.ngeom, model.ngeom)
    first = model.geom(f"{HAZARD_PREFIX}000").id
    return first, first + config.n_hazards


def place_hazards(model: mujoco.MjModel, config: TaskConfig, hazards) -> None:
    """Write the hazard ellipses into the model's geoms (no recompilation; PLATFORM.md)."""
    first, last = hazard_geom_range(model, config)
    n = last - first
    if n == 0:
        return
    model.geom_pos[first:last, 0:2] = hazards.centers
    model.geom_pos[first:last, 2] = 0.0
    model.geom_size[first:last, 0:2] = hazards.semi_axes
    half = 0.5 * hazards.angles
    model.geom_quat[first:last] = np.stack(
        [np.cos(half), np.zeros(n), np.zeros(n), np.sin(half)], axis=1)
    model.geom_rbound[first:last] = hazards.semi_axes.max(axis=1)


def _quat_mul(a, b):
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def _quat_axis(axis, angle):
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, float), float(angle))
    return q


def sample_initial_state(model: mujoco.MjModel, config: TaskConfig, rng) -> dict:
    """Table 1 initial state: (qpos, qvel, act) of the flight model and the sampled values."""
    key = model.key(names.TRIM_KEY)
    qpos = key.qpos.copy()
    qvel = key.qvel.copy()
    height = rng.uniform(*config.spawn_height)
    x0, y0 = rng.uniform(-config.spawn_half_extent, config.spawn_half_extent, size=2)
    toward_centre = math.atan2(-y0, -x0)
    heading = toward_centre + math.radians(rng.uniform(-config.heading_noise, config.heading_noise))
    att = [math.radians(a) for a in rng.uniform(-config.attitude_noise, config.attitude_noise, size=4)]
    yaw = _quat_axis([0, 0, 1], heading)
    tilt_c = _quat_mul(_quat_axis([1, 0, 0], att[0]), _quat_axis([0, 1, 0], att[1]))
    tilt_b = _quat_mul(_quat_axis([1, 0, 0], att[2]), _quat_axis([0, 1, 0], att[3]))
    canopy = _quat_mul(yaw, _quat_mul(tilt_c, qpos[3:7]))
    payload_world = _quat_mul(yaw, _quat_mul(tilt_b, _quat_mul(qpos[3:7], qpos[7:11])))
    conj = canopy * np.array([1.0, -1.0, -1.0, -1.0])
    relative = _quat_mul(conj, payload_world)
    qpos[0:3] = (x0, y0, height)
    qpos[3:7] = canopy / np.linalg.norm(canopy)
    qpos[7:11] = relative / np.linalg.norm(relative)
    c, s = math.cos(heading), math.sin(heading)
    v = qvel[0:3].copy() if config.initial_velocity == "trim" else np.zeros(3)
    qvel[:] = 0.0
    qvel[0:3] = (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])
    qvel[0:3] += rng.uniform(0.0, config.velocity_noise, size=3)
    return dict(qpos=qpos, qvel=qvel, act=np.zeros(model.na), height=height, heading=heading,
                position=(x0, y0))


def randomized_aero(base: AeroCoefficients, bound: float, rng) -> AeroCoefficients:
    """Every coefficient scaled by U(1 - bound, 1 + bound)."""
    if bound == 0:
        return base
    values = {f.name: getattr(base, f.name) * rng.uniform(1.0 - bound, 1.0 + bound)
              for f in fields(base)}
    return dataclasses.replace(base, **values)
