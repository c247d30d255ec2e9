"""The passive callback of the flight model: aerodynamics, implicit apparent mass and the
relative-yaw joint, added to MuJoCo's generalised forces and inertia at every integrator stage.

What ``PassiveDynamics.__call__`` adds (frames and units: ``alhat_mj.physics.flight``):

1. canopy aerodynamics at the aerodynamic centre (paper eqs. 7–8, ``aerodynamics``) and payload
   drag at the payload centre of mass, from the velocities relative to the air at each point
   (``wind.WindField``: shear, turbulence, gusts);
2. apparent mass (``docs/physics.md`` sections 3-4): J^T A J is added to the joint-space
   inertia ``d.M`` and re-factorised, so the apparent-mass acceleration term is implicit, plus
   the Kirchhoff velocity terms and the transport term -A c of the Jacobian's rate of change;
3. the relative-yaw spring–damper at C (Slegers & Costello 2003), an internal couple about the
   canopy z-axis.

It is installed per ``MjData`` through ``alhat_mj.physics.callbacks``.
"""

from __future__ import annotations

import math

import mujoco

from . import names
from .aerodynamics import canopy_force_moment, payload_drag, steady_munk_moment
from .apparent_mass import ApparentMass, kirchhoff_terms, of_params
from .model import FlightConfig, SimulationDivergedError
from .params import ParafoilParams
from .wind import WindField

__all__ = ["PassiveDynamics"]

class PassiveDynamics:
    """The passive-callback handler of one ``MjData`` (see the module docstring).

    A hand-unrolled hot loop: scalar arithmetic on Python floats throughout (no numpy, whose
    per-call overhead dominates at this size), because it runs 4 times per RK4 step.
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
        if (
            model.joint(names.ROOT_JOINT).dofadr[0] != 0
            or model.joint(names.CONFLUENCE_JOINT).dofadr[0] != 6
        ):
            raise RuntimeError(
                "unexpected DOF layout: the free joint must own DOFs 0-5, the ball 6-8"
            )
        # Lower-triangular CSR positions of the free joint's 6x6 block in d.M, in row-major
        # lower-triangle order (i, j <= i).
        idx = []
        for i in range(6):
            cols = list(model.M_colind[model.M_rowadr[i] : model.M_rowadr[i] + model.M_rownnz[i]])
            for j in range(i + 1):
                idx.append(model.M_rowadr[i] + cols.index(j))
        self.m_pos = [int(k) for k in idx]
        self.last_m0 = math.nan  # d.M[first] after our addition: a stage that did not rebuild M
        self.bh = -self.am.B * self.h
        self.ah = self.am.A * self.h
        self.rot_diag = (
            self.am.P + self.am.B * self.h**2,
            self.am.Q + self.am.A * self.h**2,
            self.am.R,
        )
        self.d = None
        self.set_wind(config.wind)
        self.steady_munk = config.aerodynamics and config.apparent_mass

    def set_wind(self, wind: WindField) -> None:
        """Fly in ``wind`` from now on (a uniform constant wind takes the fast path)."""
        self.wind = wind
        self._uniform = wind.uniform_vector

    def bind(self, d: mujoco.MjData) -> None:
        """Keep views of the arrays of ``d`` the handler reads and writes (they never move)."""
        self.d = d
        self._qvel = memoryview(d.qvel)
        self._qpos = memoryview(d.qpos[0:3])
        ball = self.qpos_ball
        self._qball = memoryview(d.qpos[ball : ball + 4])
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
        R = self._xmat.tolist()  # canopy axes in world, row-major: w = R p
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
        # payload: attitude relative to the canopy from the ball joint's quaternion
        qw, qx, qy, qz = self._qball.tolist()
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw * n, qx * n, qy * n, qz * n
        # S = payload axes in canopy axes (p = S b)
        s00 = 1 - 2 * (qy * qy + qz * qz)
        s01 = 2 * (qx * qy - qw * qz)
        s02 = 2 * (qx * qz + qw * qy)
        s10 = 2 * (qx * qy + qw * qz)
        s11 = 1 - 2 * (qx * qx + qz * qz)
        s12 = 2 * (qy * qz - qw * qx)
        s20 = 2 * (qx * qz - qw * qy)
        s21 = 2 * (qy * qz + qw * qx)
        s22 = 1 - 2 * (qx * qx + qy * qy)
        dp = self.d_pl
        uniform = self._uniform
        if uniform is not None:
            ex, ey, ez = uniform
        else:
            # the wind at the canopy aerodynamic centre (height z_C + (R r_P)_z) and its rate
            # along that point's vertical motion, world frame (alhat_mj.physics.wind)
            t, z_c = d.time, self._qpos[2]
            ex, ey, ez, ux, uy, uz = self.wind.velocity_and_rate(
                t, z_c + r22 * h, vz + h * (r20 * wy - r21 * wx))
        ax, ay, az = vx - ex, vy - ey, vz - ez
        # air-relative velocity of C in canopy axes: R^T (v_C - wind)
        cx = r00 * ax + r10 * ay + r20 * az
        cy = r01 * ax + r11 * ay + r21 * az
        cz = r02 * ax + r12 * ay + r22 * az
        if not math.isfinite(cx + cy + cz + wx + wy + wz + bx + by + bz):
            raise SimulationDivergedError(
                f"non-finite velocity at t={d.time:.3f} s: qvel={d.qvel.tolist()}"
            )
        # canopy aerodynamic centre: v_P = v_C + omega x r_P, r_P = (0, 0, h)   [P axes]
        px, py, pz = cx + h * wy, cy - h * wx, cz
        fx = fy = fz = mx = my = mz = 0.0
        if cfg.aerodynamics:
            act = self._act.tolist()
            (f1, f2, f3), (m1, m2, m3) = canopy_force_moment(
                (px, -py, -pz), (wx, -wy, -wz), act[self.act_left], act[self.act_right], self.params
            )  # FRD in, FRD out
            if self.steady_munk:
                k1, k2, k3 = steady_munk_moment((px, -py, -pz), am.mass)
                m1, m2, m3 = m1 - k1, m2 - k2, m3 - k3
            fx, fy, fz, mx, my, mz = f1, -f2, -f3, m1, -m2, -m3
        if cfg.apparent_mass:
            (k1, k2, k3), (n1, n2, n3) = kirchhoff_terms((px, py, pz), (wx, wy, wz), am)
            # transport term -M_F c, c = -omega x v_C (docs/physics.md section 4)
            fx += k1 + am.A * (wy * cz - wz * cy)
            fy += k2 + am.B * (wz * cx - wx * cz)
            fz += k3 + am.C * (wx * cy - wy * cx)
            mx += n1
            my += n2
            mz += n3
            if uniform is None:
                # the air carried along accelerates with the wind: + M_F R^T dW/dt
                # (docs/physics.md section 8)
                fx += am.A * (r00 * ux + r10 * uy + r20 * uz)
                fy += am.B * (r01 * ux + r11 * uy + r21 * uz)
                fz += am.C * (r02 * ux + r12 * uy + r22 * uz)
            self._add_inertia(m, d, R)

        # payload rate in B: S^T omega_P + omega_rel
        ox = s00 * wx + s10 * wy + s20 * wz + bx
        oy = s01 * wx + s11 * wy + s21 * wz + by
        gx = gy = gz = 0.0  # payload force at its CoM [B axes]
        if cfg.aerodynamics:
            if uniform is None:
                # the wind at the payload's centre of mass (height z_C - d (R S)_zz)
                fx_, fy_, fz_ = self.wind.velocity(
                    t, z_c - dp * (r20 * s02 + r21 * s12 + r22 * s22))
                a2x, a2y, a2z = vx - fx_, vy - fy_, vz - fz_
                cx, cy, cz = (r00 * a2x + r10 * a2y + r20 * a2z,
                              r01 * a2x + r11 * a2y + r21 * a2z,
                              r02 * a2x + r12 * a2y + r22 * a2z)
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
