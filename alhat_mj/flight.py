"""The MuJoCo flight model: building, stepping and reading the 9-DOF parafoil.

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

What the passive callback adds (``_Dynamics.__call__``), at every integrator stage:
1. canopy aerodynamics at the aerodynamic centre (paper eqs. 7–8, ``aerodynamics``) and payload
   drag at the payload centre of mass, from air-relative velocities (steady wind);
2. apparent mass (PHYSICS.md sections 3–4): J^T A J is added to the joint-space inertia
   ``d.M`` and re-factorised, so the apparent-mass acceleration term is implicit, plus the
   Kirchhoff velocity terms and the transport term -A c of the Jacobian's rate of change;
3. the relative-yaw spring–damper at C (Slegers & Costello 2003), an internal couple about the
   canopy z-axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from . import callbacks, names
from .aerodynamics import canopy_force_moment, payload_drag, steady_munk_moment
from .apparent_mass import ApparentMass, kirchhoff_terms, of_params
from .params import ParafoilParams

__all__ = ["FlightConfig", "FlightModel", "SimulationDivergedError", "INTEGRATORS"]

INTEGRATORS = {"Euler": mujoco.mjtIntegrator.mjINT_EULER, "RK4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}


class SimulationDivergedError(RuntimeError):
    """The state became non-finite or MuJoCo flagged it as unstable."""


@dataclass(frozen=True)
class FlightConfig:
    """Simulation settings of the MuJoCo flight model (validated on construction).

    timestep:      physics step [s]; 0.02 s with RK4: the steady figures equal those at 2.5 ms to 1e-8 and a 40 s manoeuvring flight ends 0.13 m from its 2.5 ms twin
                   (tests/test_flight.py::test_timestep_convergence).
    integrator:    "RK4" (default), "Euler" or "implicitfast".
    wind:          steady wind velocity in the world frame (x, y, z up) [m/s].
    aerodynamics, apparent_mass, gravity, yaw_joint: switches for the energy and unit tests.
    scene:         build ``scene.xml`` (with a ground plane) instead of the bare parafoil.
    """

    timestep: float = 0.02
    integrator: str = "RK4"
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    aerodynamics: bool = True
    apparent_mass: bool = True
    gravity: bool = True
    yaw_joint: bool = True
    scene: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.timestep, (int, float)) and math.isfinite(self.timestep)
                and 0 < self.timestep <= 0.1):
            raise ValueError(f"FlightConfig.timestep must be in (0, 0.1] s, got {self.timestep!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"FlightConfig.integrator must be one of {sorted(INTEGRATORS)}, "
                             f"got {self.integrator!r}")
        wind = tuple(float(w) for w in self.wind)
        if len(wind) != 3 or not all(math.isfinite(w) for w in wind):
            raise ValueError(f"FlightConfig.wind must be three finite numbers [m/s], got {self.wind!r}")
        object.__setattr__(self, "wind", wind)


def build_model(params: ParafoilParams, config: FlightConfig) -> mujoco.MjModel:
    """Compile the MJCF with masses, geometry and brake lag taken from ``params``."""
    return callbacks.compile_spec(make_spec(params, config))


def make_spec(params: ParafoilParams, config: FlightConfig) -> mujoco.MjSpec:
    """The MJCF as an ``MjSpec`` with ``params`` applied (callers may add to it, e.g. the
    hazards of the landing task, before compiling with ``callbacks.compile_spec``)."""
    spec = mujoco.MjSpec.from_file(str(names.SCENE_XML if config.scene else names.PARAFOIL_XML))
    canopy = spec.body(names.CANOPY)
    canopy.mass = params.canopy_mass
    canopy.ipos = [0.0, 0.0, params.canopy_height]
    canopy.inertia = list(params.canopy_inertia)
    payload = spec.body(names.PAYLOAD)
    payload.mass = params.payload_mass
    payload.ipos = [0.0, 0.0, -params.payload_depth]
    payload.inertia = list(params.payload_inertia)
    spec.site(names.CANOPY_AC_SITE).pos = [0.0, 0.0, params.canopy_height]
    spec.site(names.PAYLOAD_CM_SITE).pos = [0.0, 0.0, -params.payload_depth]
    spec.geom(names.PAYLOAD_GEOM).pos = [0.0, 0.0, -params.payload_depth]
    spec.geom(names.CANOPY_GEOM).pos = [0.0, 0.0, params.canopy_height]
    for name in (names.BRAKE_LEFT, names.BRAKE_RIGHT):
        act = spec.actuator(name)
        prm = list(act.dynprm)
        prm[0] = params.brake_time_constant
        act.dynprm = prm
        # first-order lag: RK4 integrates "filter" to 1e-7 over one time constant, while its
        # "filterexact" lags half a step; for Euler-type integrators "filterexact" is exact
        act.dyntype = (mujoco.mjtDyn.mjDYN_FILTER if config.integrator == "RK4"
                       else mujoco.mjtDyn.mjDYN_FILTEREXACT)
    spec.option.timestep = config.timestep
    spec.option.integrator = INTEGRATORS[config.integrator]
    spec.option.gravity = [0.0, 0.0, -params.gravity if config.gravity else 0.0]
    spec.option.density = 0.0
    spec.option.viscosity = 0.0
    return spec


class _Dynamics:
    """The passive-callback handler of one ``MjData`` (see the module docstring).

    Hand-written scalar arithmetic on Python floats throughout: this runs 4 times per RK4 step.
    """

    def __init__(self, model: mujoco.MjModel, params: ParafoilParams, config: FlightConfig):
        self.params = params
        self.config = config
        self.am: ApparentMass = of_params(params)
        self.h = params.canopy_height
        self.d_pl = params.payload_depth
        self.canopy_id = model.body(names.CANOPY).id
        self.act_left = model.actuator(names.BRAKE_LEFT).actadr[0]
        self.act_right = model.actuator(names.BRAKE_RIGHT).actadr[0]
        self.qpos_ball = model.joint(names.CONFLUENCE_JOINT).qposadr[0]
        if model.joint(names.ROOT_JOINT).dofadr[0] != 0 or model.joint(names.CONFLUENCE_JOINT).dofadr[0] != 6:
            raise RuntimeError("unexpected DOF layout: the free joint must own DOFs 0-5, the ball 6-8")
        # Lower-triangular CSR positions of the free joint's 6x6 block in d.M, in row-major
        # lower-triangle order (i, j <= i).
        idx = []
        for i in range(6):
            cols = list(model.M_colind[model.M_rowadr[i]:model.M_rowadr[i] + model.M_rownnz[i]])
            for j in range(i + 1):
                idx.append(model.M_rowadr[i] + cols.index(j))
        self.m_pos = [int(k) for k in idx]
        self.last_m0 = math.nan   # d.M[first] after our addition: a stage that did not rebuild M
        self.bh = -self.am.B * self.h
        self.ah = self.am.A * self.h
        self.rot_diag = (self.am.P + self.am.B * self.h ** 2, self.am.Q + self.am.A * self.h ** 2,
                         self.am.R)
        self.d = None
        self.wind = config.wind
        self.steady_munk = config.aerodynamics and config.apparent_mass

    def bind(self, d: mujoco.MjData) -> None:
        """Keep views of the arrays of ``d`` the handler reads and writes (they never move)."""
        self.d = d
        self._qvel = memoryview(d.qvel)
        ball = self.qpos_ball
        self._qball = memoryview(d.qpos[ball:ball + 4])
        self._xmat = memoryview(d.xmat[self.canopy_id])
        self._act = memoryview(d.act)
        self._qfrc = memoryview(d.qfrc_passive)
        self._M = memoryview(d.M)

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        if d is not self.d:
            self.bind(d)
        cfg = self.config
        am = self.am
        h = self.h
        vx, vy, vz, wx, wy, wz, bx, by, bz = self._qvel.tolist()
        R = self._xmat.tolist()   # canopy axes in world, row-major: w = R p
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
        ex, ey, ez = self.wind
        ax, ay, az = vx - ex, vy - ey, vz - ez
        # air-relative velocity of C in canopy axes: R^T (v_C - wind)
        cx = r00 * ax + r10 * ay + r20 * az
        cy = r01 * ax + r11 * ay + r21 * az
        cz = r02 * ax + r12 * ay + r22 * az
        if not math.isfinite(cx + cy + cz + wx + wy + wz + bx + by + bz):
            raise SimulationDivergedError(
                f"non-finite velocity at t={d.time:.3f} s: qvel={d.qvel.tolist()}")
        # canopy aerodynamic centre: v_P = v_C + omega x r_P, r_P = (0, 0, h)   [P axes]
        px, py, pz = cx + h * wy, cy - h * wx, cz
        fx = fy = fz = mx = my = mz = 0.0
        if cfg.aerodynamics:
            act = self._act.tolist()
            (f1, f2, f3), (m1, m2, m3) = canopy_force_moment(
                (px, -py, -pz), (wx, -wy, -wz), act[self.act_left], act[self.act_right],
                self.params)   # FRD in, FRD out
            if self.steady_munk:
                k1, k2, k3 = steady_munk_moment((px, -py, -pz), am.mass)
                m1, m2, m3 = m1 - k1, m2 - k2, m3 - k3
            fx, fy, fz, mx, my, mz = f1, -f2, -f3, m1, -m2, -m3
        if cfg.apparent_mass:
            (k1, k2, k3), (n1, n2, n3) = kirchhoff_terms((px, py, pz), (wx, wy, wz), am)
            # transport term -M_F c, c = -omega x v_C (PHYSICS.md section 4)
            fx += k1 + am.A * (wy * cz - wz * cy)
            fy += k2 + am.B * (wz * cx - wx * cz)
            fz += k3 + am.C * (wx * cy - wy * cx)
            mx += n1
            my += n2
            mz += n3
            self._add_inertia(m, d, R)

        # payload: attitude relative to the canopy from the ball joint's quaternion
        qw, qx, qy, qz = self._qball.tolist()
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw * n, qx * n, qy * n, qz * n
        # S = payload axes in canopy axes (p = S b)
        s00 = 1 - 2 * (qy * qy + qz * qz); s01 = 2 * (qx * qy - qw * qz); s02 = 2 * (qx * qz + qw * qy)
        s10 = 2 * (qx * qy + qw * qz); s11 = 1 - 2 * (qx * qx + qz * qz); s12 = 2 * (qy * qz - qw * qx)
        s20 = 2 * (qx * qz - qw * qy); s21 = 2 * (qy * qz + qw * qx); s22 = 1 - 2 * (qx * qx + qy * qy)
        # payload rate in B: S^T omega_P + omega_rel
        ox = s00 * wx + s10 * wy + s20 * wz + bx
        oy = s01 * wx + s11 * wy + s21 * wz + by
        dp = self.d_pl
        gx = gy = gz = 0.0     # payload force at its CoM [B axes]
        if cfg.aerodynamics:
            # payload CoM air velocity in B: S^T v_C + omega_B x r_B, r_B = (0, 0, -d)
            gx, gy, gz = payload_drag((s00 * cx + s10 * cy + s20 * cz - dp * oy,
                                       s01 * cx + s11 * cy + s21 * cz + dp * ox,
                                       s02 * cx + s12 * cy + s22 * cz), self.params)
        # moment of the payload force about C [B axes]: r_B x F = (d Fy, -d Fx, 0)
        tbx, tby = dp * gy, -dp * gx
        # relative-yaw spring-damper: twist psi of B about the canopy z-axis, rate
        # (omega_B - omega_P) . z_P = (S omega_rel)_z; moment -(K psi + C psi_dot) z_P on B
        b0, b1, b2 = tbx, tby, 0.0
        if cfg.yaw_joint:
            psi = 2.0 * math.atan2(qz, qw)
            if psi > math.pi:
                psi -= 2.0 * math.pi
            elif psi < -math.pi:
                psi += 2.0 * math.pi
            psi_dot = s20 * bx + s21 * by + s22 * bz
            k = -(self.params.yaw_stiffness * psi + self.params.yaw_damping * psi_dot)
            b0 += k * s20
            b1 += k * s21
            b2 += k * s22
        # payload force and moment about C in canopy axes; total force on the free joint
        Fx = fx + s00 * gx + s01 * gy + s02 * gz
        Fy = fy + s10 * gx + s11 * gy + s12 * gz
        Fz = fz + s20 * gx + s21 * gy + s22 * gz
        # generalised forces: free joint translation (world), rotation (P), ball (B);
        # r_P x F_canopy = (-h Fy, h Fx, 0)
        qf = self._qfrc
        qf[0] += r00 * Fx + r01 * Fy + r02 * Fz
        qf[1] += r10 * Fx + r11 * Fy + r12 * Fz
        qf[2] += r20 * Fx + r21 * Fy + r22 * Fz
        qf[3] += mx - h * fy + s00 * tbx + s01 * tby
        qf[4] += my + h * fx + s10 * tbx + s11 * tby
        qf[5] += mz + s20 * tbx + s21 * tby
        qf[6] += b0
        qf[7] += b1
        qf[8] += b2

    def _add_inertia(self, m: mujoco.MjModel, d: mujoco.MjData, R) -> None:
        """Add J^T A J of the canopy apparent-mass point to d.M and re-factorise.

        With J = [[R^T, -[r]x], [0, I]] in canopy axes (r = (0, 0, h)) and A = diag(M_F, I_F):
        translation block R M_F R^T, coupling R (-M_F [r]x), rotation block
        diag(P + B h^2, Q + A h^2, R).  Skipped when d.M still holds our addition (a stage
        that re-ran the passive forces without rebuilding M would otherwise add A twice).
        """
        M = self._M
        i = self.m_pos
        if M[i[0]] == self.last_m0:
            return
        am = self.am
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
        A, B, C = am.A, am.B, am.C
        # translation block, lower triangle (0,0) (1,0) (1,1) (2,0) (2,1) (2,2)
        M[i[0]] += A * r00 * r00 + B * r01 * r01 + C * r02 * r02
        M[i[1]] += A * r10 * r00 + B * r11 * r01 + C * r12 * r02
        M[i[2]] += A * r10 * r10 + B * r11 * r11 + C * r12 * r12
        M[i[3]] += A * r20 * r00 + B * r21 * r01 + C * r22 * r02
        M[i[4]] += A * r20 * r10 + B * r21 * r11 + C * r22 * r12
        M[i[5]] += A * r20 * r20 + B * r21 * r21 + C * r22 * r22
        # coupling, rows = rotation DOF c, columns = translation DOF j: (R K)[j][c] with
        # K = -M_F [r]x: column c=0 is R[:,1] (-B h), c=1 is R[:,0] (A h), c=2 is zero
        bh, ah = self.bh, self.ah
        M[i[6]] += r01 * bh
        M[i[7]] += r11 * bh
        M[i[8]] += r21 * bh
        M[i[10]] += r00 * ah
        M[i[11]] += r10 * ah
        M[i[12]] += r20 * ah
        # rotation block: diag(P + B h^2, Q + A h^2, R), constant
        M[i[9]] += self.rot_diag[0]
        M[i[14]] += self.rot_diag[1]
        M[i[20]] += self.rot_diag[2]
        self.last_m0 = M[i[0]]
        mujoco.mj_factorM(m, d)


class FlightModel:
    """The MuJoCo parafoil–payload model with aerodynamics and apparent mass.

    Example::

        sim = FlightModel()            # Snowflake preset, RK4 at 10 ms, trim state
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
        self._dynamics = _Dynamics(self.model, self.params, self.config)
        self._dynamics.bind(self.data)
        callbacks.register(self.data, self._dynamics)
        m = self.model
        self._canopy = m.body(names.CANOPY).id
        self._payload = m.body(names.PAYLOAD).id
        self._ctrl = (m.actuator(names.BRAKE_LEFT).id, m.actuator(names.BRAKE_RIGHT).id)
        self._act = (m.actuator(names.BRAKE_LEFT).actadr[0], m.actuator(names.BRAKE_RIGHT).actadr[0])
        self._ac_site = m.site(names.CANOPY_AC_SITE).id
        self._pl_site = m.site(names.PAYLOAD_CM_SITE).id
        self._ball_qpos = m.joint(names.CONFLUENCE_JOINT).qposadr[0]
        self.reset()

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

    def close(self) -> None:
        """Stop routing MuJoCo callbacks of this model's data to it."""
        callbacks.unregister(self.data)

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
        """Advance ``n`` physics steps; raise ``SimulationDivergedError`` on divergence."""
        m, d = self.model, self.data
        t0 = d.time
        warn0 = [d.warning[i].number for i in range(mujoco.mjtWarning.mjNWARNING)]
        with callbacks.installed():
            for _ in range(n):
                mujoco.mj_step(m, d)
        warn1 = [d.warning[i].number for i in range(mujoco.mjtWarning.mjNWARNING)]
        if warn1 != warn0:
            raise SimulationDivergedError(
                "; ".join(_describe_warning(i, int(d.warning[i].lastinfo))
                          for i in range(len(warn0)) if warn1[i] != warn0[i])
                + f", while stepping from t={t0:.3f} s (MuJoCo reset the state: it is no "
                  f"longer valid)")
        s = float(d.qpos.sum() + d.qvel.sum())
        if not math.isfinite(s):
            raise SimulationDivergedError(
                f"non-finite state at t={d.time:.3f} s: qpos={d.qpos.tolist()}, "
                f"qvel={d.qvel.tolist()}")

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
        v = self.data.qvel[0:3] - np.asarray(self.config.wind)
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
        for body, mass, inertia, site in ((self._canopy, p.canopy_mass, p.canopy_inertia, self._ac_site),
                                          (self._payload, p.payload_mass, p.payload_inertia, self._pl_site)):
            mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_SITE, site, vel, 1)
            w, v = vel[:3], vel[3:]
            energy += 0.5 * mass * float(v @ v) + 0.5 * float(np.sum(np.asarray(inertia) * w * w))
        if self.config.apparent_mass:
            mujoco.mj_objectVelocity(self.model, d, mujoco.mjtObj.mjOBJ_SITE, self._ac_site, vel, 1)
            w = vel[:3]
            v = vel[3:] - self.canopy_rotation.T @ np.asarray(self.config.wind)
            energy += 0.5 * float(np.sum(np.asarray(am.mass) * v * v))
            energy += 0.5 * float(np.sum(np.asarray(am.inertia) * w * w))
        return energy


#: what each degree of freedom is (qvel index), for error messages
DOF_LABELS = ("velocity of C, world x [m/s]", "velocity of C, world y [m/s]",
              "velocity of C, world z [m/s]", "canopy rate about its x [rad/s]",
              "canopy rate about its y [rad/s]", "canopy rate about its z [rad/s]",
              "payload relative rate about its x [rad/s]",
              "payload relative rate about its y [rad/s]",
              "payload relative rate about its z [rad/s]")
QPOS_LABELS = ("position of C, world x [m]", "position of C, world y [m]",
               "position of C, world z [m]") + tuple(f"canopy quaternion [{i}]" for i in range(4)) \
    + tuple(f"payload quaternion [{i}]" for i in range(4))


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
    t = FLIP @ rot_flu_to_world @ FLIP     # body FRD -> NED
    roll = math.atan2(t[2, 1], t[2, 2])
    pitch = -math.asin(max(-1.0, min(1.0, t[2, 0])))
    yaw = math.atan2(t[1, 0], t[0, 0])
    return np.array([roll, pitch, yaw])
