"""Parafoil domain in the dm_control suite pattern: ``Physics``, the ``HazardLanding`` task
(paper section III, eqs. 14–22) and the ``SUITE`` of its tasks.

Observation: ``{"frames": uint8 (n_o, V, U)}`` (``OBSERVATION_KEY``; not "pixels", which
dm_control's ``pixels.Wrapper`` adds for its own renders), the last n_o eq. 16 frames stacked on the
channel axis (eq. 17).  Action: (left, right) brake commands in [0, 1] (clipped; non-finite
values raise ``ValueError``).  Reward: eq. 20 (logistic of the weighted hazard measure r_bar of
the latest frame), replaced per eq. 22 by r_fail for a touchdown in a hazard and by r_fail/10
for a flip or for leaving the world (``steering_penalty`` x r_fail, 0.1 by default); with
``touchdown_margin`` d > 0 (a training shaping, off by default) a safe touchdown at clearance
c < d adds r_fail (1 - c / d) (``margin_penalty``), and with ``tailwind_penalty`` p > 0 (another
training shaping) -p x the mean wind's component along the heading where it is positive
(``tailwind_charge``).  With ``edge_visible`` the ground drawn beyond the world edge counts in
r_bar unless ``edge_in_reward`` is false (the frames show it either way).

Leaving the world is terminal with the flip penalty: like a flip it is a failure of the steering
rather than a landing.  Where the shaping is positive (at most +2.55 per step, about 1000 over
a whole episode) r_fail/10 = -100 is not "free"; where it is negative on most steps (the
visible-edge world through the 120 deg camera: about -1.1 per step over the shipped policy's
safe landings) ending the episode by a flip or a flight out returns about as much as a safe
landing (training/EXPERIMENTS.md, session 21), and ``steering_penalty`` = 1 charges both a
hazard landing's r_fail.

The canopy state is available through ``Physics`` accessors (for baselines and plots), never
in the observation.  Every reward term and the outcome are in ``task.info``.
"""

from __future__ import annotations

import collections
import math
import numbers

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control
from dm_control.suite import base
from dm_control.utils import containers
from dm_env import specs

from ...physics import callbacks, names
from ...physics.flight import FlightModel, euler_frd
from ...physics.params import ParafoilParams
from ..config import OBSERVATION_KEY, TaskConfig
from ..hazards import HazardField
from ..observation import (
    AnalyticCamera,
    FrameStack,
    MujocoCamera,
    frame_from_mask,
    frame_value,
    heading_vector,
    outside_world,
)
from ..reward import HazardMeasure, logistic, margin_penalty, mask, tailwind_charge
from ..scene import (
    build_task_model,
    hazard_geom_range,
    place_hazards,
    randomized_aero,
    sample_initial_state,
    sample_wind,
    start_in_air,
)

__all__ = ["SUITE", "OBSERVATION_KEY", "Environment", "Physics", "HazardLanding", "alhat",
           "alhat_analytic", "alhat_breezy", "alhat_windy"]

SUITE = containers.TaggedTasks()


class Environment(control.Environment):
    """dm_control's ``Environment``; with ``flat_observation`` its spec is the flattened one
    (``control.Environment`` returns a task's own spec unflattened, so spec and observations
    disagreed)."""

    def observation_spec(self):
        spec = super().observation_spec()
        if not self._flat_observation:
            return spec
        size = sum(int(np.prod(s.shape)) for s in spec.values())
        dtypes = {np.dtype(s.dtype) for s in spec.values()}
        dtype = dtypes.pop() if len(dtypes) == 1 else np.float64
        return collections.OrderedDict({control.FLAT_OBSERVATION_KEY: specs.Array(
            (size,), dtype, name=control.FLAT_OBSERVATION_KEY)})


class Physics(dm_mujoco.Physics):
    """dm_control ``Physics`` of the parafoil; steps through the flight model so that the
    aerodynamics and apparent mass act, with named accessors for the vehicle state."""

    flight: FlightModel

    @classmethod
    def from_task_config(cls, config: TaskConfig, params: ParafoilParams | None = None) -> Physics:
        params = params if params is not None else ParafoilParams()
        model = build_task_model(params, config)
        physics = cls.from_model(wrapper.MjModel(model))
        physics.flight = FlightModel(params, config.flight_config(), model=physics.model.ptr,
                                     data=physics.data.ptr)
        return physics

    def step(self, nstep: int = 1) -> None:
        self.flight.step(nstep)

    def copy(self, share_model: bool = False) -> Physics:
        """A copy of the state (dm_control's ``Physics.copy``) that flies on by itself, with
        the same flight model (parameters, coefficients, wind): for planners and MPC."""
        new = super().copy(share_model=share_model)
        new.flight = self.flight.clone(new.model.ptr, new.data.ptr)
        return new

    def forward(self) -> None:
        with callbacks.installed():
            super().forward()

    # named accessors (world frame: x, y horizontal, z up); the ids are looked up once per
    # model (dm_control's ``named`` indexing costs ~30 us a call, several calls per step)
    def _ids(self) -> tuple[int, int, int, int, int]:
        ids = self.__dict__.get("_cached_ids")
        if ids is None or ids[0] is not self.model.ptr:
            m = self.model.ptr
            ids = (m, int(m.joint(names.ROOT_JOINT).qposadr[0]),
                   int(m.joint(names.ROOT_JOINT).dofadr[0]), m.site(names.PAYLOAD_CM_SITE).id,
                   m.geom(names.PAYLOAD_GEOM).id, m.body(names.CANOPY).id)
            self.__dict__["_cached_ids"] = ids
        return ids[1:]

    def confluence_position(self) -> np.ndarray:
        """Position of the confluence point C [m]."""
        q = self._ids()[0]
        return self.data.ptr.qpos[q:q + 3].copy()

    def confluence_velocity(self) -> np.ndarray:
        """Velocity of C [m/s]."""
        v = self._ids()[1]
        return self.data.ptr.qvel[v:v + 3].copy()

    def payload_position(self) -> np.ndarray:
        """Payload centre of mass [m]."""
        return self.data.ptr.site_xpos[self._ids()[2]].copy()

    def payload_bottom(self) -> float:
        """Height of the payload's lowest point above the ground [m] (box corners)."""
        g = self._ids()[3]
        d = self.data.ptr
        # the lowest corner lies sum_k |R_zk| s_k below the centre (R = geom_xmat, s the half
        # sizes), written out on floats: numpy's per-call cost dominates a 3-vector product
        m = d.geom_xmat[g].tolist()
        sx, sy, sz = self.model.ptr.geom_size[g].tolist()
        return float(d.geom_xpos[g][2]) - (abs(m[6]) * sx + abs(m[7]) * sy + abs(m[8]) * sz)

    def canopy_rotation(self) -> np.ndarray:
        """Canopy axes (FLU) in the world, 3 x 3."""
        return self.data.ptr.xmat[self._ids()[4]].reshape(3, 3).copy()

    def canopy_euler(self) -> np.ndarray:
        """Canopy (roll, pitch, yaw) [rad], aircraft convention (yaw grows in right turns)."""
        return euler_frd(self.canopy_rotation())

    def heading(self) -> tuple[float, float]:
        """Unit horizontal heading of the canopy in the world."""
        return heading_vector(self.canopy_rotation())

    def brake_deflection(self) -> np.ndarray:
        """Actual (left, right) brake deflections."""
        return self.flight.brake_deflection


class HazardLanding(base.Task):
    """Land the payload clear of every ellipse hazard, seeing only the down-looking camera."""

    def __init__(self, config: TaskConfig, random=None):
        super().__init__(random=random)
        self.config = config
        self.weights = mask(config.image_size, config.mask_shape)
        self.measure = HazardMeasure(self.weights)
        self.stack = FrameStack(config.frame_stack)
        self.hazards = HazardField(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
        self.info: dict = {}
        self._camera = None
        self._analytic = AnalyticCamera(config.image_size, config.fovy,
                                        pitch_deg=config.camera_pitch)

    def seed(self, seed) -> None:
        """Re-seed the task's random state (hazard fields, initial states, randomisation)."""
        self._random = np.random.RandomState(seed)

    # -- specs ------------------------------------------------------------------------------
    def action_spec(self, physics):
        return specs.BoundedArray((2,), np.float64, 0.0, 1.0, name="brakes")

    def observation_spec(self, physics):
        rows, cols = self.config.image_size
        return collections.OrderedDict({OBSERVATION_KEY: specs.BoundedArray(
            (self.config.frame_stack, rows, cols), np.uint8, 0, 255, name=OBSERVATION_KEY)})

    # -- episode ----------------------------------------------------------------------------
    def initialize_episode(self, physics: Physics) -> None:
        cfg = self.config
        rng = self.random
        self.hazards = HazardField.sample(rng, cfg.n_hazards, cfg.world_half_extent,
                                          cfg.semi_axis_range)
        place_hazards(physics.model.ptr, cfg, self.hazards)
        state = sample_initial_state(physics.model.ptr, cfg, rng)
        aero = randomized_aero(ParafoilParams().aero, cfg.aero_randomization, rng)
        physics.flight.set_aero(aero)
        self.wind = sample_wind(cfg, rng, state["height"])
        start_in_air(state, cfg, self.wind)
        physics.flight.set_wind(self.wind)
        physics.flight.set_state(state["qpos"], state["qvel"], state["act"])
        self.initial_height = float(state["height"])
        self.steps = 0
        self.clipped_actions = 0
        self._prev_payload = physics.payload_position()
        self._prev_bottom = physics.payload_bottom()
        self.done = False
        self.stack.reset(self._frame(physics, physics.confluence_position(), physics.heading()))
        r_bar = self.measure(self.stack.latest)
        self.info = dict(outcome=None, r_bar=r_bar, shaping=0.0, penalty=0.0,
                         hazard_coverage=self.hazards.coverage(cfg.world_half_extent),
                         touchdown_position=None, touchdown_clearance=None,
                         clipped_actions=0, steps=0, time=0.0,
                         initial_height=self.initial_height, initial_heading=state["heading"],
                         wind_speed=self.wind.speed, wind_direction=self.wind.direction)
        self.aero = aero

    def before_step(self, action, physics: Physics) -> None:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"action must be (left, right) brakes, got shape {np.shape(action)}")
        # two floats: Python arithmetic, not numpy reductions (a few us each, every step)
        left, right = a.tolist()
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"action must be finite, got {[left, right]}")
        clipped = (min(max(left, 0.0), 1.0), min(max(right, 0.0), 1.0))
        if clipped != (left, right):
            self.clipped_actions += 1
        # the payload's position and lowest point at the start of the step were measured at
        # the end of the last one (after_step / initialize_episode): the state is unchanged
        physics.flight.set_brakes(*clipped)

    def after_step(self, physics: Physics) -> None:
        cfg = self.config
        self.steps += 1
        c = physics.confluence_position()
        rotation = physics.canopy_rotation()
        # the frame is written into the stack's newest slot, eq. 18's measure computed with it
        camera, scene = ((self._agent_camera(physics), physics.data.ptr)
                         if cfg.observation_backend == "camera" else (self._analytic, self.hazards))
        heading, h_bar = heading_vector(rotation), c[2] / self.initial_height
        frame = self.stack.advance()
        r_bar = camera.frame_measure(scene, c, heading, h_bar, cfg.eta, frame,
                                     self.stack.latest_address, self.measure)
        if self._show_edge(frame, c, heading, h_bar) and cfg.edge_in_reward:
            r_bar = self.measure(frame)
        shaping = logistic(r_bar, cfg.epsilon, cfg.logistic_scale, cfg.logistic_slope)
        penalty = 0.0
        outcome = None
        touchdown = clearance = None
        bottom, payload = physics.payload_bottom(), physics.payload_position()
        roll, pitch, _ = euler_frd(rotation)
        if bottom <= 0.0:
            # interpolate the crossing of the ground between the two control steps
            before = self._prev_bottom
            s = before / (before - bottom) if before > bottom else 1.0
            p = self._prev_payload + s * (payload - self._prev_payload)
            touchdown = (float(p[0]), float(p[1]))
            clearance = self.hazards.clearance(touchdown)
            if self.hazards.contains(np.array([touchdown]))[0]:
                outcome, shaping, penalty = "hazard_landing", 0.0, cfg.r_fail
            else:
                outcome = "safe_landing"
                penalty = (margin_penalty(clearance, cfg.touchdown_margin, cfg.r_fail)
                           + tailwind_charge(self.wind.mean_vector, heading,
                                             cfg.tailwind_penalty))
        elif max(abs(roll), abs(pitch)) > math.radians(cfg.flip_threshold):
            outcome, shaping, penalty = "flipped", 0.0, cfg.steering_penalty * cfg.r_fail
        elif max(abs(c[0]), abs(c[1])) > cfg.world_half_extent:
            outcome, shaping, penalty = "out_of_bounds", 0.0, cfg.steering_penalty * cfg.r_fail
        elif physics.data.time >= cfg.time_limit - 1e-9:
            outcome = "time_limit"
        self.done = outcome is not None and outcome != "time_limit"
        self._prev_payload, self._prev_bottom = payload, bottom
        self.info.update(outcome=outcome, r_bar=r_bar, shaping=shaping, penalty=penalty,
                         touchdown_position=touchdown, touchdown_clearance=clearance,
                         clipped_actions=self.clipped_actions, steps=self.steps,
                         time=float(physics.data.time))

    def _frame(self, physics: Physics, c: np.ndarray, heading) -> np.ndarray:
        """Eq. 16's frame from C at ``c`` [m] looking down with the unit ``heading``."""
        h_bar = c[2] / self.initial_height
        if self.config.observation_backend == "camera":
            hazard = self._agent_camera(physics).hazard_mask(physics.data.ptr, c, heading)
            frame = frame_from_mask(hazard, h_bar, self.config.eta)
        else:
            frame = self._analytic.frame(self.hazards, c, heading, h_bar, self.config.eta)
        self._show_edge(frame, c, heading, h_bar)
        return frame

    def _show_edge(self, frame: np.ndarray, c, heading, h_bar: float) -> bool:
        """With ``edge_visible``, write the ground beyond the world edge into ``frame`` as
        hazard (eq. 16's intensity); whether any pixel shows it."""
        cfg = self.config
        if not cfg.edge_visible:
            return False
        outside = outside_world(cfg.image_size, cfg.fovy, c, heading, cfg.world_half_extent,
                                cfg.camera_pitch)
        if outside is None or not outside.any():
            return False
        frame[outside] = frame_value(h_bar, cfg.eta)
        return True

    def _agent_camera(self, physics: Physics) -> MujocoCamera:
        """The rendered backend's camera of ``physics``'s model (made again for another)."""
        if self._camera is None or self._camera.model is not physics.model.ptr:
            if self._camera is not None:
                self._camera.close()
            self._camera = MujocoCamera(
                physics.model.ptr, self.config.image_size,
                physics.model.ptr.camera(names.AGENT_CAMERA).id,
                hazard_geom_range(physics.model.ptr, self.config), fovy_deg=self.config.fovy,
                pitch_deg=self.config.camera_pitch)
        return self._camera

    def get_observation(self, physics):
        return collections.OrderedDict({OBSERVATION_KEY: self.stack.observation()})

    def get_reward(self, physics) -> float:
        return float(self.info["shaping"] + self.info["penalty"])

    def get_termination(self, physics):
        return 0.0 if self.done else None


def _check_random(random):
    """``random`` as dm_control takes it: None, a seed or a ``numpy.random.RandomState``."""
    if random is None or isinstance(random, np.random.RandomState):
        return random
    if isinstance(random, numbers.Integral) and not isinstance(random, bool) and (
            0 <= random < 2 ** 32):
        return int(random)
    raise ValueError(f"task parameter random must be None, a seed (an integer in [0, 2**32)) "
                     f"or a numpy.random.RandomState, got {random!r}")


def _make(random, environment_kwargs, params=None, **task_kwargs):
    random = _check_random(random)
    config = TaskConfig.from_kwargs(**task_kwargs)
    physics = Physics.from_task_config(config, params)
    task = HazardLanding(config, random=random)
    kwargs = dict(environment_kwargs or {})
    kwargs.setdefault("time_limit", config.time_limit)
    return Environment(physics, task, control_timestep=config.control_timestep, **kwargs)


@SUITE.add("benchmark")
def alhat(random=None, environment_kwargs=None, **task_kwargs):
    """The paper's task (Table 1 defaults), MuJoCo-rendered camera frames."""
    return _make(random, environment_kwargs, **task_kwargs)


@SUITE.add("fast")
def alhat_analytic(random=None, environment_kwargs=None, **task_kwargs):
    """The same task with the analytic eq. 16 frames (no rendering)."""
    task_kwargs.setdefault("observation_backend", "analytic")
    return _make(random, environment_kwargs, **task_kwargs)


@SUITE.add("wind")
def alhat_breezy(random=None, environment_kwargs=None, **task_kwargs):
    """The task in the "breezy" condition (``TaskConfig.condition``): 0-3 m/s sheared mean
    wind from any direction, light turbulence, aerodynamic coefficients +-20 %."""
    task_kwargs.setdefault("condition", "breezy")
    return _make(random, environment_kwargs, **task_kwargs)


@SUITE.add("wind")
def alhat_windy(random=None, environment_kwargs=None, **task_kwargs):
    """The task in the "windy" condition: 0-5 m/s sheared mean wind from any direction,
    moderate turbulence, aerodynamic coefficients +-20 %."""
    task_kwargs.setdefault("condition", "windy")
    return _make(random, environment_kwargs, **task_kwargs)
