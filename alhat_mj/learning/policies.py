"""Loading policies by name or path — the baselines, saved SAC models, the shipped policy —
and shipping a training run's model.

A shipped SAC policy is a folder holding ``policy.safetensors`` and ``metadata.json``
(``policy_file``: weights that cannot execute code, their hash, the training config, seed, env
id, the commit it was trained at, the frames the model expects ``env_observation_shape`` and the
observation layout).  ``load_policy`` checks them against the env it will act in, rebuilds the
network from this package's code, builds the agent's view from the config (``view.agent_view``)
and refuses a policy whose observation space is not that view's, all with a one-line
``PolicyLoadError``.

A training run's models (``model_N.zip``, ``best_model.zip``: stable-baselines3 archives, which
are cloudpickled) and a folder holding a ``model.zip`` load too, as trusted input: only load the
archives you trained yourself.
"""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

from ..baselines import BASELINES, make_baseline
from ..resources import POLICIES, SHIPPED_NAME, policy_path
from ..task.config import TaskConfig
from .agent import agent_for, load_model, resolve_device
from .config import TrainConfig
from .ensemble import ensemble_members, is_ensemble, load_ensemble
from .gated import is_gated, load_gated
from .guided import guided_policy, is_guided, load_guided
from .limited import is_limited, limited_policy, load_limited
from .policy_file import WEIGHTS_FILE, read_policy, write_policy
from .view import GroundMap, TrueWindPlanes, WindPlanes, agent_view, frame_space

__all__ = ["PolicyLoadError", "SHIPPED_POLICY", "DEFAULT_RECIPE", "load_policy", "run_metadata",
           "policy_camera", "trained_camera", "CAMERA_FIELDS",
           "policy_with_estimate",
           "ship_policy", "convert_policy", "init_from_policy"]

#: the shipped trained policy (committed)
SHIPPED_POLICY = POLICIES / SHIPPED_NAME
#: the base recipe (the ``TrainConfig`` defaults): ``ship_policy``'s default recipe
DEFAULT_RECIPE = "training/configs/default.toml"


#: the policies made of policies that ``load_policy`` loads: (is a folder one, its loader)
COMPOSITES = ((is_gated, load_gated), (is_ensemble, load_ensemble), (is_guided, load_guided),
              (is_limited, load_limited))


class PolicyLoadError(ValueError):
    """A policy could not be loaded (missing file, corrupt zip, wrong observation space)."""


def load_policy(name_or_path: str | Path | None = None, env_kwargs: dict | None = None,
                seed: int = 0, device: str = "cpu", any_camera: bool = False):
    """A policy object (``name``, ``reset(env)``, ``act(obs, env)``).

    ``name_or_path``: a baseline name (``alhat_mj.baselines.BASELINES``), a shipped policy
    folder (or its ``policy.safetensors``), a gated, an ensemble or a critic-guided policy's
    folder (``gated``, ``ensemble``, ``guided``), a folder with a ``model.zip`` and metadata
    (trusted input), a training run's folder (its ``best_model.zip``) or one of its models
    (``model_N.zip``, ``final_model.zip``, ...; metadata from the run's config and state, as
    ``ship_policy`` would write them), or None for the shipped policy.
    ``env_kwargs`` are the task parameters of the env it will act in.  ``device``: where the
    network acts ("cpu", the fastest for one frame stack at a time; "cuda", "auto").  A saved
    policy flown with a camera (``CAMERA_FIELDS``: angle of view ``fovy``, tilt ``camera_pitch``,
    ``edge_visible``)
    other than the one it was trained with is refused (a 60 deg policy sees hazards at half
    their size through a 120 deg camera and lands worse, EXPERIMENTS.md, session 18) unless
    ``any_camera`` (a teacher flown so on purpose).
    """
    if name_or_path is not None and str(name_or_path) in BASELINES:
        return make_baseline(str(name_or_path), seed=seed)
    if name_or_path is not None:
        path = policy_path(name_or_path)
        for is_kind, load in COMPOSITES:
            if is_kind(path):
                return load(path, env_kwargs, device)
    model_file, folder, meta = _locate(name_or_path)
    try:
        config = TrainConfig.from_dict(meta.get("config") or {}, source=f"policy {folder}")
        expected = tuple(meta["env_observation_shape"])
    except (ValueError, KeyError, TypeError) as exc:
        raise PolicyLoadError(f"policy {folder}: its metadata is unreadable ({exc})") from None
    for name in ("pool", "action_repeat"):
        if name in meta and meta[name] != getattr(config, name):
            raise PolicyLoadError(f"policy {folder}: metadata {name} {meta[name]!r} contradicts "
                                  f"its config's {getattr(config, name)!r}")
    if not any_camera:
        _check_camera(folder, meta, env_kwargs)
    space = frame_space(env_kwargs)
    if space.shape != expected:
        raise PolicyLoadError(f"policy {folder} was trained for observations of shape "
                              f"{expected}, the env gives {space.shape}")
    model = _read_network(model_file, folder, meta, config, space, resolve_device(device))
    want = agent_view(config, space).observation_space.shape
    if tuple(model.observation_space.shape) != want:
        raise PolicyLoadError(f"policy {model_file}: the model expects "
                              f"{tuple(model.observation_space.shape)} but its metadata "
                              f"implies {want}")
    return agent_for(model, config, name=meta.get("name", folder.name), space=space)


#: the task parameters that shape what the camera shows without changing the frames' shape: a
#: saved policy is flown with its training values of them (``policy_camera``, ``load_policy``)
CAMERA_FIELDS = ("fovy", "camera_pitch", "edge_visible")


def trained_camera(meta: dict) -> dict:
    """The ``CAMERA_FIELDS`` of the env a saved policy's metadata says it was trained in (the
    task defaults — Table 1's 60 deg, no visible edge — where its env parameters set none)."""
    env = meta.get("env_kwargs") or {}
    return {k: env.get(k, getattr(TaskConfig, k)) for k in CAMERA_FIELDS}


def policy_camera(name_or_path=None) -> dict:
    """The camera task parameters a policy is flown with where the caller sets none: those of
    ``trained_camera`` that differ from the task's defaults (``{"fovy": 120.0}``), ``{}`` for
    a baseline, a gated policy or a policy of the default camera.  ``evaluate_named`` and
    ``render_episode`` put it under the caller's own task parameters, so a policy is flown with
    the camera it was trained with unless the caller says otherwise (and ``load_policy`` then
    refuses it).  An ensemble's is its first member's (``load_policy`` refuses members that
    were trained with another), a critic-guided or brake-limited policy's its policy's."""
    path = policy_path(name_or_path) if name_or_path is not None else None
    inner_of = ((is_ensemble, lambda p: ensemble_members(p)[0][0]),
                (is_guided, lambda p: guided_policy(p)[0]),
                (is_limited, lambda p: limited_policy(p)[0]))
    kind = next((inner for is_kind, inner in inner_of if path is not None and is_kind(path)), None)
    if kind is not None:
        try:
            inner = kind(path)
        except PolicyLoadError:
            return {}               # load_policy reports what is wrong with it
        return policy_camera(inner)
    if name_or_path is not None and (str(name_or_path) in BASELINES
                                     or is_gated(policy_path(name_or_path))):
        return {}
    try:
        camera = trained_camera(_locate(name_or_path)[2])
    except (PolicyLoadError, OSError, ValueError):
        return {}                   # load_policy reports what is wrong with it
    return {k: v for k, v in camera.items() if v != getattr(TaskConfig, k)}


def _check_camera(folder: Path, meta: dict, env_kwargs: dict | None) -> None:
    """Refuse to fly a policy with a camera other than its training one."""
    def text(value):                       # as --set takes it
        return str(value).lower() if isinstance(value, bool) else f"{value:g}"
    acting = TaskConfig.from_kwargs(**(env_kwargs or {}))
    for name, trained in trained_camera(meta).items():
        if getattr(acting, name) != trained:
            what = (f"a {trained:g} deg camera" if name == "fovy"
                    else f"{name}={text(trained)}")
            raise PolicyLoadError(f"policy {folder} was trained with {what}, the env has "
                                  f"{name}={text(getattr(acting, name))} (pass the task "
                                  f"parameter {name}={text(trained)})")


def _read_network(model_file: Path, folder: Path, meta: dict, config: TrainConfig, space,
                  device: str = "cpu"):
    """The SB3 policy network in ``model_file`` (safetensors, or a trusted SB3 archive), on
    ``device``."""
    if model_file.name == WEIGHTS_FILE:
        try:
            return read_policy(folder, meta, config, space).to(device)
        except ValueError as exc:
            raise PolicyLoadError(f"policy {folder}: {exc}") from None
    if not zipfile.is_zipfile(model_file):
        raise PolicyLoadError(f"policy {model_file} is not a valid zip file (corrupt or truncated)")
    try:
        return load_model(model_file, config, device=device).policy
    except Exception as exc:      # noqa: BLE001 - any failure of the SB3 loader is one message
        raise PolicyLoadError(f"policy {model_file} could not be loaded: "
                              f"{type(exc).__name__}: {exc}") from None


def _locate(name_or_path) -> tuple[Path, Path, dict]:
    """(model file, its folder, its metadata) of a saved policy or a training run's model."""
    path = policy_path(name_or_path) if name_or_path is not None else SHIPPED_POLICY
    folder = path.parent if path.suffix in (".zip", ".safetensors") else path
    run = _is_run(folder) and not (folder / "metadata.json").is_file()
    if path.suffix in (".zip", ".safetensors"):
        model_file = path
    elif (path / WEIGHTS_FILE).is_file() or not (path / "model.zip").is_file() and not run:
        model_file = path / WEIGHTS_FILE
    else:
        model_file = path / ("best_model.zip" if run else "model.zip")
    if not model_file.is_file():
        known = ", ".join(sorted(BASELINES))
        raise PolicyLoadError(f"policy {str(name_or_path)!r} is neither a baseline ({known}) nor "
                              f"a saved policy: {model_file} does not exist")
    meta_file = folder / "metadata.json"
    if not meta_file.is_file() and not run:
        raise PolicyLoadError(f"policy {folder}: metadata.json is missing next to "
                              f"{model_file.name} (and it is not a training run's folder)")
    try:
        meta = run_metadata(folder, model_file.name) if run else json.loads(meta_file.read_text())
    except (ValueError, KeyError, TypeError, OSError) as exc:
        what = "the run's config.json / state.json are" if run else "metadata.json is"
        raise PolicyLoadError(f"policy {folder}: {what} unreadable ({exc})") from None
    return model_file, folder, meta


def _is_run(folder: Path) -> bool:
    """Whether ``folder`` is a training run's output folder (``alhat_mj.learning.train``)."""
    return (folder / "config.json").is_file() and (folder / "state.json").is_file()


def run_metadata(run: str | Path, which: str = "best_model.zip",
                 recipe: str = DEFAULT_RECIPE) -> dict:
    """The metadata of the model ``which`` of the training run in ``run`` (config, the recipe
    file it came from, seed, env, commit, demonstrations, its validation row)."""
    run = Path(run)
    config = json.loads((run / "config.json").read_text())
    state = json.loads((run / "state.json").read_text())
    cfg = TrainConfig.from_dict(config, source=f"run {run}")
    # the validation row of the model shipped: best_model.zip -> the run's best; model_N.zip ->
    # the row at N decisions (runs keep one model per point of their curve)
    curve = state.get("curve") or []
    validation = state.get("best") if which == "best_model.zip" else None
    if which.startswith("model_") and which.endswith(".zip"):
        at = which[len("model_"):-len(".zip")]
        validation = next((r for r in curve if str(r.get("decisions")) == at), None)
    return dict(name="sac", source=str(which), config=config, seed=cfg.seed,
                env_kwargs=cfg.env, env_observation_shape=list(frame_space(cfg.env).shape),
                pool=cfg.pool, action_repeat=cfg.action_repeat,
                provenance=state.get("provenance"), best_validation=state.get("best"),
                validation=validation,
                trained_decisions=state.get("num_timesteps"), wall_s=state.get("wall_s"),
                peak_rss_mb=state.get("peak_rss_mb"), recipe=recipe,
                demonstrations=state.get("demonstrations"), resumed=state.get("resumed", []),
                init_policy=state.get("init_policy"))


def ship_policy(run: str | Path, dest: str | Path = SHIPPED_POLICY,
                which: str = "best_model.zip", recipe: str = DEFAULT_RECIPE) -> Path:
    """Write a run's model ``which`` into ``dest`` as a policy file (``policy_file``: weights
    and metadata, ``run_metadata``) with the run's curve."""
    run, dest = Path(run), Path(dest)
    meta = run_metadata(run, which, recipe)
    config = TrainConfig.from_dict(meta["config"], source=f"run {run}")
    model = load_model(run / which, config, device="cpu")  # the run's own archive: trusted
    write_policy(model.policy, config, frame_space(config.env), dest, meta)
    if (run / "curve.csv").is_file():
        shutil.copyfile(run / "curve.csv", dest / "curve.csv")
    return dest


def policy_with_estimate(source: str | Path, dest: str | Path, params: dict) -> Path:
    """Write into ``dest`` the policy ``source`` (a folder or a committed policy's name) with
    the same weights and another wind estimate (``TrainConfig.wind_estimate_params``
    ``params``): the network is unchanged, its two wind planes are computed otherwise.  The
    metadata records where it came from (``estimate_from``: folder and weights' SHA-256)."""
    folder, dest = policy_path(str(source)), Path(dest)
    meta = json.loads((folder / "metadata.json").read_text())
    saved = TrainConfig.from_dict(meta.get("config") or {}, source=f"policy {folder}")
    if not saved.wind_estimate:
        raise ValueError(f"policy {folder} has no wind planes (wind_estimate false): "
                         f"wind_estimate_params {params!r} would change nothing")
    config = TrainConfig.from_dict({**saved.to_dict(), "wind_estimate_params": dict(params)},
                                   source="wind_estimate_params")
    policy = read_policy(folder, meta, saved, frame_space(saved.env))
    origin = dict(folder=str(folder), sha256=meta["weights"]["sha256"])
    write_policy(policy, config, frame_space(config.env), dest,
                 dict(meta, estimate_from=origin))
    return dest


def convert_policy(folder: str | Path) -> Path:
    """Write the policy file (``policy.safetensors`` and the metadata fields of ``policy_file``)
    of a policy folder saved as an SB3 ``model.zip`` with ``metadata.json`` (the format before
    policy files; trusted input: the archive is unpickled).  The ``model.zip`` is left in place
    (delete it once the converted policy is checked)."""
    folder = Path(folder)
    model_file, _, meta = _locate(folder / "model.zip")
    config = TrainConfig.from_dict(meta.get("config") or {}, source=f"policy {folder}")
    model = load_model(model_file, config, device="cpu")
    write_policy(model.policy, config, frame_space(config.env), folder, meta)
    return folder


#: the fields that shape the network and its input: a policy whose weights start a run
#: (``TrainConfig.init_policy``) must have the run's values of all of them.  ``action_repeat``
#: is not one: the frame stack and history lags count env steps, so a network decides at any
#: period on the same input (``AgentView.set_decision_period``; a run records the period its
#: start was trained at)
NETWORK_FIELDS = ("channels", "features_dim", "net_arch", "drq", "history", "pool",
                  "wind_estimate", "ground_map", "critic_wind")


def init_from_policy(model, config: TrainConfig) -> dict:
    """Load the weights of the policy folder ``config.init_policy`` ("shipped": the shipped
    policy) into the new SB3 ``model`` built for ``config``: actor, critics and target critics
    (fine-tuning; the temperature, optimisers and replay buffer stay fresh).  Only the
    safetensors format is read (it runs no code).  A folder that is not a policy, a hash or
    header that does not match, or a network or observation layout other than ``config``'s is
    a ValueError naming ``init_policy``.  One difference is bridged: a policy without the wind
    planes, the seen-ground plane or the critics' true-wind planes starts a run with them
    (``wind_estimate``, ``ground_map``, ``critic_wind``) — the first convolutions that read
    them gain zero weights for the planes (``_widen_for_planes``; with ``critic_wind`` only
    the critics'), so the new network acts and rates exactly as the saved one until training
    moves them.  Returns what was loaded (folder, SHA-256, the
    config's training recipe, whether it was widened) for the run's state."""
    name = config.init_policy
    folder = policy_path(name)
    where = f"training parameter init_policy {name!r}"
    if not ((folder / WEIGHTS_FILE).is_file() and (folder / "metadata.json").is_file()):
        raise ValueError(f"{where}: {folder} is not a policy folder ({WEIGHTS_FILE} and "
                         f"metadata.json; a training run's model becomes one with "
                         f"alhat_mj.learning.ship_policy)")
    try:
        meta = json.loads((folder / "metadata.json").read_text())
        saved = TrainConfig.from_dict(meta.get("config") or {}, source=f"{folder}/metadata.json")
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{where}: {exc}") from None
    added = {k: n for k, n in (("wind_estimate", WindPlanes.PLANES),
                               ("ground_map", GroundMap.PLANES),
                               ("critic_wind", TrueWindPlanes.PLANES))
             if getattr(config, k) and not getattr(saved, k)}
    differ = [f"{k} {getattr(saved, k)!r} (this run: {getattr(config, k)!r})"
              for k in NETWORK_FIELDS if getattr(saved, k) != getattr(config, k)
              and k not in added]
    if differ:
        raise ValueError(f"{where}: its network differs from this run's in "
                         + ", ".join(differ))
    try:
        policy = read_policy(folder, meta, saved, frame_space(config.env))
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    weights = policy.state_dict()
    if added:
        weights = _widen_for_planes(weights, model.policy.state_dict(), sum(added.values()))
    model.policy.load_state_dict(weights, strict=True)
    return dict(folder=str(folder), sha256=meta["weights"]["sha256"], widened=bool(added),
                trained_on=saved.env, trained_decisions=meta.get("trained_decisions"),
                trained_action_repeat=saved.action_repeat)


def _widen_for_planes(weights: dict, target: dict, planes: int) -> dict:
    """``weights`` of a network without the first ``planes`` input planes of ``target`` (the
    same network with them: ``view.GroundMap``'s, ``view.WindPlanes``', in front of the
    frames): every tensor that takes the observation (the encoders' first convolutions,
    (out, c, 3, 3)) gains zero weights for channels 0 .. planes - 1; every other tensor must
    already match."""
    import torch as th

    out = {}
    for key, value in weights.items():
        want = tuple(target[key].shape)
        have = tuple(value.shape)
        if have != want:
            if not (len(have) == 4 and want[0] == have[0] and want[1] == have[1] + planes
                    and want[2:] == have[2:]):
                raise ValueError(f"training parameter init_policy: {key} has shape {have}, "
                                 f"the run's {want}")
            value = th.cat([th.zeros(want[0], planes, *want[2:], dtype=value.dtype), value],
                           dim=1)
        out[key] = value
    return out
