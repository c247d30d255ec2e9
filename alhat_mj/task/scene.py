"""The landing task's MuJoCo scene and episode start: the hazard geoms and the agent camera
added to the flight model's MJCF, hazards written into the geoms each episode, the Table 1
initial state, and the per-episode randomisation of the aerodynamic coefficients.

Frames and units as in ``alhat_mj.physics.flight`` (world x, y horizontal [m], z up).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import fields

import mujoco
import numpy as np

from ..physics import callbacks, names
from ..physics.model import make_spec
from ..physics.params import AeroCoefficients, ParafoilParams
from ..physics.wind import WindField
from .config import TaskConfig

__all__ = ["build_task_model", "hazard_geom_range", "place_hazards", "sample_initial_state",
           "randomized_aero", "sample_wind", "start_in_air"]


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
            name=f"{names.HAZARD_PREFIX}{i:03d}", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
            size=[10.0, 10.0, 0.01], pos=[0.0, 0.0, 0.0], rgba=[0.8, 0.15, 0.1, 1.0],
            group=names.HAZARD_GROUP, contype=0, conaffinity=0)
    spec.worldbody.add_camera(name=names.AGENT_CAMERA, fovy=config.fovy, pos=[0.0, 0.0, 100.0])
    model = callbacks.compile_spec(spec)
    if config.n_hazards:
        first = model.geom(f"{names.HAZARD_PREFIX}000").id
        # geoms compiled with an identity orientation are flagged "same frame as the body" and
        # would ignore the per-episode rotation written into geom_quat
        model.geom_sameframe[first:first + config.n_hazards] = 0
    return model


def hazard_geom_range(model: mujoco.MjModel, config: TaskConfig) -> tuple[int, int]:
    if config.n_hazards == 0:
        return (model.ngeom, model.ngeom)
    first = model.geom(f"{names.HAZARD_PREFIX}000").id
    return first, first + config.n_hazards


def place_hazards(model: mujoco.MjModel, config: TaskConfig, hazards) -> None:
    """Write the hazard ellipses into the model's geoms (no recompilation; docs/platform.md)."""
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
    att = [
        math.radians(a) for a in rng.uniform(-config.attitude_noise, config.attitude_noise, size=4)
    ]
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
    v = qvel[0:3].copy() if config.initial_velocity != "table1" else np.zeros(3)
    qvel[:] = 0.0
    qvel[0:3] = (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])
    qvel[0:3] += rng.uniform(0.0, config.velocity_noise, size=3)
    return dict(
        qpos=qpos,
        qvel=qvel,
        act=np.zeros(model.na),
        height=height,
        heading=heading,
        position=(x0, y0),
    )


def start_in_air(state: dict, config: TaskConfig, wind: WindField) -> None:
    """With ``initial_velocity="trim-air"``, add the wind at the start point (height of C,
    ``t = 0``; world frame [m/s]) to the sampled start's linear velocity (``qvel[0:3]``, the
    root free joint's, world frame), so that the vehicle starts in trimmed glide relative to the
    air; the payload's joint is relative, so the whole vehicle moves with the air.  Draws
    nothing: the episode's hazards, start and wind are those of the other starts."""
    if config.initial_velocity == "trim-air":
        state["qvel"][0:3] += wind.velocity(0.0, state["height"])


def randomized_aero(base: AeroCoefficients, bound: float, rng) -> AeroCoefficients:
    """Every coefficient scaled by U(1 - bound, 1 + bound)."""
    if bound == 0:
        return base
    values = {
        f.name: getattr(base, f.name) * rng.uniform(1.0 - bound, 1.0 + bound) for f in fields(base)
    }
    return dataclasses.replace(base, **values)


def sample_wind(config: TaskConfig, rng, start_height: float) -> WindField:
    """The episode's wind field: the steady ``wind`` plus a mean wind of speed
    U(``wind_speed``) towards U(``wind_direction``) with the configured shear, and Dryden
    turbulence of intensity ``turbulence_w20`` (or one drawn from its range) seeded from ``rng``
    and generated along the nominal descent from ``start_height`` [m].  Draws nothing from
    ``rng`` when the condition has no wind field (calm episodes stay those of earlier
    versions).  With ``calm_fraction`` > 0 one uniform draw first decides whether the episode
    is calm (the steady ``wind`` alone)."""
    if not config.has_wind_field:
        return WindField(steady=config.wind)
    if config.calm_fraction > 0 and rng.uniform() < config.calm_fraction:
        return WindField(steady=config.wind)
    speed = float(rng.uniform(*config.wind_speed))
    direction = float(rng.uniform(*config.wind_direction))
    seed = int(rng.randint(0, 2 ** 31 - 1))
    w20 = config.turbulence_w20
    if isinstance(w20, tuple):                  # a range: this episode's intensity
        w20 = rng.uniform(*w20)
    return WindField(steady=config.wind, speed=speed, direction=direction,
                     shear=config.wind_shear, shear_exponent=config.wind_shear_exponent,
                     reference_height=config.wind_reference_height,
                     turbulence_w20=float(w20), turbulence_seed=seed,
                     start_height=float(start_height),
                     turbulence_duration=float(config.time_limit) + 1.0)
