/* The passive callback of the flight model in C: a line-by-line port of
 * alhat_mj/physics/dynamics.py (PassiveDynamics.__call__ and _add_inertia), with the canopy
 * and payload aerodynamics of alhat_mj/physics/aerodynamics.py (paper eqs. 7-8), the Kirchhoff
 * terms of alhat_mj/physics/apparent_mass.py and the wind field of alhat_mj/physics/wind.py
 * (shear, the tabulated Dryden turbulence, the 1 - cos gust).  The Python code is the
 * specification: the expressions are the same, in the same order, so that with
 * -ffp-contract=off the two give the same doubles (tests/test_native.py).
 *
 * Frames and units as in the Python modules: world ENU for C's position and velocity (qvel 0-2)
 * [m, m/s], the canopy's rate in canopy axes FLU (qvel 3-5) [rad/s], the payload's rate
 * relative to the canopy in payload axes (qvel 6-8); aerodynamic functions take FRD vectors.
 *
 * Dispatch: alhat_register(d, params) files the parameters of one mjData in a table;
 * alhat_passive(m, d) looks d up and does nothing for data it does not know.  No Python.
 */
#include <math.h>
#include <string.h>

#include <mujoco/mujoco.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846 /* the double of Python's math.pi */
#endif

typedef struct {
  /* geometry [m] */
  double h, d_pl;
  /* apparent mass: diag(M_F) = (A, B, C) [kg], diag(I_F) = (P, Q, R) [kg m^2] */
  double A, B, C, P, Q, R;
  double bh, ah, rot0, rot1, rot2;
  /* canopy (span, chord, area), air density, payload drag area (C_D S)_B */
  double span, chord, area, rho, payload_cds;
  /* eq. 8 coefficients */
  double C_L0, C_La, C_Lds, C_D0, C_Da2, C_Dds, C_Yb, C_lb, C_lp, C_lr, C_lda, C_m0, C_ma,
      C_mq, C_nb, C_np, C_nr, C_nda;
  /* relative-yaw spring-damper [N m/rad], [N m s/rad] */
  double yaw_k, yaw_c;
  /* wind (wind.WindField): steady vector, mean speed and unit direction, shear, turbulence
     table step, gust, and the constant vector of a uniform wind */
  double steady[3];
  double speed, dx, dy;
  double ref_h, shear_exp, z0, z_floor;
  double tdt;
  double gust_start, gust_dur, gust[3];
  double uniform[3];
  const double *tx, *ty, *tz;
  int ntab;
  int shear; /* 0 none, 1 power, 2 log */
  int is_uniform;
  int aerodynamics, apparent_mass, yaw_joint, steady_munk;
  int act_left, act_right, qpos_ball, canopy_id;
  int m_pos[21];
} alhat_params;

#define ALHAT_MAX_DATA 256

typedef struct {
  const mjData* d;
  const alhat_params* p;
  double last_m0; /* d->M[m_pos[0]] after our addition */
  int diverged;
  double diverged_time;
} alhat_entry;

static alhat_entry table[ALHAT_MAX_DATA];
static int ntable = 0;

/* the size of the parameter struct, checked against the Python mirror */
int alhat_params_size(void) { return (int)sizeof(alhat_params); }

static alhat_entry* find(const mjData* d) {
  for (int i = 0; i < ntable; i++) {
    if (table[i].d == d) return &table[i];
  }
  return 0;
}

/* 0 on success, -1 when the table is full */
int alhat_register(const mjData* d, const alhat_params* p) {
  alhat_entry* e = find(d);
  if (!e) {
    if (ntable >= ALHAT_MAX_DATA) return -1;
    e = &table[ntable++];
  }
  e->d = d;
  e->p = p;
  e->last_m0 = NAN;
  e->diverged = 0;
  e->diverged_time = 0.0;
  return 0;
}

void alhat_unregister(const mjData* d) {
  for (int i = 0; i < ntable; i++) {
    if (table[i].d == d) {
      table[i] = table[--ntable];
      return;
    }
  }
}

int alhat_registered(const mjData* d) { return find(d) != 0; }

/* 1 (and the time) if the callback met a non-finite velocity since the last call; clears */
int alhat_take_divergence(const mjData* d, double* time) {
  alhat_entry* e = find(d);
  if (!e || !e->diverged) return 0;
  *time = e->diverged_time;
  e->diverged = 0;
  return 1;
}

/* -- wind.WindField ------------------------------------------------------------------ */
static void shear_factor(const alhat_params* p, double z, double* s, double* ds) {
  if (p->shear == 0) {
    *s = 1.0;
    *ds = 0.0;
  } else if (p->shear == 1) {
    if (z <= p->z_floor) {
      *s = pow(p->z_floor / p->ref_h, p->shear_exp);
      *ds = 0.0;
    } else {
      *s = pow(z / p->ref_h, p->shear_exp);
      *ds = p->shear_exp * *s / z;
    }
  } else {
    double z0 = p->z0;
    if (z <= z0) {
      *s = 0.0;
      *ds = 0.0;
    } else {
      double norm = log(p->ref_h / z0);
      *s = log(z / z0) / norm;
      *ds = 1.0 / (z * norm);
    }
  }
}

static void velocity_and_rate(const alhat_params* p, double t, double z, double vz, double* o) {
  double wx = p->steady[0], wy = p->steady[1], wz = p->steady[2];
  double ax = 0.0, ay = 0.0, az = 0.0;
  if (p->speed != 0.0) {
    double s, ds;
    shear_factor(p, z, &s, &ds);
    double u = p->speed;
    wx += s * u * p->dx;
    wy += s * u * p->dy;
    ax += ds * vz * u * p->dx;
    ay += ds * vz * u * p->dy;
  }
  if (p->ntab > 0) {
    double gx, gy, gz, rx, ry, rz;
    double dt = p->tdt;
    int n = p->ntab;
    long k = t > 0 ? (long)(t / dt) : 0;
    if (k >= n - 1) {
      gx = p->tx[n - 1]; gy = p->ty[n - 1]; gz = p->tz[n - 1];
      rx = ry = rz = 0.0;
    } else {
      double f = t > 0 ? t / dt - (double)k : 0.0;
      rx = (p->tx[k + 1] - p->tx[k]) / dt;
      ry = (p->ty[k + 1] - p->ty[k]) / dt;
      rz = (p->tz[k + 1] - p->tz[k]) / dt;
      gx = p->tx[k] + f * dt * rx;
      gy = p->ty[k] + f * dt * ry;
      gz = p->tz[k] + f * dt * rz;
    }
    wx = wx + gx; wy = wy + gy; wz = wz + gz;
    ax = ax + rx; ay = ay + ry; az = az + rz;
  }
  if (p->gust_dur != 0.0 && p->gust_start <= t && t <= p->gust_start + p->gust_dur) {
    double phase = 2.0 * M_PI * (t - p->gust_start) / p->gust_dur;
    double c = 0.5 * (1.0 - cos(phase));
    double r = M_PI * sin(phase) / p->gust_dur;
    wx = wx + c * p->gust[0]; wy = wy + c * p->gust[1]; wz = wz + c * p->gust[2];
    ax = ax + r * p->gust[0]; ay = ay + r * p->gust[1]; az = az + r * p->gust[2];
  }
  o[0] = wx; o[1] = wy; o[2] = wz; o[3] = ax; o[4] = ay; o[5] = az;
}

/* -- aerodynamics.py ------------------------------------------------------------------- */
static void canopy_force_moment(const alhat_params* k, double u, double v, double w,
                                double p, double q, double r, double dl, double dr,
                                double* f, double* mo) {
  double speed_sq = u * u + v * v + w * w;
  if (speed_sq < 1e-18) {
    f[0] = f[1] = f[2] = mo[0] = mo[1] = mo[2] = 0.0;
    return;
  }
  double speed = sqrt(speed_sq);
  double b = k->span, c = k->chord;
  double alpha = atan2(w, u);
  double s = v / speed;
  double beta = asin(s > 1.0 ? 1.0 : (s < -1.0 ? -1.0 : s));
  double half_b_over_v = 0.5 * b / speed;
  double delta_a = dr - dl;
  double delta_s = dl < dr ? dl : dr;
  double p_hat = p * half_b_over_v, q_hat = q * 0.5 * c / speed, r_hat = r * half_b_over_v;
  double c_lift = k->C_L0 + k->C_La * alpha + k->C_Lds * delta_s;
  double c_drag = k->C_D0 + k->C_Da2 * alpha * alpha + k->C_Dds * delta_s;
  double c_y = k->C_Yb * beta;
  double c_roll = k->C_lb * beta + k->C_lp * p_hat + k->C_lr * r_hat + k->C_lda * delta_a;
  double c_pitch = k->C_m0 + k->C_ma * alpha + k->C_mq * q_hat;
  double c_yaw = k->C_nb * beta + k->C_np * p_hat + k->C_nr * r_hat + k->C_nda * delta_a;
  double qs = 0.5 * k->rho * speed_sq * k->area;
  double inv_v = 1.0 / speed;
  f[0] = qs * (-u * c_drag + w * c_lift) * inv_v;
  f[1] = qs * c_y;
  f[2] = qs * (-w * c_drag - u * c_lift) * inv_v;
  mo[0] = qs * b * c_roll;
  mo[1] = qs * c * c_pitch;
  mo[2] = qs * b * c_yaw;
}

static void add_inertia(const mjModel* m, mjData* d, alhat_entry* e, const double* R) {
  const alhat_params* p = e->p;
  mjtNum* M = d->M;
  const int* i = p->m_pos;
  if (M[i[0]] == e->last_m0) return;
  double r00 = R[0], r01 = R[1], r02 = R[2], r10 = R[3], r11 = R[4], r12 = R[5], r20 = R[6],
         r21 = R[7], r22 = R[8];
  double A = p->A, B = p->B, C = p->C;
  M[i[0]] += A * r00 * r00 + B * r01 * r01 + C * r02 * r02;
  M[i[1]] += A * r10 * r00 + B * r11 * r01 + C * r12 * r02;
  M[i[2]] += A * r10 * r10 + B * r11 * r11 + C * r12 * r12;
  M[i[3]] += A * r20 * r00 + B * r21 * r01 + C * r22 * r02;
  M[i[4]] += A * r20 * r10 + B * r21 * r11 + C * r22 * r12;
  M[i[5]] += A * r20 * r20 + B * r21 * r21 + C * r22 * r22;
  double bh = p->bh, ah = p->ah;
  M[i[6]] += r01 * bh;
  M[i[7]] += r11 * bh;
  M[i[8]] += r21 * bh;
  M[i[10]] += r00 * ah;
  M[i[11]] += r10 * ah;
  M[i[12]] += r20 * ah;
  M[i[9]] += p->rot0;
  M[i[14]] += p->rot1;
  M[i[20]] += p->rot2;
  e->last_m0 = M[i[0]];
  mj_factorM(m, d);
}

/* -- dynamics.py: PassiveDynamics.__call__ ---------------------------------------------- */
void alhat_passive(const mjModel* m, mjData* d) {
  alhat_entry* e = find(d);
  if (!e) return;
  const alhat_params* P = e->p;
  double h = P->h;
  const mjtNum* qv = d->qvel;
  double vx = qv[0], vy = qv[1], vz = qv[2], wx = qv[3], wy = qv[4], wz = qv[5], bx = qv[6],
         by = qv[7], bz = qv[8];
  const mjtNum* R = d->xmat + 9 * P->canopy_id;
  double r00 = R[0], r01 = R[1], r02 = R[2], r10 = R[3], r11 = R[4], r12 = R[5], r20 = R[6],
         r21 = R[7], r22 = R[8];
  const mjtNum* qb = d->qpos + P->qpos_ball;
  double qw = qb[0], qx = qb[1], qy = qb[2], qz = qb[3];
  double n = 1.0 / sqrt(qw * qw + qx * qx + qy * qy + qz * qz);
  qw = qw * n; qx = qx * n; qy = qy * n; qz = qz * n;
  double s00 = 1 - 2 * (qy * qy + qz * qz);
  double s01 = 2 * (qx * qy - qw * qz);
  double s02 = 2 * (qx * qz + qw * qy);
  double s10 = 2 * (qx * qy + qw * qz);
  double s11 = 1 - 2 * (qx * qx + qz * qz);
  double s12 = 2 * (qy * qz - qw * qx);
  double s20 = 2 * (qx * qz - qw * qy);
  double s21 = 2 * (qy * qz + qw * qx);
  double s22 = 1 - 2 * (qx * qx + qy * qy);
  double dp = P->d_pl;
  double ex, ey, ez, ux = 0, uy = 0, uz = 0, t = d->time, z_c = d->qpos[2];
  if (P->is_uniform) {
    ex = P->uniform[0]; ey = P->uniform[1]; ez = P->uniform[2];
  } else {
    double o[6];
    velocity_and_rate(P, t, z_c + r22 * h, vz + h * (r20 * wy - r21 * wx), o);
    ex = o[0]; ey = o[1]; ez = o[2]; ux = o[3]; uy = o[4]; uz = o[5];
  }
  double ax = vx - ex, ay = vy - ey, az = vz - ez;
  double cx = r00 * ax + r10 * ay + r20 * az;
  double cy = r01 * ax + r11 * ay + r21 * az;
  double cz = r02 * ax + r12 * ay + r22 * az;
  if (!isfinite(cx + cy + cz + wx + wy + wz + bx + by + bz)) {
    if (!e->diverged) {
      e->diverged = 1;
      e->diverged_time = d->time;
    }
    return;
  }
  double px = cx + h * wy, py = cy - h * wx, pz = cz;
  double fx = 0, fy = 0, fz = 0, mx = 0, my = 0, mz = 0;
  if (P->aerodynamics) {
    double f[3], mo[3];
    canopy_force_moment(P, px, -py, -pz, wx, -wy, -wz, d->act[P->act_left],
                        d->act[P->act_right], f, mo);
    double m1 = mo[0], m2 = mo[1], m3 = mo[2];
    if (P->steady_munk) {
      /* steady_munk_moment((px, -py, -pz), (A, B, C)) */
      double u = px, v = -py, w = -pz;
      double pu = P->A * u, pv = P->B * v, pw = P->C * w;
      double k1 = -(v * pw - w * pv), k2 = -(w * pu - u * pw), k3 = -(u * pv - v * pu);
      m1 = m1 - k1; m2 = m2 - k2; m3 = m3 - k3;
    }
    fx = f[0]; fy = -f[1]; fz = -f[2]; mx = m1; my = -m2; mz = -m3;
  }
  if (P->apparent_mass) {
    /* kirchhoff_terms((px, py, pz), (wx, wy, wz)) */
    double u = px, v = py, w = pz, p = wx, q = wy, r = wz;
    double pu = P->A * u, pv = P->B * v, pw = P->C * w;
    double lp = P->P * p, lq = P->Q * q, lr = P->R * r;
    double k1 = -(q * pw - r * pv), k2 = -(r * pu - p * pw), k3 = -(p * pv - q * pu);
    double n1 = -(q * lr - r * lq) - (v * pw - w * pv);
    double n2 = -(r * lp - p * lr) - (w * pu - u * pw);
    double n3 = -(p * lq - q * lp) - (u * pv - v * pu);
    fx += k1 + P->A * (wy * cz - wz * cy);
    fy += k2 + P->B * (wz * cx - wx * cz);
    fz += k3 + P->C * (wx * cy - wy * cx);
    mx += n1;
    my += n2;
    mz += n3;
    if (!P->is_uniform) {
      fx += P->A * (r00 * ux + r10 * uy + r20 * uz);
      fy += P->B * (r01 * ux + r11 * uy + r21 * uz);
      fz += P->C * (r02 * ux + r12 * uy + r22 * uz);
    }
    add_inertia(m, d, e, R);
  }
  double ox = s00 * wx + s10 * wy + s20 * wz + bx;
  double oy = s01 * wx + s11 * wy + s21 * wz + by;
  double gx = 0, gy = 0, gz = 0;
  if (P->aerodynamics) {
    if (!P->is_uniform) {
      double o[6];
      velocity_and_rate(P, t, z_c - dp * (r20 * s02 + r21 * s12 + r22 * s22), 0.0, o);
      double a2x = vx - o[0], a2y = vy - o[1], a2z = vz - o[2];
      cx = r00 * a2x + r10 * a2y + r20 * a2z;
      cy = r01 * a2x + r11 * a2y + r21 * a2z;
      cz = r02 * a2x + r12 * a2y + r22 * a2z;
    }
    double u = s00 * cx + s10 * cy + s20 * cz - dp * oy;
    double v = s01 * cx + s11 * cy + s21 * cz + dp * ox;
    double w = s02 * cx + s12 * cy + s22 * cz;
    double k = -0.5 * P->rho * P->payload_cds * sqrt(u * u + v * v + w * w);
    gx = k * u; gy = k * v; gz = k * w;
  }
  double tbx = dp * gy, tby = -dp * gx;
  double b0 = tbx, b1 = tby, b2 = 0.0;
  if (P->yaw_joint) {
    double psi = 2.0 * atan2(qz, qw);
    if (psi > M_PI) {
      psi -= 2.0 * M_PI;
    } else if (psi < -M_PI) {
      psi += 2.0 * M_PI;
    }
    double psi_dot = s20 * bx + s21 * by + s22 * bz;
    double k = -(P->yaw_k * psi + P->yaw_c * psi_dot);
    b0 += k * s20;
    b1 += k * s21;
    b2 += k * s22;
  }
  double Fx = fx + s00 * gx + s01 * gy + s02 * gz;
  double Fy = fy + s10 * gx + s11 * gy + s12 * gz;
  double Fz = fz + s20 * gx + s21 * gy + s22 * gz;
  mjtNum* qf = d->qfrc_passive;
  qf[0] += r00 * Fx + r01 * Fy + r02 * Fz;
  qf[1] += r10 * Fx + r11 * Fy + r12 * Fz;
  qf[2] += r20 * Fx + r21 * Fy + r22 * Fz;
  qf[3] += mx - h * fy + s00 * tbx + s01 * tby;
  qf[4] += my + h * fx + s10 * tbx + s11 * tby;
  qf[5] += mz + s20 * tbx + s21 * tby;
  qf[6] += b0;
  qf[7] += b1;
  qf[8] += b2;
}

/* -- task/observation.py: AnalyticCamera.hazard_mask, culling, pixel boxes and pixels ------
 * The same arithmetic as the numpy path, element by element.  Culling (footprint_candidates):
 * hazard k can reach the frame iff sqrt(dx^2 + dy^2) <= h reach + amax_k, dx = cx - x,
 * dy = cy - y.  Its pixel box: its bounding circle (plus one pixel) around its centre,
 * r = amax / s + 1 [px], column jc = (dx ay - dy ax) / s + (U/2 - 0.5), row
 * ic = (V/2 - 0.5) - (dx ax + dy ay) / s, rows [max(floor(ic - r), 0), min(ceil(ic + r) + 1, V)),
 * columns likewise.  Ground point of pixel (i, j): px = (x + ju_j rx) + iv_i ax,
 * py = (y + ju_j ry) + iv_i ay with ju_j = ((j + 0.5) - U/2) s, iv_i = ((V/2 - i) - 0.5) s,
 * rx = ay, ry = -ax; hazard k (cos, sin computed by numpy) contains it iff
 * (x'/a)^2 + (y'/b)^2 <= 1, x' = c dx + s dy, y' = -s dx + c dy (``pixel_inside``).
 *
 * Rows, not pixels: along a row that test is a convex quadratic in j, q(j) <= 0, so the pixels
 * inside form one run.  The run is found from q's vertex and roots (computed in other
 * arithmetic, only as a first guess), and its two ends are then settled with the exact test
 * of the numpy path, pixel by pixel; the pixels between them are inside by convexity (they are
 * at least a pixel from the ellipse's edge).  A row costs a few exact tests instead of one per
 * pixel of the box.
 * hazards[7k .. 7k+6] = cx, cy, a, b, c, s, amax.  mask: V x U bytes, OR-ed into. */
typedef struct {
  double x, y, rx, ry, scale, half_cols, cx, cy, a, b, c, s, ivx, ivy;
} alhat_row;

static int pixel_inside(const alhat_row* r, int j) {
  double ju = (((double)j + 0.5) - r->half_cols) * r->scale;
  double px = (r->x + ju * r->rx) + r->ivx, py = (r->y + ju * r->ry) + r->ivy;
  double dx = px - r->cx, dy = py - r->cy;
  double xl = r->c * dx + r->s * dy, yl = -r->s * dx + r->c * dy;
  double u = xl / r->a, v = yl / r->b;
  return u * u + v * v <= 1.0;
}

static double clampd(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* The run of pixels j0 <= j < j1 of one row inside the ellipse, OR-ed into ``out`` (the row). */
static void row_run(const alhat_row* r, int j0, int j1, unsigned char* out) {
  /* u(j) = u0 + j u1, v(j) = v0 + j v1 (continuous j), q = u^2 + v^2 - 1 = A j^2 + B j + C */
  double k0 = (0.5 - r->half_cols) * r->scale, st = r->scale;
  double ex = (r->x - r->cx + r->ivx) + k0 * r->rx, ey = (r->y - r->cy + r->ivy) + k0 * r->ry;
  double u0 = (r->c * ex + r->s * ey) / r->a, u1 = st * (r->c * r->rx + r->s * r->ry) / r->a;
  double v0 = (-r->s * ex + r->c * ey) / r->b, v1 = st * (-r->s * r->rx + r->c * r->ry) / r->b;
  double A = u1 * u1 + v1 * v1, B = 2.0 * (u0 * u1 + v0 * v1), C = u0 * u0 + v0 * v0 - 1.0;
  double lo = (double)j0, hi = (double)(j1 - 1);
  double jv = clampd(-B / (2.0 * A), lo, hi);
  int jm = (int)floor(jv), jin = -1;
  for (int j = jm; j <= jm + 1 && jin < 0; j++)
    if (j >= j0 && j < j1 && pixel_inside(r, j)) jin = j;
  if (jin < 0) return;                         /* the row's least q is outside: no pixel */
  double disc = B * B - 4.0 * A * C, half = disc > 0.0 ? sqrt(disc) / (2.0 * A) : 0.0;
  double centre = -B / (2.0 * A);
  int jl = (int)clampd(ceil(centre - half), lo, (double)jin);
  while (jl > j0 && pixel_inside(r, jl - 1)) jl--;
  while (!pixel_inside(r, jl)) jl++;           /* stops at jin at the latest */
  int jr = (int)clampd(floor(centre + half), (double)jin, hi);
  while (jr < j1 - 1 && pixel_inside(r, jr + 1)) jr++;
  while (!pixel_inside(r, jr)) jr--;
  memset(out + jl, 1, (size_t)(jr - jl + 1));
}

void alhat_hazard_mask(int rows, int cols, double x, double y, double h, double ax, double ay,
                       double scale, double reach, int n, const double* hazards,
                       unsigned char* mask) {
  double limit = h * reach;
  alhat_row r = {x, y, ay, -ax, scale, (double)cols / 2.0, 0, 0, 0, 0, 0, 0, 0, 0};
  for (int k = 0; k < n; k++) {
    const double* hz = hazards + 7 * k;
    double ex = hz[0] - x, ey = hz[1] - y;
    if (!(sqrt(ex * ex + ey * ey) <= limit + hz[6])) continue;
    double rad = hz[6] / scale + 1.0;
    double jc = (ex * ay - ey * ax) / scale + ((double)cols / 2.0 - 0.5);
    double ic = ((double)rows / 2.0 - 0.5) - (ex * ax + ey * ay) / scale;
    double fi0 = floor(ic - rad), fi1 = ceil(ic + rad) + 1.0;
    double fj0 = floor(jc - rad), fj1 = ceil(jc + rad) + 1.0;
    int i0 = fi0 > 0.0 ? (int)fi0 : 0, i1 = fi1 < (double)rows ? (int)fi1 : rows;
    int j0 = fj0 > 0.0 ? (int)fj0 : 0, j1 = fj1 < (double)cols ? (int)fj1 : cols;
    if (i0 >= i1 || j0 >= j1) continue;
    r.cx = hz[0]; r.cy = hz[1]; r.a = hz[2]; r.b = hz[3]; r.c = hz[4]; r.s = hz[5];
    for (int i = i0; i < i1; i++) {
      double iv = (((double)rows / 2.0 - (double)i) - 0.5) * scale;
      r.ivx = iv * ax; r.ivy = iv * ay;
      row_run(&r, j0, j1, mask + (size_t)i * cols);
    }
  }
}

/* Eq. 16's frame of the analytic camera in one call: the hazard mask of ``alhat_hazard_mask``
 * (same arguments, same pixels) written as intensities into the V x U bytes ``frame``:
 * ``value`` on hazard, 1 on free ground (``task.observation.frame_from_mask``). */
void alhat_hazard_frame(int rows, int cols, double x, double y, double h, double ax, double ay,
                        double scale, double reach, int n, const double* hazards,
                        int value, unsigned char* frame) {
  size_t npix = (size_t)rows * (size_t)cols;
  unsigned char on = (unsigned char)value;
  memset(frame, 0, npix);
  alhat_hazard_mask(rows, cols, x, y, h, ax, ay, scale, reach, n, hazards, frame);
  for (size_t p = 0; p < npix; p++) frame[p] = frame[p] ? on : 1;
}

/* Eq. 18's weighted sum over the frame's ``npix`` bytes (task.reward.HazardMeasure): the sum of
 * x W over the pixels whose intensity x exceeds ``floor`` (eq. 19's gate x > kappa, for integer
 * intensities x > floor(kappa)).  Four partial sums (pixels p = k mod 4), added as
 * (s0 + s1) + (s2 + s3): a fixed order, so the result is the same on every call. */
double alhat_gated_dot(int npix, const unsigned char* frame, const double* weights, int floor) {
  double s[4] = {0.0, 0.0, 0.0, 0.0};
  int p = 0;
  for (; p + 4 <= npix; p += 4) {
    for (int k = 0; k < 4; k++) {
      double x = (double)frame[p + k];
      s[k] += frame[p + k] > floor ? x * weights[p + k] : 0.0;
    }
  }
  for (; p < npix; p++) {
    if (frame[p] > floor) s[0] += (double)frame[p] * weights[p];
  }
  return (s[0] + s[1]) + (s[2] + s[3]);
}

/* ``alhat_hazard_frame`` followed by ``alhat_gated_dot`` on the frame it wrote: one call for
 * the analytic backend's observation and its eq. 18 sum. */
double alhat_hazard_frame_measure(int rows, int cols, double x, double y, double h, double ax,
                                  double ay, double scale, double reach, int n,
                                  const double* hazards, int value, unsigned char* frame,
                                  const double* weights, int floor) {
  alhat_hazard_frame(rows, cols, x, y, h, ax, ay, scale, reach, n, hazards, value, frame);
  return alhat_gated_dot(rows * cols, frame, weights, floor);
}

/* -- task/observation.py: MujocoCamera, the rendered backend's culling and its frame ---------
 * Culling (the same test as ``footprint_candidates``): geom g in [first, last) is drawn iff
 * hypot(px - x, py - y) <= limit + rbound_g, (px, py) its position in ``geom_pos`` (ngeom x 3),
 * limit = h x reach; ``groups[g]`` gets ``on`` or ``off``.  Returns how many are drawn. */
int alhat_cull_geoms(int first, int last, const double* geom_pos, const double* rbound,
                     double x, double y, double limit, int on, int off, int* groups) {
  int drawn = 0;
  for (int g = first; g < last; g++) {
    int near = hypot(geom_pos[3 * g] - x, geom_pos[3 * g + 1] - y) <= limit + rbound[g];
    groups[g] = near ? on : off;
    drawn += near;
  }
  return drawn;
}

/* The segmentation read of a scene holding only hazards: pixel (i, j) of the rows x cols RGB
 * buffer ``rgb`` (OpenGL's, bottom row first when ``flip``) is hazard iff its segmentation
 * id (r + 256 g + 65536 b) is not 0.  Writes eq. 16's ``value`` / 1 into the top-row-first
 * frame and returns ``alhat_gated_dot`` of it (eq. 18's sum). */
double alhat_segment_frame_measure(int rows, int cols, const unsigned char* rgb, int flip,
                                   int value, unsigned char* frame, const double* weights,
                                   int floor) {
  unsigned char on = (unsigned char)value;
  for (int i = 0; i < rows; i++) {
    const unsigned char* src = rgb + (size_t)(flip ? rows - 1 - i : i) * cols * 3;
    unsigned char* dst = frame + (size_t)i * cols;
    for (int j = 0; j < cols; j++) {
      dst[j] = (src[3 * j] | src[3 * j + 1] | src[3 * j + 2]) ? on : 1;
    }
  }
  return alhat_gated_dot(rows * cols, frame, weights, floor);
}
