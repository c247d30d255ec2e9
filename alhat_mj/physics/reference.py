"""An independent reference implementation of the 9-DOF dynamics (paper eqs. 3–9), in numpy.

It shares only the parameter object and the aerodynamic / apparent-mass coefficient functions
with the MuJoCo model; frames, kinematics, the coupling of the two bodies and the integration
are written again, straight from the paper, so that an error in the MuJoCo coupling (frames,
signs, the apparent-mass terms) shows up as a disagreement between the two engines.

Frames and units
----------------
* Inertial frame I: north-east-down (NED) [m]; ``x_C`` and ``v_C`` are the position and velocity
  of the confluence point C in I.  (MuJoCo's world is x, y horizontal, z up: NED = (x, -y, -z)
  of it, a rotation of pi about x.)
* Canopy frame P and payload frame B: FRD body axes, Euler angles Psi = (phi, theta, psi)
  (3-2-1) with respect to I, body rates omega [rad/s] in body axes.
* r_CP = (0, 0, -h): canopy centre of mass / aerodynamic centre / apparent-mass point from C;
  r_CB = (0, 0, d): payload centre of mass from C [m, body axes].

Equations
---------
Kinematics: paper eq. 3 (x_C' = v_C, Psi' = E(phi, theta) omega), eq. 5 (T_I^P), eq. 9.
Dynamics: paper eq. 4, the 12 x 12 linear system in (v_C', omega_P', omega_B', F_C), with the
right-hand sides of eq. 6 completed as follows (documented deviations):

* B1 gains + M_F (omega_P x v_P): the apparent mass multiplies the body-axis derivative of the
  air-relative velocity (Kirchhoff / Lissaman & Brown), not the inertial acceleration.  Without
  it the apparent-mass terms do work on the system (the energy test catches that).
* B2 uses the full Kirchhoff moment -omega x (I_F omega) - v_P x (M_F v_P) and the aerodynamic
  moment adds the steady Munk term back (``aerodynamics.steady_munk_moment``), so in flight the
  net steady Munk moment is zero, as in the paper's B2.
* B2 and B4 carry the relative-yaw spring-damper at C (Slegers & Costello 2003), which the
  paper's eq. 6 does not list.
* Brakes follow the same first-order lag as the MuJoCo actuators, delta' = (u - delta)/tau.

Integration: classic fixed-step RK4 on the 20-element state
(x_C, v_C, Psi_P, omega_P, Psi_B, omega_B, delta_L, delta_R).
"""

from __future__ import annotations

import math

import numpy as np

from .aerodynamics import canopy_force_moment, payload_drag, steady_munk_moment
from .apparent_mass import kirchhoff_terms, of_params
from .flight import FLIP
from .model import FlightConfig, SimulationDivergedError
from .params import ParafoilParams

__all__ = ["ReferenceModel", "rotation_inertial_to_body", "euler_rates_matrix"]


def rotation_inertial_to_body(phi: float, theta: float, psi: float) -> np.ndarray:
    """T_I^body of paper eq. 5 (3-2-1 Euler angles) [-]."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        [ct * cp, ct * sp, -st],
        [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
        [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct],
    ])


def euler_rates_matrix(phi: float, theta: float) -> np.ndarray:
    """E of paper eq. 3: Psi' = E omega."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


def _skew(r) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _euler_from_rotation(t: np.ndarray) -> np.ndarray:
    """(phi, theta, psi) of T_I^body."""
    return np.array([math.atan2(t[1, 2], t[2, 2]), -math.asin(max(-1.0, min(1.0, t[0, 2]))),
                     math.atan2(t[0, 1], t[0, 0])])


class ReferenceModel:
    """The paper's 9-DOF model integrated with RK4 (see the module docstring).

    It offers the same reading interface as ``FlightModel`` for the quantities the glide
    analysis needs, in the same frames (world x, y horizontal, z up; aircraft Euler angles).
    """

    def __init__(self, params: ParafoilParams | None = None, config: FlightConfig | None = None):
        self.params = params if params is not None else ParafoilParams()
        self.config = config if config is not None else FlightConfig()
        p = self.params
        self.am = of_params(p)
        self.m_p = p.canopy_mass
        self.m_b = p.payload_mass
        self.i_p = np.diag(p.canopy_inertia)
        self.i_b = np.diag(p.payload_inertia)
        self.m_f = np.diag(self.am.mass)
        self.i_f = np.diag(self.am.inertia)
        self.r_cp = np.array([0.0, 0.0, -p.canopy_height])
        self.r_cb = np.array([0.0, 0.0, p.payload_depth])
        self.R_cp = _skew(self.r_cp)
        self.R_cb = _skew(self.r_cb)
        self.set_wind(self.config.wind)
        self.g = p.gravity if self.config.gravity else 0.0
        self.command = np.zeros(2)
        self.state = np.zeros(20)
        self.time = 0.0

    # -- state conversion ------------------------------------------------------------------
    def set_state_from_mujoco(self, qpos: np.ndarray, qvel: np.ndarray, act: np.ndarray,
                              time: float = 0.0) -> None:
        """Take the state of a ``FlightModel`` (qpos, qvel, act of the parafoil MJCF)."""
        import mujoco  # only for quaternion -> matrix here

        rp = np.zeros(9)
        mujoco.mju_quat2Mat(rp, np.asarray(qpos[3:7], dtype=float))
        rp = rp.reshape(3, 3)                     # canopy FLU -> world
        s = np.zeros(9)
        mujoco.mju_quat2Mat(s, np.asarray(qpos[7:11], dtype=float))
        s = s.reshape(3, 3)                       # payload FLU -> canopy FLU
        rb = rp @ s
        t_p = (FLIP @ rp @ FLIP).T                # T_I^P: NED -> canopy FRD
        t_b = (FLIP @ rb @ FLIP).T
        w_p = FLIP @ np.asarray(qvel[3:6])
        w_b = FLIP @ (s.T @ np.asarray(qvel[3:6]) + np.asarray(qvel[6:9]))
        self.state = np.concatenate([
            FLIP @ np.asarray(qpos[0:3]), FLIP @ np.asarray(qvel[0:3]),
            _euler_from_rotation(t_p), w_p, _euler_from_rotation(t_b), w_b,
            np.asarray(act[0:2], dtype=float)])
        self.time = float(time)

    # -- dynamics ---------------------------------------------------------------------------
    def set_wind(self, wind) -> None:
        """Fly in ``wind`` (``alhat_mj.physics.wind.WindField``) from now on."""
        self.wind = wind
        uniform = wind.uniform_vector
        self.wind_ned = None if uniform is None else FLIP @ np.asarray(uniform, dtype=float)

    def _air_velocities(self, x, t, t_p, t_b, om_p, om_b):
        """(v_P, v_B): air-relative velocities of the canopy point and the payload centre of
        mass in their body axes (eq. 9), and the wind's rate of change at the canopy point in
        NED [m/s^2] (zero in a uniform constant wind)."""
        v_c = x[3:6]
        if self.wind_ned is not None:
            v_air_c = v_c - self.wind_ned
            return t_p @ v_air_c + om_p @ self.r_cp, t_b @ v_air_c + om_b @ self.r_cb, None
        # heights (up) of the canopy point and the payload centre of mass, and the canopy
        # point's vertical velocity (up), from the NED position and velocity of C
        r_p = t_p.T @ self.r_cp
        z_p, z_b = -(x[2] + r_p[2]), -(x[2] + (t_b.T @ self.r_cb)[2])
        vz_p = -(v_c[2] + (t_p.T @ (om_p @ self.r_cp))[2])
        w_p = self.wind.velocity_and_rate(t, z_p, vz_p)
        w_b = self.wind.velocity(t, z_b)
        v_p = t_p @ (v_c - FLIP @ np.asarray(w_p[:3])) + om_p @ self.r_cp
        v_b = t_b @ (v_c - FLIP @ np.asarray(w_b)) + om_b @ self.r_cb
        return v_p, v_b, FLIP @ np.asarray(w_p[3:])

    def derivative(self, x: np.ndarray, t: float | None = None) -> np.ndarray:
        """Time derivative of the 20-element state at time ``t`` [s] (default: the model's
        time; paper eqs. 3, 4, 6, 7, 9)."""
        cfg, p = self.config, self.params
        t = self.time if t is None else t
        v_c = x[3:6]
        eul_p, w_p = x[6:9], x[9:12]
        eul_b, w_b = x[12:15], x[15:18]
        d_l, d_r = x[18], x[19]
        t_p = rotation_inertial_to_body(*eul_p)
        t_b = rotation_inertial_to_body(*eul_b)
        om_p, om_b = _skew(w_p), _skew(w_b)
        v_p, v_b, wind_rate = self._air_velocities(x, t, t_p, t_b, om_p, om_b)
        f_a = np.zeros(3)
        m_a = np.zeros(3)
        f_b = np.zeros(3)
        if cfg.aerodynamics:
            f, m = canopy_force_moment(tuple(v_p), tuple(w_p), d_l, d_r, p)
            f_a, m_a = np.array(f), np.array(m)
            if cfg.apparent_mass:
                m_a = m_a - np.array(steady_munk_moment(tuple(v_p), self.am.mass))
            f_b = np.array(payload_drag(tuple(v_b), p))
        w_pw = t_p @ np.array([0.0, 0.0, self.m_p * self.g])   # weights in body axes
        w_bw = t_b @ np.array([0.0, 0.0, self.m_b * self.g])
        m_pf = self.m_p * np.eye(3)
        if cfg.apparent_mass:
            m_pf = m_pf + self.m_f
            i_pf = self.i_p + self.i_f
            f_k, m_k = kirchhoff_terms(tuple(v_p), tuple(w_p), self.am)
            f_k = np.array(f_k) + self.m_f @ np.cross(w_p, v_p)
            if wind_rate is not None:       # the carried air accelerates with the wind
                f_k = f_k + self.m_f @ (t_p @ wind_rate)
            m_k = np.array(m_k)
        else:
            i_pf = self.i_p
            f_k = np.zeros(3)
            m_k = np.zeros(3)
        m_sp, m_sb = (self._yaw_moments(t_p, t_b, w_p, w_b) if cfg.yaw_joint
                      else (np.zeros(3), np.zeros(3)))
        # eq. 6 (completed, see module docstring)
        b1 = f_a + w_pw + f_k - m_pf @ (om_p @ (om_p @ self.r_cp))
        b2 = m_a + m_k - np.cross(w_p, self.i_p @ w_p) + m_sp
        b3 = f_b + w_bw - self.m_b * (om_b @ (om_b @ self.r_cb))
        b4 = -np.cross(w_b, self.i_b @ w_b) + m_sb
        sol = np.linalg.solve(self._system_matrix(m_pf, i_pf, t_p, t_b),
                              np.concatenate([b1, b2, b3, b4]))
        tau = p.brake_time_constant
        cmd = np.clip(self.command, 0.0, 1.0)
        dx = np.empty(20)
        dx[0:3] = v_c                                           # eq. 3
        dx[3:6] = sol[0:3]
        dx[6:9] = euler_rates_matrix(eul_p[0], eul_p[1]) @ w_p   # eq. 3
        dx[9:12] = sol[3:6]
        dx[12:15] = euler_rates_matrix(eul_b[0], eul_b[1]) @ w_b
        dx[15:18] = sol[6:9]
        dx[18:20] = (cmd - x[18:20]) / tau
        return dx

    def _yaw_moments(self, t_p, t_b, w_p, w_b):
        """Relative-yaw spring-damper (twist of B about the canopy z-axis): its moment on the
        canopy [N m, canopy axes] and on the payload [N m, payload axes]."""
        p = self.params
        s = t_p @ t_b.T                       # payload axes in canopy axes
        psi = math.atan2(s[1, 0] - s[0, 1], s[0, 0] + s[1, 1])
        psi_dot = (s @ w_b - w_p)[2]
        k = -(p.yaw_stiffness * psi + p.yaw_damping * psi_dot)
        return np.array([0.0, 0.0, -k]), s.T @ np.array([0.0, 0.0, k])

    def _system_matrix(self, m_pf, i_pf, t_p, t_b) -> np.ndarray:
        """Eq. 4's 12 x 12 matrix in (v_C dot, omega_P dot, omega_B dot, F_C)."""
        a = np.zeros((12, 12))
        a[0:3, 0:3] = m_pf @ t_p
        a[0:3, 3:6] = -m_pf @ self.R_cp
        a[0:3, 9:12] = -t_p
        a[3:6, 3:6] = i_pf
        a[3:6, 9:12] = self.R_cp @ t_p
        a[6:9, 0:3] = self.m_b * t_b
        a[6:9, 6:9] = -self.m_b * self.R_cb
        a[6:9, 9:12] = t_b
        a[9:12, 6:9] = self.i_b
        a[9:12, 9:12] = -self.R_cb @ t_b
        return a

    def set_brakes(self, left: float, right: float) -> None:
        """Commanded deflections in [0, 1] (clipped, as the MuJoCo actuators)."""
        left, right = float(left), float(right)
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"brake commands must be finite, got left={left!r}, right={right!r}")
        self.command = np.array([left, right])

    def step(self, n: int = 1) -> None:
        """Advance ``n`` RK4 steps of ``config.timestep``."""
        dt = self.config.timestep
        f = self.derivative
        x = self.state
        for _ in range(n):
            t = self.time
            k1 = f(x, t)
            k2 = f(x + 0.5 * dt * k1, t + 0.5 * dt)
            k3 = f(x + 0.5 * dt * k2, t + 0.5 * dt)
            k4 = f(x + dt * k3, t + dt)
            x = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            self.time += dt
        if not np.all(np.isfinite(x)):
            raise SimulationDivergedError(f"reference model diverged at t={self.time:.3f} s")
        self.state = x

    # -- readings in the MuJoCo world frame (x, y horizontal, z up) --------------------------
    @property
    def confluence_position(self) -> np.ndarray:
        return FLIP @ self.state[0:3]

    @property
    def confluence_velocity(self) -> np.ndarray:
        return FLIP @ self.state[3:6]

    def canopy_euler(self) -> np.ndarray:
        return self.state[6:9].copy()

    def payload_euler(self) -> np.ndarray:
        return self.state[12:15].copy()

    def _canopy_wind_ned(self, t_p: np.ndarray) -> np.ndarray:
        """The wind at the canopy point now, NED [m/s]."""
        if self.wind_ned is not None:
            return self.wind_ned
        z_p = -(self.state[2] + (t_p.T @ self.r_cp)[2])
        return FLIP @ np.asarray(self.wind.velocity(self.time, z_p))

    def canopy_air_velocity(self) -> np.ndarray:
        """Air-relative velocity of the canopy aerodynamic centre, canopy FRD axes [m/s]."""
        t_p = rotation_inertial_to_body(*self.state[6:9])
        return (t_p @ (self.state[3:6] - self._canopy_wind_ned(t_p))
                + np.cross(self.state[9:12], self.r_cp))

    def angle_of_attack(self) -> float:
        u, _, w = self.canopy_air_velocity()
        return math.atan2(w, u)

    @property
    def brake_deflection(self) -> np.ndarray:
        return self.state[18:20].copy()

    def kinetic_energy(self) -> float:
        """Kinetic energy of canopy, payload and apparent mass [J] (as FlightModel's)."""
        x = self.state
        t_p = rotation_inertial_to_body(*x[6:9])
        t_b = rotation_inertial_to_body(*x[12:15])
        w_p, w_b = x[9:12], x[15:18]
        v_p = t_p @ x[3:6] + np.cross(w_p, self.r_cp)
        v_b = t_b @ x[3:6] + np.cross(w_b, self.r_cb)
        e = 0.5 * self.m_p * v_p @ v_p + 0.5 * w_p @ self.i_p @ w_p
        e += 0.5 * self.m_b * v_b @ v_b + 0.5 * w_b @ self.i_b @ w_b
        if self.config.apparent_mass:
            va = v_p - t_p @ self._canopy_wind_ned(t_p)
            e += 0.5 * va @ self.m_f @ va + 0.5 * w_p @ self.i_f @ w_p
        return float(e)
