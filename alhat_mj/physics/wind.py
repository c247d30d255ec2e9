"""The wind the flight model flies in: a mean wind with a shear profile near the ground,
continuous Dryden turbulence, and an optional discrete 1 − cos gust (``docs/physics.md``
section 8 has the forms, their parameters and sources).

Frames and units: world W (x, y horizontal, z up, height above the ground) [m]; velocities
[m/s]; time [s]; directions [deg] counter-clockwise from world +x, the way the wind blows
*towards* (a wind of direction 0 pushes the vehicle to +x).

The wind at time t and height z is

    W(t, z) = steady + s(z) U d + g(t) + G(t)                                         [m/s]

* ``steady``: a uniform, constant vector;
* U d: the mean wind, speed U = ``speed`` at ``reference_height`` z_r, horizontal direction d;
* s(z), the shear: 1 (``"none"``), (z / z_r)^alpha (``"power"``, alpha = ``shear_exponent``),
  or ln(z / z0) / ln(z_r / z0) (``"log"``, z0 = ``roughness_length``; MIL-F-8785C 3.7.2); z is
  floored at ``_Z_FLOOR`` (power) or z0 (log: no wind below z0);
* g(t), Dryden turbulence in the MIL-F-8785C / MIL-HDBK-1797 low-altitude form: longitudinal
  (along d), lateral and vertical components with sigma_w = 0.1 W20 (``turbulence_w20``: the
  wind at 20 ft that sets the intensity; light 15 kt, moderate 30 kt, severe 45 kt),
  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4, L_w = h,
  L_u = L_v = h / (0.177 + 0.000823 h)^1.2 (h in ft, 10 <= h <= 1000), the u spectrum first
  order, v and w second order.  It is generated at reset from ``turbulence_seed`` on a time grid
  of ``turbulence_dt`` along the nominal descent h(t) = ``start_height`` − ``sink_rate`` t
  (Taylor's frozen turbulence met at the airspeed ``airspeed``), so it is a function of time
  alone: the same seed gives the same gusts, whatever engine flies through them;
* G(t) = (A / 2) (1 − cos(2 pi (t − t0) / T)) for t0 <= t <= t0 + T, else 0: the 1 − cos gust
  of amplitude A = ``gust_amplitude`` (world vector), start t0 = ``gust_start``, duration
  T = ``gust_duration`` (the shape of CS-25.341(a)).

``velocity(t, z)`` gives W; ``velocity_and_rate(t, z, vz)`` also its rate of change along a
point moving vertically at ``vz`` [m/s] (dW/dt = dW/dt|_z + dW/dz vz), which the apparent mass
needs (the air it carries accelerates with the wind).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from ..checks import integer_parameter

__all__ = ["WindField", "SHEARS", "TURBULENCE_W20", "dryden_scales", "stationary_covariance"]

SHEARS = ("none", "power", "log")
#: W20 [m/s] of MIL-HDBK-1797's turbulence levels (15, 30, 45 kt)
TURBULENCE_W20 = {"none": 0.0, "light": 7.7167, "moderate": 15.4333, "severe": 23.15}
_FT = 0.3048
_Z_FLOOR = 0.05           # [m] heights below it take its shear factor (power law)


def dryden_scales(height: float, w20: float) -> tuple[float, float, float, float]:
    """MIL-HDBK-1797 low-altitude Dryden scales at ``height`` [m] for the intensity ``w20``
    [m/s]: (L_u = L_v, L_w [m], sigma_u = sigma_v, sigma_w [m/s]); h is clamped to 10-1000 ft."""
    h = min(max(height / _FT, 10.0), 1000.0)
    k = 0.177 + 0.000823 * h
    sigma_w = 0.1 * w20
    return h / k ** 1.2 * _FT, h * _FT, sigma_w / k ** 0.4, sigma_w


def _check(name, value, test, why):
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or not math.isfinite(value) or not test(value)):
        raise ValueError(f"wind parameter {name} must be {why}, got {value!r}")


@dataclass(frozen=True)
class WindField:
    """A validated wind field (module docstring); all parameters in SI units except the
    direction [deg].  ``WindField()`` is calm air."""

    steady: tuple[float, float, float] = (0.0, 0.0, 0.0)
    speed: float = 0.0
    direction: float = 0.0
    reference_height: float = 10.0
    shear: str = "power"
    shear_exponent: float = 1.0 / 7.0
    roughness_length: float = 0.03
    turbulence_w20: float = 0.0
    turbulence_seed: int = 0
    airspeed: float = 8.0
    start_height: float = 150.0
    sink_rate: float = 3.8
    turbulence_duration: float = 120.0
    turbulence_dt: float = 0.1
    gust_amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_start: float = 0.0
    gust_duration: float = 0.0
    _table: tuple = field(default=(), init=False, repr=False, compare=False)

    @property
    def is_calm(self) -> bool:
        """No air motion at all: no steady wind, no mean wind, no turbulence, no gust."""
        return (not any(self.steady) and self.speed == 0.0 and self.turbulence_w20 == 0.0
                and not any(self.gust_amplitude))

    def __post_init__(self) -> None:
        for name in ("steady", "gust_amplitude"):
            v = getattr(self, name)
            try:
                vec = tuple(float(x) for x in v)
            except (TypeError, ValueError):
                raise ValueError(f"wind parameter {name} must be three numbers [m/s], "
                                 f"got {v!r}") from None
            if len(vec) != 3 or not all(math.isfinite(x) for x in vec):
                raise ValueError(f"wind parameter {name} must be three finite numbers [m/s], "
                                 f"got {v!r}")
            object.__setattr__(self, name, vec)
        _check("speed", self.speed, lambda v: v >= 0, "a speed >= 0 [m/s]")
        _check("direction", self.direction, lambda v: True, "a finite angle [deg]")
        for name in ("reference_height", "airspeed", "turbulence_duration", "turbulence_dt"):
            _check(name, getattr(self, name), lambda v: v > 0, "> 0")
        if self.shear not in SHEARS:
            raise ValueError(f"wind parameter shear must be one of {SHEARS}, got {self.shear!r}")
        _check("shear_exponent", self.shear_exponent, lambda v: 0 <= v <= 1, "in [0, 1]")
        _check("roughness_length", self.roughness_length,
               lambda v: 0 < v < self.reference_height, "in (0, reference_height) [m]")
        for name in ("turbulence_w20", "start_height", "sink_rate", "gust_start",
                     "gust_duration"):
            _check(name, getattr(self, name), lambda v: v >= 0, ">= 0")
        object.__setattr__(self, "turbulence_seed", integer_parameter(
            "wind parameter turbulence_seed", self.turbulence_seed, 0))
        if any(self.gust_amplitude) and self.gust_duration <= 0:
            raise ValueError(f"wind parameter gust_duration must be > 0 with a gust amplitude "
                             f"{self.gust_amplitude}, got {self.gust_duration!r}")
        a = math.radians(self.direction)
        object.__setattr__(self, "_d", (math.cos(a), math.sin(a)))
        object.__setattr__(self, "_table", self._turbulence() if self.turbulence_w20 else ())

    @classmethod
    def from_dict(cls, data: dict) -> WindField:
        """Like the constructor; an unknown name is a ValueError listing the known ones."""
        known = {f.name for f in fields(cls) if f.init}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown wind parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**data)

    def describe(self) -> str:
        """A one-line summary for people."""
        parts = []
        if any(self.steady):
            parts.append("steady ({:.2f}, {:.2f}, {:.2f}) m/s".format(*self.steady))
        if self.speed:
            shear = ("" if self.shear == "none" else
                     f", {self.shear} shear" + (f" (alpha {self.shear_exponent:.3f})"
                                                if self.shear == "power" else ""))
            parts.append(f"{self.speed:.2f} m/s towards {self.direction:.0f} deg at "
                         f"{self.reference_height:.1f} m{shear}")
        if self.turbulence_w20:
            parts.append(f"Dryden turbulence W20 = {self.turbulence_w20:.2f} m/s "
                         f"(seed {self.turbulence_seed})")
        if any(self.gust_amplitude):
            parts.append("1-cos gust ({:.1f}, {:.1f}, {:.1f}) m/s".format(*self.gust_amplitude)
                         + f" at {self.gust_start:.1f} s for {self.gust_duration:.1f} s")
        return "; ".join(parts) or "calm"

    def to_dict(self) -> dict:
        """The parameters as plain JSON types (``from_dict`` inverts it)."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in fields(self) if f.init}

    @property
    def mean_vector(self) -> tuple[float, float, float]:
        """The mean wind [m/s] at the reference height, world frame: the steady vector plus
        ``speed`` towards ``direction`` (no shear, gusts or turbulence)."""
        (sx, sy, sz), (dx, dy) = self.steady, self._d
        return (sx + self.speed * dx, sy + self.speed * dy, sz)

    @property
    def uniform_vector(self) -> tuple[float, float, float] | None:
        """The wind vector [m/s] if it is one constant vector everywhere (no shear, gusts or
        turbulence), else None."""
        if (self.speed > 0 and self.shear != "none") or self.turbulence_w20 or any(
                self.gust_amplitude):
            return None
        return self.mean_vector

    # -- the field ---------------------------------------------------------------------------
    def shear_factor(self, z: float) -> tuple[float, float]:
        """(s(z), ds/dz [1/m]) of the shear profile at height ``z`` [m]."""
        if self.shear == "none":
            return 1.0, 0.0
        if self.shear == "power":
            if z <= _Z_FLOOR:
                return (_Z_FLOOR / self.reference_height) ** self.shear_exponent, 0.0
            s = (z / self.reference_height) ** self.shear_exponent
            return s, self.shear_exponent * s / z
        z0 = self.roughness_length
        if z <= z0:
            return 0.0, 0.0
        norm = math.log(self.reference_height / z0)
        return math.log(z / z0) / norm, 1.0 / (z * norm)

    def velocity(self, t: float, z: float) -> tuple[float, float, float]:
        """W(t, z), world frame [m/s]."""
        return self.velocity_and_rate(t, z, 0.0)[:3]

    def velocity_and_rate(self, t: float, z: float, vz: float) -> tuple[float, ...]:
        """(Wx, Wy, Wz, dWx/dt, dWy/dt, dWz/dt) at time ``t`` for a point at height ``z``
        moving vertically at ``vz`` [m/s]; world frame [m/s], [m/s^2]."""
        wx, wy, wz = self.steady
        ax = ay = az = 0.0
        if self.speed:
            s, ds = self.shear_factor(z)
            dx, dy = self._d
            u = self.speed
            wx += s * u * dx
            wy += s * u * dy
            ax += ds * vz * u * dx
            ay += ds * vz * u * dy
        if self._table:
            gx, gy, gz, rx, ry, rz = self._turbulence_at(t)
            wx, wy, wz, ax, ay, az = wx + gx, wy + gy, wz + gz, ax + rx, ay + ry, az + rz
        if self.gust_duration and self.gust_start <= t <= self.gust_start + self.gust_duration:
            phase = 2.0 * math.pi * (t - self.gust_start) / self.gust_duration
            c = 0.5 * (1.0 - math.cos(phase))
            r = math.pi * math.sin(phase) / self.gust_duration
            gx, gy, gz = self.gust_amplitude
            wx, wy, wz = wx + c * gx, wy + c * gy, wz + c * gz
            ax, ay, az = ax + r * gx, ay + r * gy, az + r * gz
        return wx, wy, wz, ax, ay, az

    # -- turbulence --------------------------------------------------------------------------
    def _turbulence_at(self, t: float) -> tuple[float, ...]:
        """Linear interpolation of the gust table at ``t`` and its slope (held after the end)."""
        xs, ys, zs = self._table
        dt = self.turbulence_dt
        k = int(t / dt) if t > 0 else 0
        if k >= len(xs) - 1:
            return xs[-1], ys[-1], zs[-1], 0.0, 0.0, 0.0
        f = t / dt - k if t > 0 else 0.0
        rx, ry, rz = ((xs[k + 1] - xs[k]) / dt, (ys[k + 1] - ys[k]) / dt,
                      (zs[k + 1] - zs[k]) / dt)
        return (xs[k] + f * dt * rx, ys[k] + f * dt * ry, zs[k] + f * dt * rz, rx, ry, rz)

    def turbulence_series(self) -> tuple[np.ndarray, np.ndarray]:
        """(times [s], (n, 3) world gust velocities [m/s]) of the generated turbulence."""
        if not self._table:
            return np.zeros(0), np.zeros((0, 3))
        g = np.array(self._table).T
        return np.arange(len(g)) * self.turbulence_dt, g

    def _turbulence(self) -> tuple[tuple[float, ...], ...]:
        """The gust table: Dryden u (first-order) and v, w (second-order) processes, each
        advanced exactly over ``turbulence_dt`` with the scales of the nominal height, rotated
        from the wind axes (u along d, v to its left, w up) into the world."""
        n = int(math.ceil(self.turbulence_duration / self.turbulence_dt)) + 1
        dt, v_air = self.turbulence_dt, self.airspeed
        noise = np.random.default_rng(self.turbulence_seed).standard_normal((n, 5)).tolist()
        u, lat, w = [], [], []
        x_u = x_v = x_w = None
        for k in range(n):
            height = max(self.start_height - self.sink_rate * dt * k, 0.0)
            l_uv, l_w, s_uv, s_w = dryden_scales(height, self.turbulence_w20)
            n0, n1, n2, n3, n4 = noise[k]
            if k == 0:
                x_u, x_v, x_w = n0, _stationary(l_uv / v_air, n1, n2), _stationary(l_w / v_air,
                                                                                  n3, n4)
            else:
                a = math.exp(-v_air * dt / l_uv)
                x_u = a * x_u + math.sqrt(1.0 - a * a) * n0
                x_v = _second_order_step(x_v, l_uv / v_air, dt, n1, n2)
                x_w = _second_order_step(x_w, l_w / v_air, dt, n3, n4)
            u.append(s_uv * x_u)
            lat.append(s_uv * _second_order_output(x_v, l_uv / v_air))
            w.append(s_w * _second_order_output(x_w, l_w / v_air))
        dx, dy = self._d if self.speed else (1.0, 0.0)
        return (tuple(a * dx - b * dy for a, b in zip(u, lat)),
                tuple(a * dy + b * dx for a, b in zip(u, lat)), tuple(w))


# -- the second-order Dryden shaping filter H(s) = (1 + sqrt(3) tau s) / (1 + tau s)^2 ---------
# State x = (y, y') of tau^2 y'' + 2 tau y' + y = eta, eta unit white noise; its stationary
# covariance is diag(1 / (4 tau), 1 / (4 tau^3)) (tests/test_wind.py checks it against the
# Lyapunov equation), and the output y + sqrt(3) tau y' has variance 1 / tau.
def stationary_covariance(tau: float) -> tuple[float, float]:
    """(var y, var y') of the filter state; cov(y, y') = 0."""
    return 1.0 / (4.0 * tau), 1.0 / (4.0 * tau ** 3)


def _stationary(tau: float, n1: float, n2: float) -> tuple[float, float]:
    p1, p2 = stationary_covariance(tau)
    return math.sqrt(p1) * n1, math.sqrt(p2) * n2


def _second_order_output(x: tuple[float, float], tau: float) -> float:
    """The filter's output y + sqrt(3) tau y', normalised to unit stationary variance."""
    return (x[0] + math.sqrt(3.0) * tau * x[1]) * math.sqrt(tau)


def _second_order_step(x, tau: float, dt: float, n1: float, n2: float) -> tuple[float, float]:
    """The exact step over ``dt``: x <- Phi x + w, Phi = exp(A dt) = e^(-r) [[1 + r, dt],
    [-dt / tau^2, 1 - r]] (r = dt / tau; A has the double eigenvalue -1/tau), and
    w ~ N(0, P - Phi P Phi^T) drawn by its Cholesky factor."""
    r = dt / tau
    e = math.exp(-r)
    f11, f12, f21, f22 = e * (1.0 + r), e * dt, -e * dt / tau ** 2, e * (1.0 - r)
    p1, p2 = stationary_covariance(tau)
    q11 = p1 - (f11 * f11 * p1 + f12 * f12 * p2)
    q12 = -(f11 * f21 * p1 + f12 * f22 * p2)
    q22 = p2 - (f21 * f21 * p1 + f22 * f22 * p2)
    l11 = math.sqrt(max(q11, 0.0))
    l21 = q12 / l11 if l11 > 0 else 0.0
    l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
    return (f11 * x[0] + f12 * x[1] + l11 * n1,
            f21 * x[0] + f22 * x[1] + l21 * n1 + l22 * n2)
