"""The training configuration: ``TrainConfig``, whose defaults are the base recipe.

A recipe file (``training/configs/*.toml``) holds only the fields that differ from these
defaults; ``training/configs/default.toml`` (the base recipe) holds none.  The base recipe
trained the calm-air policy ``policies/sac_calm``; the shipped policy's recipe
(``training/configs/windy_shipped_teacher.toml``, its ``metadata.json`` names it) starts from
that one and is itself such an override.  Every field is
checked on construction by the table ``_FIELD_CHECKS`` (one rule per field) and the cross-field
rules of ``_cross_checks``; a bad value is a ``ValueError`` naming the field and the value.
The recipe itself (what each field does) is described in ``alhat_mj.learning`` and
``docs/task.md``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..checks import integer_parameter
from ..task import seeds

__all__ = ["TrainConfig", "REMOVED_FIELDS"]

#: fields of earlier versions whose experiments were removed from the code (their code is at
#: commit 2c5a766, in main's history), with the value that means "off": a saved config
#: holding that value still loads, another value is refused
REMOVED_FIELDS = {"last_action": False, "critic_state": False, "residual": ""}
_ARCHIVE_COMMIT = "2c5a766"


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of a training run; the defaults are the base recipe.

    Every field, with its unit or meaning:

    total_steps       agent decisions to train for (x ``action_repeat`` = env steps of 0.1 s)
    seed              seed of the run (networks, exploration, training env)
    env               task parameters of the training env (``alhat_mj.task.TaskConfig`` fields);
                      the analytic backend is the fast equivalent of the camera
    action_repeat     env steps each decision holds (rewards summed): 2 = decisions every 0.2 s
    pool              average-pooling factor of the frames (2: 64 x 64 -> 32 x 32)
    history           earlier frames kept in front of the stack, env steps back from the latest
                      frame, increasing ((10, 30, 60, 100): 1, 3, 6, 10 s ago; () = none)
    wind_estimate     the agent also sees its own wind estimate: two constant planes in front
                      of its frames (``view.WindPlanes``: the drift heuristic's estimate from
                      the ground's motion between its own frames and its own commands — a
                      function of what a frames-only vehicle has, no wind or state is read)
    wind_estimate_params  keyword arguments of that estimate (``DriftEstimate``; {} = the drift
                      heuristic's own, as the session-15 policy; ``DriftEstimate.STEADY`` =
                      the refined one: longer baseline, frame values, turning air velocity)
    ground_map        the agent also sees its map of the ground its frames have shown: one
                      plane in front of the wind planes (``baselines.seen_ground.GroundMap``:
                      placed by dead reckoning on its wind estimate and its own commands,
                      registered on its frames; needs wind_estimate)
    critic_wind       asymmetric critics (Pinto et al. 2018): the critics also see the true
                      wind at the canopy (heading frame), two constant planes in front of all
                      the others (``view.TrueWindPlanes``), read from the simulator in
                      training only; the actor's encoder drops them (``networks``) and a
                      saved policy is fed zeros there, so the policy stays frames-only
    buffer_size       replay buffer transitions
    batch_size        transitions per gradient step
    learning_rate     Adam step size of actor, critics and temperature
    gamma             discount per decision
    tau               Polyak coefficient of the target critics
    train_freq        decisions between gradient-step rounds
    gradient_steps    gradient steps per round
    learning_starts   decisions before the first gradient step
    n_steps           n of the n-step returns
    ent_coef          SAC temperature ("auto_0.1": learnt, initial value 0.1)
    channels          output channels of the encoder's 3 convolutions
    features_dim      width of the encoder's LayerNorm + tanh bottleneck
    net_arch          hidden layers of the actor and critic heads
    shift             random-shift augmentation of sampled observations [px]
    drq               the critic owns the encoder and the actor sees detached features (DrQ);
                      false: actor and critics each train their own encoder
    torch_threads     torch threads of the training process
    device            where the networks train: "auto" (a CUDA GPU if torch sees one, else
                      the CPU), "cpu", "cuda" or "cuda:N" (refused if torch sees no GPU)
    n_envs            training envs stepped side by side (stable-baselines3 ``SubprocVecEnv``,
                      one process each; 1 = in the training process).  Every vector step
                      stores n_envs transitions and counts n_envs decisions, so total_steps,
                      eval_every, checkpoint_every and learning_starts keep their meaning;
                      gradient_steps is multiplied by n_envs to keep the updates per stored
                      transition, and train_freq counts vector steps
    eval_every        decisions between validations (each keeps its model, ``model_N.zip``)
    eval_episodes     validation episodes, seeds ``eval_seed`` ... (``task.seeds.VALIDATION``)
    eval_seed         first validation seed
    checkpoint_every  decisions between checkpoints (model, replay buffer, loop state)
    demo_policy       what flies the demonstrations: a frames-only baseline, "shipped" (the
                      shipped policy), a committed policy's name (a folder of ``policies/``,
                      e.g. "sac_calm") or a saved policy's folder ("" = none)
    demo_policy_calm  the same for the demonstration episodes drawn in calm air (no wind of any
                      kind: e.g. the calm_fraction episodes of a windy mixture) instead of
                      demo_policy ("" = demo_policy flies them all).  Which air an episode
                      drew is read from the env for this choice only: the demonstrations stay
                      data, the agent still sees frames only
    demo_episodes     demonstration episodes, seeds ``demo_seed`` ...
    demo_seed         first demonstration seed (``task.seeds.DEMONSTRATIONS``)
    demo_fraction     fraction of every batch drawn from the demonstrations, in [0, 1)
    demo_safe_only    keep only the demonstration episodes that landed safely (filtered
                      behaviour cloning, "%BC" of Chen et al. 2021): for a teacher that fails
                      often, e.g. the image heuristic in wind
    demo_rescues      a rescue file (``learning.rescues``: other policies' safe flights of
                      episodes a policy failed, kept as their brake commands), flown again in
                      the training env's view before training and added to the
                      demonstrations, each flight from its ``start`` on (a takeover file's:
                      from the takeover; "" = none; needs demo_policy)
    demo_rescues_bc   whether the rescues join the demonstrations and so the behaviour-cloning
                      term (True) or go into the agent's own replay buffer before its first
                      step, as reinforcement-learning data only (False: the critics learn
                      what they lead to, the actor is not cloned to them; needs n_envs 1)
    bc_weight         weight of the behaviour-cloning term on the demonstration rows (0 = none;
                      0.4 is TD3+BC's alpha = 2.5)
    geometry_weight   weight of the auxiliary loss on the actor's encoder: a head on its
                      features regresses the simulator's touchdown geometry (hazard clearance
                      and world-edge distance of the touchdown point after turns of 0, +-45,
                      +-90 and 180 deg, wind drift included; the wind in the heading frame;
                      the height), on the batch's own rows, with the behaviour-cloning term's
                      mean|Q| normalisation (``learning.auxiliary``; 0 = none).  Training only:
                      the policy still sees frames only
    init_policy       start from a saved policy's weights (actor, critics and target critics of a
                      policy folder in the safetensors format, e.g. ``policies/sac_default``,
                      or a committed policy's name, e.g. "sac_calm"; "shipped" = the shipped
                      policy; "" = fresh networks): fine-tuning.  Its
                      network and observation layout must be this config's; the temperature,
                      the optimisers and the replay buffer start afresh
    """

    total_steps: int = 60_000
    seed: int = 0
    env: dict = field(default_factory=lambda: {"observation_backend": "analytic"})
    action_repeat: int = 2
    pool: int = 2
    history: tuple[int, ...] = (10, 30, 60, 100)
    wind_estimate: bool = False
    wind_estimate_params: dict = field(default_factory=dict)
    ground_map: bool = False
    critic_wind: bool = False
    buffer_size: int = 100_000
    batch_size: int = 128
    learning_rate: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.01
    train_freq: int = 2
    gradient_steps: int = 1
    learning_starts: int = 2_000
    n_steps: int = 3
    ent_coef: str = "auto_0.1"
    channels: tuple[int, int, int] = (16, 32, 32)
    features_dim: int = 50
    net_arch: tuple[int, ...] = (256, 256)
    shift: int = 2
    drq: bool = False
    torch_threads: int = 1
    device: str = "auto"
    n_envs: int = 1
    eval_every: int = 6_000
    eval_episodes: int = seeds.VALIDATION.count
    eval_seed: int = seeds.VALIDATION.start
    checkpoint_every: int = 6_000
    demo_policy: str = "image-heuristic"
    demo_policy_calm: str = ""
    demo_episodes: int = seeds.DEMONSTRATIONS.count
    demo_seed: int = seeds.DEMONSTRATIONS.start
    demo_fraction: float = 0.5
    demo_safe_only: bool = False
    demo_rescues: str = ""
    demo_rescues_bc: bool = True
    bc_weight: float = 0.4
    geometry_weight: float = 0.0
    init_policy: str = ""

    def __post_init__(self):
        for name, check in _FIELD_CHECKS.items():
            value = check(name, getattr(self, name))
            object.__setattr__(self, name, value)
        for ok, message in _cross_checks(self):
            if not ok:
                raise ValueError(f"training parameter {message}")

    @classmethod
    def from_dict(cls, data: dict, source: str = "config") -> TrainConfig:
        """A config from a mapping of fields (a recipe file's, a run's ``config.json``, a
        policy's metadata); unknown keys are a ValueError naming them, and so are the fields of
        removed experiments (``REMOVED_FIELDS``) unless they hold their "off" value."""
        data = dict(data)
        if not data.get("residual"):
            data.pop("residual_scale", None)
        for name, off in REMOVED_FIELDS.items():
            if name in data and data.pop(name) != off:
                raise ValueError(f"{source}: parameter {name} belongs to an experiment removed "
                                 f"from the code (find it at commit {_ARCHIVE_COMMIT}: "
                                 f"git show {_ARCHIVE_COMMIT}:PATH)")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"{source}: unknown parameter(s) {unknown}")
        return cls(**data)

    @classmethod
    def from_file(cls, path: str | Path) -> TrainConfig:
        """Read a TOML recipe: the defaults with the file's fields replaced."""
        from ..resources import recipe_path
        path = recipe_path(path)
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"config file {path} is not valid TOML: {exc}") from None
        return cls.from_dict(data, source=f"config file {path}")

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types (tuples as lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))


# -- field rules: each takes (name, value) and returns the value to keep or raises ----------
def _fail(name, value, why):
    raise ValueError(f"training parameter {name} must be {why}, got {value!r}")


def _integer(minimum: int) -> Callable:
    def check(name, value):
        return integer_parameter(f"training parameter {name}", value, minimum)
    return check


def _real(test: Callable[[float], bool], why: str) -> Callable:
    def check(name, value):
        if (isinstance(value, bool) or not isinstance(value, numbers.Real)
                or not math.isfinite(value) or not test(value)):
            _fail(name, value, why)
        return value
    return check


def _boolean(name, value):
    if not isinstance(value, bool):
        raise ValueError(f"training parameter {name} must be true or false, got {value!r}")
    return value


def _integers(length: int | None) -> Callable:
    def check(name, value):
        items = tuple(value) if isinstance(value, (list, tuple)) else None
        if (items is None or (length is not None and len(items) != length) or not items
                or any(isinstance(k, bool) or not isinstance(k, int) or k < 1 for k in items)):
            count = f"{length} " if length else ""
            _fail(name, value, f"a list of {count}integers >= 1")
        return items
    return check


def _history(name, value):
    lags = tuple(value) if isinstance(value, (list, tuple)) else None
    if lags is None or any(isinstance(k, bool) or not isinstance(k, int) or k < 1
                           for k in lags) or list(lags) != sorted(set(lags)):
        _fail(name, value, "increasing integers >= 1 (env steps back)")
    return lags


def _table(name, value):
    if not isinstance(value, dict):
        raise ValueError(f"training parameter {name} must be a table of task parameters, "
                         f"got {value!r}")
    return value


def _estimate_params(name, value):
    if not isinstance(value, dict):
        raise ValueError(f"training parameter {name} must be a table of DriftEstimate "
                         f"arguments, got {value!r}")
    if value:                         # {} is the default estimate: nothing to check
        from ..baselines.drift import DriftEstimate
        try:
            DriftEstimate(**value)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"training parameter {name}: {exc}") from None
    return dict(value)


def _demo_policy(name, value):
    from ..baselines import BASELINES
    from ..resources import POLICIES

    # a policy folder is looked for when the demonstrations are flown (as init_policy's)
    def committed():
        return sorted(p.name for p in POLICIES.iterdir() if p.is_dir())

    if not isinstance(value, str) or not (value in ("", "shipped") or value in BASELINES
                                          or "/" in value or value in committed()):
        _fail(name, value, f"one of {sorted(BASELINES)}, \"shipped\", a committed policy "
                           f"({', '.join(committed())}), a policy folder (a path with /) or \"\"")
    return value


def _rescue_file(name, value):
    if not isinstance(value, str) or not (value == "" or value.endswith(".npz")):
        _fail(name, value, 'a rescue file (.npz, learning.rescues) or ""')
    return value


def _init_policy(name, value):
    if not isinstance(value, str):
        _fail(name, value, 'a policy folder, "shipped" or ""')
    return value


def _device(name, value):
    if not (isinstance(value, str) and (value in ("auto", "cpu", "cuda") or (
            value.startswith("cuda:") and value[5:].isdigit()))):
        _fail(name, value, '"auto", "cpu", "cuda" or "cuda:N"')
    return value


def _temperature(name, value):
    fixed = (isinstance(value, numbers.Real) and not isinstance(value, bool)
             and math.isfinite(value) and value > 0)
    if not (fixed or (isinstance(value, str) and value.startswith("auto"))):
        _fail(name, value, '"auto", "auto_<initial value>" or a fixed value > 0')
    return value


_FIELD_CHECKS: dict[str, Callable] = {
    **{name: _integer(1) for name in (
        "total_steps", "action_repeat", "pool", "buffer_size", "batch_size", "train_freq",
        "gradient_steps", "n_steps", "features_dim", "torch_threads", "eval_every", "n_envs",
        "eval_episodes", "checkpoint_every")},
    **{name: _integer(0) for name in (
        "learning_starts", "shift", "seed", "eval_seed", "demo_episodes", "demo_seed")},
    "learning_rate": _real(lambda v: v > 0, "> 0"),
    "tau": _real(lambda v: v > 0, "> 0"),
    "gamma": _real(lambda v: 0 < v <= 1, "in (0, 1]"),
    "demo_fraction": _real(lambda v: 0 <= v < 1, "in [0, 1)"),
    "bc_weight": _real(lambda v: v >= 0, "a number >= 0"),
    "geometry_weight": _real(lambda v: v >= 0, "a number >= 0"),
    "history": _history,
    "channels": _integers(3),
    "net_arch": _integers(None),
    "drq": _boolean,
    "demo_safe_only": _boolean,
    "wind_estimate": _boolean,
    "wind_estimate_params": _estimate_params,
    "ground_map": _boolean,
    "critic_wind": _boolean,
    "env": _table,
    "demo_policy": _demo_policy,
    "demo_policy_calm": _demo_policy,
    "ent_coef": _temperature,
    "device": _device,
    "init_policy": _init_policy,
    "demo_rescues": _rescue_file,
    "demo_rescues_bc": _boolean,
}


def _cross_checks(c: TrainConfig):
    """(holds, message) of every rule that ties fields together."""
    demos = c.demo_episodes
    return [
        *((c_value % c.n_envs == 0,
           f"{c_name} {c_value} must be a multiple of n_envs {c.n_envs} (the vector env counts "
           f"n_envs decisions per step)")
          for c_name, c_value in (("eval_every", c.eval_every),
                                  ("checkpoint_every", c.checkpoint_every))),
        (not seeds.TEST.overlaps(c.eval_seed, c.eval_episodes),
         f"eval_seed {c.eval_seed} (with eval_episodes {c.eval_episodes}) overlaps the "
         f"{seeds.TEST}"),
        (not c.demo_policy or c.demo_episodes >= 1,
         f"demo_episodes must be >= 1 with demo_policy {c.demo_policy!r}, got "
         f"{c.demo_episodes!r}"),
        (not c.demo_policy_calm or c.demo_policy,
         f"demo_policy_calm {c.demo_policy_calm!r} needs demo_policy (the teacher of the other "
         f"episodes)"),
        (not c.demo_rescues or c.demo_policy,
         f"demo_rescues {c.demo_rescues!r} needs demo_policy (the rescues join its "
         f"demonstrations)"),
        (c.demo_rescues_bc or (c.demo_rescues and c.n_envs == 1 and c.geometry_weight == 0),
         "demo_rescues_bc = false needs demo_rescues, n_envs 1 and geometry_weight 0 (the "
         "rescues go into the agent's own replay buffer)"),
        (c.bc_weight == 0 or (c.demo_policy and c.demo_fraction > 0),
         f"bc_weight {c.bc_weight!r} needs demonstrations (demo_policy and demo_fraction > 0)"),
        (not seeds.TEST.overlaps(c.demo_seed, demos),
         f"demo_seed {c.demo_seed} (with demo_episodes {c.demo_episodes}) overlaps the "
         f"{seeds.TEST}"),
        (not c.wind_estimate_params or c.wind_estimate,
         f"wind_estimate_params {c.wind_estimate_params!r} needs wind_estimate = true"),
        (not (c.critic_wind and c.drq),
         "critic_wind = true needs drq = false (DrQ's actor reads the critic's encoder, which "
         "sees the true wind)"),
        (not c.ground_map or c.wind_estimate,
         "ground_map = true needs wind_estimate = true (the map is placed by the wind "
         "estimate's dead reckoning)"),
        (not seeds.SeedRange("validation", c.eval_seed, c.eval_episodes).overlaps(
            c.demo_seed, demos),
         f"demo_seed {c.demo_seed} (with demo_episodes {c.demo_episodes}) overlaps the "
         f"validation seeds"),
    ]
