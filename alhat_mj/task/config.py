"""The landing task's configuration: every task parameter, validated (``TaskConfig``), the
observation backends and the episode outcomes.

Frames and units as in ``alhat_mj.physics.flight``: world x, y horizontal [m], z up, heading
angles [rad] counter-clockwise from world +x.

World-size reading (paper Table 1): "World size 250 x 250 m^2" is read as the half-extent,
the world is the square [-250, 250]^2 m.  Only that reading puts Table 1's spawn box
(+-150 m) inside the world and gives a plausible hazard coverage: 75 ellipses with semi-axes
U(10, 40) m cover about 45% of a 500 m square (Poisson estimate) against about 90% of a 250 m
one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..physics.model import FlightConfig
from ..physics.wind import SHEARS, TURBULENCE_W20
from .reward import MASKS

__all__ = ["TaskConfig", "BACKENDS", "OUTCOMES", "CONDITIONS", "OBSERVATION_KEY"]

BACKENDS = ("camera", "analytic")
#: the starts ``initial_velocity`` names (``TaskConfig``)
INITIAL_VELOCITIES = ("trim-air", "trim", "table1")
OUTCOMES = ("safe_landing", "hazard_landing", "flipped", "out_of_bounds", "time_limit")
#: the named conditions: the values their fields take when left at None (docs/task.md)
CONDITIONS = {
    "calm": dict(wind_speed=(0.0, 0.0), turbulence_w20=0.0, aero_randomization=0.0),
    "breezy": dict(wind_speed=(0.0, 3.0), turbulence_w20=TURBULENCE_W20["light"],
                   aero_randomization=0.2),
    "windy": dict(wind_speed=(0.0, 5.0), turbulence_w20=TURBULENCE_W20["moderate"],
                  aero_randomization=0.2),
}


#: the key of the frame stack in the dm_control task's observation dict (not "pixels", which
#: dm_control's ``pixels.Wrapper`` adds for its own renders)
OBSERVATION_KEY = "frames"

@dataclass(frozen=True)
class TaskConfig:
    """Parameters of the landing task; defaults from paper Table 1 where it gives them.

    n_hazards            N_h, number of ellipse hazards (Table 1: 75; at most MAX_HAZARDS)
    semi_axis_range      (min, max) of the semi-axes a, b [m] (Table 1: 10, 40)
    world_half_extent    W: the world is [-W, W]^2 [m] (Table 1 "250 x 250", read as W)
    image_size           (V rows, U columns) of each frame [px] (default 64 x 64; >= 16)
    fovy                 camera angle of view [deg] (Table 1: 60)
    camera_pitch         beyond the paper (0: its nadir camera): the camera's forward tilt
                         [deg] from straight down, towards the canopy heading
                         (``task.geometry``); in [0, fovy/2) so that the ground below the
                         vehicle stays in view, and with camera_pitch + fovy/2 < 90 so that every
                         pixel sees the ground
    eta                  height gain of eq. 16, in [0, 1] (Table 1: 0.5)
    epsilon, logistic_scale, logistic_slope
                         eps, L, k of the logistic reward, eq. 21 (Table 1: 0.15, 10, 7.5)
    r_fail               penalty of eq. 22 (Table 1: -1000); flipping or leaving the world
                         costs steering_penalty x r_fail
    steering_penalty     the share of r_fail that a flip or a flight out of the world costs, > 0
                         (default 0.1: eq. 22's r_fail / 10); a training choice beyond the
                         paper at other values (1: as costly as a hazard landing; session 21)
    touchdown_margin     d [m], a training shaping beyond the paper (0: off, eq. 22 as it is): a
                         safe touchdown closer than d to the nearest hazard boundary (clearance
                         c in [0, d)) is charged r_fail (1 - c / d) on top of its step reward —
                         r_fail at the edge, as a hazard landing, falling linearly to 0 at d.
                         Outcomes are unchanged (a safe landing stays safe)
    tailwind_penalty     p [reward per m/s], a training shaping beyond the paper (0: off): a
                         safe touchdown is charged p x the tailwind, the component along the
                         canopy's heading of the episode's mean wind at its reference height
                         (0 when landing into or across the wind; ``reward.tailwind_charge``).
                         Real landings are flown into the wind (lower ground speed, less drift
                         over the last metres).  Outcomes are unchanged
    edge_visible         beyond the paper (False: its frames): the ground beyond the world
                         edge (|x| or |y| > W) shows in the frames as hazard, and counts in eq.
                         18's measure, as a field bounded by ground that cannot be landed on;
                         without it that ground looks clear, and a wide camera (fovy) shows
                         more of it (session 18).  Leaving the world stays out_of_bounds
    edge_in_reward       with edge_visible, whether the ground drawn beyond the edge counts in
                         eq. 18's measure (True, session 18's task) or the measure reads the
                         hazards alone while the frames still show the edge (False; session 22)
    frame_stack          n_o frames stacked on the channel axis (eq. 17: 4)
    control_timestep     agent step [s] (0.1: about 400 steps from 150 m); must be a whole
                         number of physics steps
    physics_timestep     MuJoCo step [s] (the flight model's 0.02 s RK4)
    observation_backend  "camera" (MuJoCo offscreen rendering) or "analytic" (eq. 16 exactly)
    mask_shape           "pyramid" (paper Fig. 3) or "forward" (ahead-weighted variant)
    condition            the named condition (``CONDITIONS``: "calm", "breezy", "windy") whose
                         values the fields left at None take: wind_speed, turbulence_w20,
                         aero_randomization
    wind                 steady uniform wind added to the episode's wind, world frame [m/s]
    wind_speed           (min, max) of the episode's mean wind at wind_reference_height, drawn
                         uniformly [m/s] (calm 0-0, breezy 0-3, windy 0-5)
    wind_direction       (min, max) of the direction the mean wind blows towards, drawn
                         uniformly [deg, counter-clockwise from world +x] (-180, 180)
    wind_shear           "power", "log" or "none": the mean wind's profile with height
                         (``alhat_mj.physics.wind``)
    wind_shear_exponent  alpha of the power law [-] (1/7: open terrain)
    wind_reference_height  height at which wind_speed holds [m] (10: the meteorological one)
    turbulence_w20       Dryden turbulence intensity, the W20 of MIL-HDBK-1797 [m/s], or a
                         level ("none", "light", "moderate", "severe"); each episode draws its
                         own seeded gust history (calm none, breezy light, windy moderate).
                         A (min, max) pair of them (e.g. ("light", "severe")) draws each
                         episode's W20 uniformly from that range (domain randomisation over
                         the intensity; one draw more than a single W20 takes, after the gust
                         seed, so the mean wind and gust seed of every seed are unchanged)
    aero_randomization   relative bound r: every aerodynamic coefficient is scaled by
                         U(1 - r, 1 + r) each episode (0: off; calm 0, breezy and windy 0.2)
    calm_fraction        probability, in [0, 1], that an episode of a condition with a wind
                         field is flown in calm air instead: no mean wind and no turbulence
                         (``wind`` and the aerodynamic randomisation still apply).  0 (the
                         default) draws nothing extra, so the episodes of every seed are those
                         of earlier versions; a mixture for training (``windy`` with 0.5: half
                         the episodes calm)
    spawn_height         (min, max) initial height of C [m] (Table 1: 100, 150)
    spawn_half_extent    initial x, y of C ~ U(-s, s) [m] (Table 1: 150)
    heading_noise        initial heading = towards the world centre + U(-n, n) [deg] (2.5)
    velocity_noise       U(0, n) [m/s] added to each initial velocity component (Table 1: 0.1)
    attitude_noise       U(-n, n) [deg] on canopy and payload roll and pitch (Table 1: 1)
    initial_velocity     "trim-air" (default): start in trimmed glide *relative to the air* --
                         the trim glide velocity along the heading (plus the noise) plus the
                         wind at the start point and time, world frame [m/s], so that a steady
                         wind only translates the calm glide from the first step; "trim": the
                         trim velocity relative to the *ground* (the default before "trim-air"
                         existed: in wind it is off trim by the wind, near stall in a tailwind);
                         "table1": the Table 1 velocity U(0, 0.1) m/s alone, a release from
                         rest.  In calm air "trim-air" and "trim" are the same start.
    flip_threshold       canopy |roll| or |pitch| beyond it ends the episode [deg] (60)
    time_limit           truncation [s]; 90 s outlasts the slowest Table 1 descent (150 m at
                         the slowest sink, 3.46 m/s, takes 43 s)
    """

    n_hazards: int = 75
    semi_axis_range: tuple[float, float] = (10.0, 40.0)
    world_half_extent: float = 250.0
    image_size: tuple[int, int] = (64, 64)
    fovy: float = 60.0
    camera_pitch: float = 0.0
    eta: float = 0.5
    epsilon: float = 0.15
    logistic_scale: float = 10.0
    logistic_slope: float = 7.5
    r_fail: float = -1000.0
    steering_penalty: float = 0.1
    touchdown_margin: float = 0.0
    tailwind_penalty: float = 0.0
    edge_visible: bool = False
    edge_in_reward: bool = True
    frame_stack: int = 4
    control_timestep: float = 0.1
    physics_timestep: float = 0.02
    observation_backend: str = "camera"
    mask_shape: str = "pyramid"
    condition: str = "calm"
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wind_speed: tuple[float, float] | None = None
    wind_direction: tuple[float, float] = (-180.0, 180.0)
    wind_shear: str = "power"
    wind_shear_exponent: float = 1.0 / 7.0
    wind_reference_height: float = 10.0
    turbulence_w20: float | str | tuple | None = None
    aero_randomization: float | None = None
    calm_fraction: float = 0.0
    spawn_height: tuple[float, float] = (100.0, 150.0)
    spawn_half_extent: float = 150.0
    heading_noise: float = 2.5
    velocity_noise: float = 0.1
    attitude_noise: float = 1.0
    initial_velocity: str = "trim-air"
    flip_threshold: float = 60.0
    time_limit: float = 90.0

    def __post_init__(self) -> None:
        if self.condition not in CONDITIONS:
            _fail("condition", self.condition, f"must be one of {sorted(CONDITIONS)}")
        for name, value in CONDITIONS[self.condition].items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        object.__setattr__(self, "turbulence_w20", _turbulence(self.turbulence_w20))
        for name, check in _FIELD_CHECKS.items():
            value = check(name, getattr(self, name))
            if value is not None:                       # a normalised form (tuples of floats)
                object.__setattr__(self, name, value)
        if not self.fovy < 180:
            _fail("fovy", self.fovy, "must be below 180 deg")
        if not self.camera_pitch < self.fovy / 2:
            _fail("camera_pitch", self.camera_pitch,
                  f"must be below fovy / 2 = {self.fovy / 2:g} deg (the ground below in view)")
        if not self.camera_pitch + self.fovy / 2 < 90:
            _fail("camera_pitch", self.camera_pitch,
                  f"must be below 90 - fovy / 2 = {90 - self.fovy / 2:g} deg (every pixel "
                  "sees the ground)")
        if self.spawn_half_extent >= self.world_half_extent:
            _fail("spawn_half_extent", self.spawn_half_extent,
                  f"must be inside the world (world_half_extent = {self.world_half_extent})")
        ratio = self.control_timestep / self.physics_timestep
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            _fail("control_timestep", self.control_timestep,
                  f"must be a whole number of physics steps ({self.physics_timestep} s)")

    @property
    def n_substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(self.control_timestep / self.physics_timestep))

    @classmethod
    def from_kwargs(cls, **kwargs) -> TaskConfig:
        """Like the constructor, but an unknown name is a ValueError naming it."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise ValueError(f"unknown task parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**kwargs)

    @property
    def has_wind_field(self) -> bool:
        """Whether episodes draw a wind field of their own (mean wind or turbulence)."""
        return _draws_wind(self.wind_speed, self.turbulence_w20)

    def to_dict(self) -> dict:
        """Every parameter as plain JSON types (what evaluation records)."""
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in fields(self)}

    def flight_config(self) -> FlightConfig:
        return FlightConfig(timestep=self.physics_timestep, wind=self.wind, scene=True)


# -- field rules: each takes (name, value), raises naming both, or returns a normalised value ----
def _fail(name, value, why):
    raise ValueError(f"task parameter {name} {why}, got {value!r}")


def _number(name, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        _fail(name, value, "must be a finite number")
    return float(value)


def _real(test, why):
    def check(name, value):
        if not test(_number(name, value)):
            _fail(name, value, why)
    return check


def _count(minimum: int, maximum: int | None = None):
    def check(name, value):
        if (isinstance(value, bool) or not isinstance(value, int) or value < minimum
                or (maximum is not None and value > maximum)):
            bound = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
            _fail(name, value, f"must be an integer {bound}")
    return check


def _range(name, value, minimum: float | None = 0.0, closed: bool = False):
    """A (min, max) pair of numbers: min < max, and min > ``minimum`` (``closed``: min <= max
    and min >= ``minimum``; ``minimum`` None: no bound)."""
    try:
        lo, hi = (_number(name, v) for v in value)
    except (TypeError, ValueError):
        _fail(name, value, "must be a pair of numbers")
    if minimum is not None and (lo < minimum if closed else lo <= minimum):
        _fail(name, value, "must be positive" if minimum == 0.0 and not closed
              else f"must be >= {minimum:g}")
    if not (lo <= hi if closed else lo < hi):
        _fail(name, value, "must be a range (min <= max)" if closed
              else "must be a non-empty range (min < max)")
    return (lo, hi)


def _choice(options, why):
    def check(name, value):
        if value not in options:
            _fail(name, value, why)
    return check


def _flag(name, value):
    if not isinstance(value, bool):
        _fail(name, value, "must be true or false")


def _image_size(name, value):
    try:
        rows, cols = value
    except (TypeError, ValueError):
        _fail(name, value, "must be (rows, columns)")
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in (rows, cols)):
        _fail(name, value, "must be two integers")
    if rows < 16 or cols < 16:
        _fail(name, value, "must be at least 16 x 16 pixels")
    return (rows, cols)


def _wind(name, value):
    try:
        wind = tuple(_number(name, w) for w in value)
    except TypeError:
        _fail(name, value, "must be three numbers [m/s]")
    if len(wind) != 3:
        _fail(name, value, "must be three numbers [m/s]")
    return wind


#: the most hazards a task may have: Table 1 has 75, and 1000 of the largest ellipses cover the
#: default world several times over (each is an MJCF geom: 100,000 took 605 s an episode)
MAX_HAZARDS = 1000

_FIELD_CHECKS = {
    "n_hazards": _count(0, MAX_HAZARDS),
    "semi_axis_range": _range,
    "spawn_height": _range,
    **{name: _real(lambda v: v > 0, "must be > 0") for name in (
        "world_half_extent", "fovy", "logistic_scale", "logistic_slope", "control_timestep",
        "physics_timestep", "spawn_half_extent", "flip_threshold", "time_limit",
        "steering_penalty")},
    **{name: _real(lambda v: v >= 0, "must be >= 0") for name in (
        "epsilon", "heading_noise", "velocity_noise", "attitude_noise", "touchdown_margin",
        "tailwind_penalty", "camera_pitch")},
    "aero_randomization": _real(lambda v: 0 <= v < 1, "must be >= 0 and below 1"),
    "calm_fraction": _real(lambda v: 0 <= v <= 1, "must be in [0, 1]"),
    "r_fail": _real(lambda v: v < 0, "must be negative"),
    "eta": _real(lambda v: 0.0 <= v <= 1.0, "must be in [0, 1]"),
    "image_size": _image_size,
    "frame_stack": _count(1),
    "observation_backend": _choice(BACKENDS, f"must be one of {BACKENDS}"),
    "mask_shape": _choice(MASKS, f"must be one of {MASKS}"),
    "initial_velocity": _choice(INITIAL_VELOCITIES,
                                f"must be one of {', '.join(map(repr, INITIAL_VELOCITIES))}"),
    "wind": _wind,
    "wind_speed": lambda name, value: _range(name, value, minimum=0.0, closed=True),
    "wind_direction": lambda name, value: _range(name, value, minimum=None, closed=True),
    "wind_shear": _choice(SHEARS, f"must be one of {SHEARS}"),
    "wind_shear_exponent": _real(lambda v: 0 <= v <= 1, "must be in [0, 1]"),
    "wind_reference_height": _real(lambda v: v > 0, "must be > 0 [m]"),
    "edge_visible": _flag,
    "edge_in_reward": _flag,
}


def as_flown(task: dict) -> dict:
    """A recorded task dict (``TaskConfig.to_dict``, perhaps written before later parameters
    existed) as the episodes it names, for telling whether two records flew the same episodes:
    the parameters it lacks at their defaults, and ``initial_velocity`` "trim-air" as "trim"
    where it meets no moving air (no steady ``wind``, no wind field), since the two trim
    starts are then the same start, bit for bit."""
    flown = {**TaskConfig().to_dict(), **task}
    still = not _draws_wind(flown["wind_speed"], flown["turbulence_w20"]) and not any(flown["wind"])
    if still and flown["initial_velocity"] == "trim-air":
        flown["initial_velocity"] = "trim"
    return flown


def _draws_wind(wind_speed, turbulence_w20) -> bool:
    """Whether a task of these (mean wind speed range [m/s], W20 [m/s] or its (min, max)
    range) draws a wind field."""
    top = max(turbulence_w20) if isinstance(turbulence_w20, (tuple, list)) else turbulence_w20
    return wind_speed[1] > 0 or top > 0


def _turbulence(value):
    """``turbulence_w20`` normalised: a W20 [m/s] >= 0 as a float, or a (min, max) range of
    them as a pair of floats (min <= max); a level name stands for its W20."""
    def w20(v):
        if isinstance(v, str):
            if v not in TURBULENCE_W20:
                _fail("turbulence_w20", value,
                      f"must be a W20 [m/s] or one of {sorted(TURBULENCE_W20)}")
            return TURBULENCE_W20[v]
        if _number("turbulence_w20", v) < 0:
            _fail("turbulence_w20", value, "must be >= 0 [m/s]")
        return float(v)
    if isinstance(value, (tuple, list)):
        if len(value) != 2:
            _fail("turbulence_w20", value, "must be a W20, a level or a (min, max) pair of them")
        lo, hi = (w20(v) for v in value)
        if lo > hi:
            _fail("turbulence_w20", value, "must be a range (min <= max)")
        return (lo, hi)
    return w20(value)
