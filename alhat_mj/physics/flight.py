"""The MuJoCo flight model: stepping and reading the 9-DOF parafoil.

Frames and units
----------------
* World W: MuJoCo's, x and y horizontal, z up [m].  Right turn = clockwise seen from above =
  negative rate about world z.
* Canopy frame P and payload frame B: MuJoCo body axes x forward, y left, z up (FLU).  Both
  body origins sit at the confluence point C (the free joint's and the ball joint's origin).
* The aerodynamic functions use the aircraft convention x forward, y right, z down (FRD):
  ``frd = (x, -y, -z)`` of an FLU vector (a rotation of pi about x, so it maps forces, moments
  and rates alike and leaves diagonal tensors unchanged).
* Generalised coordinates (MuJoCo): qvel[0:3] velocity of C in W [m/s]; qvel[3:6] canopy rate
  in P [rad/s]; qvel[6:9] payload rate relative to the canopy, in B [rad/s].

What the passive callback adds to MuJoCo's own dynamics: ``alhat_mj.physics.dynamics``; the
model's construction: ``alhat_mj.physics.model``.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from . import callbacks, names
from .dynamics import PassiveDynamics
from .model import FlightConfig, SimulationDivergedError, build_model
from .params import ParafoilParams

__all__ = ["FlightModel", "euler_frd", "FLIP"]


class FlightModel:
    """The MuJoCo parafoil–payload model with aerodynamics and apparent mass.

    Example::

        sim = FlightModel()            # Snowflake preset, RK4 at 20 ms, trim state
        sim.set_brakes(0.0, 0.5)       # commanded deflections in [0, 1]
        sim.step(100)                  # 1 s of flight
        sim.confluence_position        # [m], world frame
    """

    def __init__(self, params: ParafoilParams | None = None, config: FlightConfig | None = None,
                 model: mujoco.MjModel | None = None, data: mujoco.MjData | None = None):
        """``model`` (and ``data``) may be given when they were compiled from
        ``make_spec(params, config)`` with additions (the landing task's hazards)."""
        self.params = params if params is not None else ParafoilParams()
        self.config = config if config is not None else FlightConfig()
        if not isinstance(self.params, ParafoilParams):
            raise ValueError(f"params must be a ParafoilParams, got {type(self.params).__name__}")
        if not isinstance(self.config, FlightConfig):
            raise ValueError(f"config must be a FlightConfig, got {type(self.config).__name__}")
        self.model = model if model is not None else build_model(self.params, self.config)
        self.data = data if data is not None else mujoco.MjData(self.model)
        self._dynamics = PassiveDynamics(self.model, self.params, self.config)
        self._dynamics.bind(self.data)
        self._native = None
        if resolve_callback(self.config.callback) == "native":
            from .native import NativeDynamics
            self._native = NativeDynamics(self._dynamics, self.model)
            self._native.bind(self.data)
        callbacks.register(self.data, self._native or self._dynamics)
        m = self.model
        self._canopy = m.body(names.CANOPY).id
        self._payload = m.body(names.PAYLOAD).id
        self._ctrl = (m.actuator(names.BRAKE_LEFT).id, m.actuator(names.BRAKE_RIGHT).id)
        self._act = (
            m.actuator(names.BRAKE_LEFT).actadr[0],
            m.actuator(names.BRAKE_RIGHT).actadr[0],
        )
        self._ac_site = m.site(names.CANOPY_AC_SITE).id
        self._pl_site = m.site(names.PAYLOAD_CM_SITE).id
        self._ball_qpos = m.joint(names.CONFLUENCE_JOINT).qposadr[0]
        self._warnings = [self.data.warning[i] for i in range(mujoco.mjtWarning.mjNWARNING)]
        self._saved = np.empty(mujoco.mj_stateSize(m, _STATE))
        self.reset()

    def clone(self, model: mujoco.MjModel, data: mujoco.MjData) -> FlightModel:
        """A flight model of the same parameters (randomised coefficients included),
        configuration and wind that flies ``data`` — a copy of this model's state, such as
        dm_control's ``physics.copy()`` makes — from that state (it is not reset)."""
        qpos, qvel, act, time = (data.qpos.copy(), data.qvel.copy(), data.act.copy(), data.time)
        ctrl = data.ctrl.copy()
        new = FlightModel(self.params, self.config, model=model, data=data)
        new.set_wind(self.wind)
        data.qpos[:], data.qvel[:], data.act[:], data.ctrl[:] = qpos, qvel, act, ctrl
        data.time = time
        new._forward()
        return new

    # -- life cycle -------------------------------------------------------------------------
    def reset(self, keyframe: str | None = names.TRIM_KEY, altitude: float | None = None) -> None:
        """Reset to ``keyframe`` (default: the trim state) or to ``qpos0`` if None.

        ``altitude`` [m] overrides the height of the confluence point.
        """
        m, d = self.model, self.data
        if keyframe is None:
            mujoco.mj_resetData(m, d)
        else:
            try:
                key = m.key(keyframe).id
            except KeyError:
                raise ValueError(f"keyframe {keyframe!r} not found in the model") from None
            mujoco.mj_resetDataKeyframe(m, d, key)
        if altitude is not None:
            if not (math.isfinite(altitude) and altitude > 0):
                raise ValueError(f"altitude must be finite and > 0 m, got {altitude!r}")
            d.qpos[2] = altitude
        self._forward()

    def set_aero(self, aero) -> None:
        """Replace the aerodynamic coefficients (e.g. per-episode randomisation); masses and
        geometry stay those the model was built with."""
        self.params = self.params.replace(aero=aero)
        self._dynamics.params = self.params
        if self._native is not None:
            self._native.set_aero(aero)

    @property
    def wind(self):
        """The wind the model flies in (``alhat_mj.physics.wind.WindField``)."""
        return self._dynamics.wind

    def set_wind(self, wind) -> None:
        """Fly in ``wind`` (a ``WindField``, e.g. a new one per episode) from now on."""
        from .wind import WindField
        if not isinstance(wind, WindField):
            raise ValueError(f"wind must be a WindField, got {type(wind).__name__}")
        self._dynamics.set_wind(wind)
        if self._native is not None:
            self._native.set_wind(wind)

    def wind_at(self, point: np.ndarray) -> np.ndarray:
        """The wind at a world ``point`` [m] now, world frame [m/s]."""
        return np.asarray(self.wind.velocity(self.time, float(point[2])))

    def set_state(self, qpos, qvel, act=None, time: float = 0.0) -> None:
        """Set the full state and recompute the derived quantities (mj_forward)."""
        d = self.data
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        if act is not None:
            d.act[:] = act
        d.ctrl[:] = 0.0
        d.time = time
        self._forward()

    @property
    def callback(self) -> str:
        """The implementation of the passive callback that runs: "native" or "python"."""
        return "python" if self._native is None else "native"

    def close(self) -> None:
        """Stop routing MuJoCo callbacks of this model's data to it."""
        callbacks.unregister(self.data)
        if self._native is not None:
            self._native.release(self.data)

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    # -- stepping ---------------------------------------------------------------------------
    def set_brakes(self, left: float, right: float) -> None:
        """Command brake deflections in [0, 1]; values outside are clipped by the actuator
        range, non-finite values raise ``ValueError``."""
        left, right = float(left), float(right)
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"brake commands must be finite, got left={left!r}, right={right!r}")
        self.data.ctrl[self._ctrl[0]] = left
        self.data.ctrl[self._ctrl[1]] = right

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps; raise ``SimulationDivergedError`` on divergence, naming
        the first step that diverged (MuJoCo resets the state there and goes on)."""
        m, d = self.model, self.data
        warnings = self._warnings
        if sum(w.number for w in warnings):      # left by an earlier divergence: start afresh
            for w in warnings:
                w.number = 0
        t_end = d.time + (n - 0.5) * m.opt.timestep
        mujoco.mj_getState(m, d, self._saved, _STATE)
        with callbacks.installed():
            mujoco.mj_step(m, d, nstep=n)
            if d.time < t_end or sum(w.number for w in warnings):
                self._replay_divergence(n)
    def _replay_divergence(self, n: int) -> None:
        """Fly the last ``step(n)`` again one step at a time from its saved state, stop at the
        step that warns, and raise with its time and what MuJoCo found."""
        m, d = self.model, self.data
        mujoco.mj_setState(m, d, self._saved, _STATE)
        for w in self._warnings:
            w.number = 0
        for _ in range(n):
            t0 = d.time
            mujoco.mj_step(m, d)
            fired = [i for i, w in enumerate(self._warnings) if w.number]
            if fired:
                raise SimulationDivergedError(
                    "; ".join(_describe_warning(i, int(d.warning[i].lastinfo)) for i in fired)
                    + f", in the step from t={t0:.3f} s (MuJoCo reset the state: it is no "
                    f"longer valid)")
        raise SimulationDivergedError(f"MuJoCo reset the state while stepping from "
                                      f"t={self._saved[0]:.3f} s")

    def _forward(self) -> None:
        with callbacks.installed():
            mujoco.mj_forward(self.model, self.data)

    # -- named accessors (world frame W unless said otherwise) ------------------------------
    @property
    def time(self) -> float:
        """Simulation time [s]."""
        return float(self.data.time)

    @property
    def confluence_position(self) -> np.ndarray:
        """Position of C in W [m]."""
        return self.data.qpos[0:3].copy()

    @property
    def confluence_velocity(self) -> np.ndarray:
        """Velocity of C in W [m/s]."""
        return self.data.qvel[0:3].copy()

    @property
    def payload_position(self) -> np.ndarray:
        """Payload centre of mass in W [m]."""
        return self.data.site_xpos[self._pl_site].copy()

    @property
    def canopy_position(self) -> np.ndarray:
        """Canopy aerodynamic centre in W [m]."""
        return self.data.site_xpos[self._ac_site].copy()

    @property
    def canopy_rotation(self) -> np.ndarray:
        """Canopy axes (FLU) in W as a 3x3 matrix: w = R p."""
        return self.data.xmat[self._canopy].reshape(3, 3).copy()

    @property
    def payload_rotation(self) -> np.ndarray:
        """Payload axes (FLU) in W as a 3x3 matrix."""
        return self.data.xmat[self._payload].reshape(3, 3).copy()

    @property
    def canopy_rate(self) -> np.ndarray:
        """Canopy angular rate in canopy FLU axes [rad/s]."""
        return self.data.qvel[3:6].copy()

    @property
    def brake_command(self) -> np.ndarray:
        """Commanded (left, right) deflections as clipped by the actuator range."""
        lo, hi = 0.0, 1.0
        return np.clip(self.data.ctrl[list(self._ctrl)], lo, hi)

    @property
    def brake_deflection(self) -> np.ndarray:
        """Actual (left, right) deflections, the first-order lagged actuator states."""
        return self.data.act[list(self._act)].copy()

    def canopy_euler(self) -> np.ndarray:
        """Canopy (roll, pitch, yaw) [rad] in the aircraft convention (3-2-1 Euler angles of
        the FRD canopy axes relative to north-east-down with north = world x, east = -world y).
        Yaw grows in a right (clockwise) turn."""
        return euler_frd(self.canopy_rotation)

    def payload_euler(self) -> np.ndarray:
        """Payload (roll, pitch, yaw) [rad], as ``canopy_euler``."""
        return euler_frd(self.payload_rotation)

    def canopy_air_velocity(self) -> np.ndarray:
        """Air-relative velocity of the canopy aerodynamic centre in canopy FRD axes [m/s]."""
        R = self.canopy_rotation
        v = self.data.qvel[0:3] - self.wind_at(self.canopy_position)
        w = self.data.qvel[3:6]
        v_p = R.T @ v + np.cross(w, [0.0, 0.0, self.params.canopy_height])
        return v_p * np.array([1.0, -1.0, -1.0])

    def angle_of_attack(self) -> float:
        """Canopy angle of attack atan2(w, u) [rad] (FRD axes, air-relative)."""
        u, _, w = self.canopy_air_velocity()
        return math.atan2(w, u)

    def kinetic_energy(self) -> float:
        """Kinetic energy of canopy, payload and the apparent (air) mass [J].

        Rigid bodies: 1/2 m |v_cm|^2 + 1/2 omega^T I omega; apparent mass: 1/2 v^T M_F v +
        1/2 omega^T I_F omega at the canopy apparent-mass point (air-relative)."""
        d, p = self.data, self.params
        am = self._dynamics.am
        energy = 0.0
        vel = np.zeros(6)
        for mass, inertia, site in (
            (p.canopy_mass, p.canopy_inertia, self._ac_site),
            (p.payload_mass, p.payload_inertia, self._pl_site),
        ):
            mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_SITE, site, vel, 1)
            w, v = vel[:3], vel[3:]
            energy += 0.5 * mass * float(v @ v) + 0.5 * float(np.sum(np.asarray(inertia) * w * w))
        if self.config.apparent_mass:
            mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_SITE, self._ac_site, vel, 1)
            w = vel[:3]
            v = vel[3:] - self.canopy_rotation.T @ self.wind_at(self.canopy_position)
            energy += 0.5 * float(np.sum(np.asarray(am.mass) * v * v))
            energy += 0.5 * float(np.sum(np.asarray(am.inertia) * w * w))
        return energy


#: what each degree of freedom is (qvel index), for error messages
DOF_LABELS = (
    "velocity of C, world x [m/s]",
    "velocity of C, world y [m/s]",
    "velocity of C, world z [m/s]",
    "canopy rate about its x [rad/s]",
    "canopy rate about its y [rad/s]",
    "canopy rate about its z [rad/s]",
    "payload relative rate about its x [rad/s]",
    "payload relative rate about its y [rad/s]",
    "payload relative rate about its z [rad/s]",
)
QPOS_LABELS = (
    ("position of C, world x [m]", "position of C, world y [m]", "position of C, world z [m]")
    + tuple(f"canopy quaternion [{i}]" for i in range(4))
    + tuple(f"payload quaternion [{i}]" for i in range(4))
)


_notice_given = False


def resolve_callback(choice: str) -> str:
    """"native" or "python" for ``FlightConfig.callback`` ``choice`` (see there); "native"
    where it cannot be built is a RuntimeError saying why."""
    import os
    import sys

    global _notice_given
    if choice == "auto":
        choice = os.environ.get("ALHAT_CALLBACK", "auto").strip().lower() or "auto"
        if choice not in ("auto", "native", "python"):
            raise ValueError(f"ALHAT_CALLBACK must be native, python or auto, got {choice!r}")
    if choice == "python":
        return choice
    from .native import available
    ok, why = available()
    if ok:
        return "native"
    if choice == "native":
        raise RuntimeError(f"FlightConfig.callback 'native': the compiled callback cannot be "
                           f"built here ({why})")
    if not _notice_given:
        print(f"alhat_mj: the flight model runs its Python callback (the compiled one cannot "
              f"be built: {why})", file=sys.stderr)
        _notice_given = True
    return "python"


#: the state ``step`` saves before a batch of steps, to replay a divergence exactly
_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def _describe_warning(kind: int, info: int) -> str:
    name = mujoco.mjtWarning(kind).name
    if name in ("mjWARN_BADQVEL", "mjWARN_BADQACC") and 0 <= info < len(DOF_LABELS):
        what = "qvel" if name == "mjWARN_BADQVEL" else "qacc"
        return f"MuJoCo warned {name}: non-finite or huge {what}[{info}], {DOF_LABELS[info]}"
    if name == "mjWARN_BADQPOS" and 0 <= info < len(QPOS_LABELS):
        return f"MuJoCo warned {name}: non-finite or huge qpos[{info}], {QPOS_LABELS[info]}"
    return f"MuJoCo warned {name} (info {info})"


#: FLU (MuJoCo) <-> FRD / ENU-like world <-> NED: both are a rotation of pi about x
FLIP = np.diag([1.0, -1.0, -1.0])


def euler_frd(rot_flu_to_world: np.ndarray) -> np.ndarray:
    """3-2-1 Euler angles (roll, pitch, yaw) [rad] of a body, aircraft convention.

    ``rot_flu_to_world`` maps body FLU axes to the MuJoCo world W.  The aircraft rotation is
    T = FLIP R FLIP (FRD body to NED), and paper eq. 5's T_I^P is its transpose.
    """
    # T = FLIP R FLIP with FLIP = diag(1, -1, -1): T_ij = F_i R_ij F_j, read element-wise (the
    # same numbers as the matrix products, which only flip signs, without their cost per step)
    r = rot_flu_to_world
    roll = math.atan2(float(r[2, 1]), float(r[2, 2]))          # T_21 = R_21, T_22 = R_22
    pitch = -math.asin(max(-1.0, min(1.0, -float(r[2, 0]))))   # T_20 = -R_20
    yaw = math.atan2(-float(r[1, 0]), float(r[0, 0]))          # T_10 = -R_10, T_00 = R_00
    return np.array([roll, pitch, yaw])
