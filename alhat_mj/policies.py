"""Loading policies by name or path: the baselines, saved SAC models, the shipped policy.

A saved SAC policy is a folder (or the ``model.zip`` inside it) holding ``model.zip`` (the
stable-baselines3 model) and ``metadata.json``: the training config, seed, env id, the commit it
was trained at, and the observation the model expects (pool factor, action repeat, frame shape
of the env).  ``load_policy`` checks them and refuses a policy made for another observation
with a one-line ``PolicyLoadError``.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

__all__ = ["PolicyLoadError", "SHIPPED_POLICY", "load_policy", "run_metadata", "ship_policy"]

#: the shipped trained policy (committed)
SHIPPED_POLICY = Path(__file__).resolve().parent.parent / "policies" / "sac_default"


class PolicyLoadError(ValueError):
    """A policy could not be loaded (missing file, corrupt zip, wrong observation space)."""


def _env_observation_shape(env_kwargs: dict | None) -> tuple[int, int, int]:
    from .task import TaskConfig
    cfg = TaskConfig.from_kwargs(**(env_kwargs or {}))
    return (cfg.frame_stack, *cfg.image_size)


def load_policy(name_or_path: str | Path | None = None, env_kwargs: dict | None = None, seed: int = 0):
    """A policy object (``name``, ``reset(env)``, ``act(obs, env)``).

    ``name_or_path``: a baseline name (``alhat_mj.baselines.BASELINES``), a saved SAC policy
    folder or its ``model.zip``, a training run's folder (its ``best_model.zip``) or one of its
    models (``model_N.zip``, ``final_model.zip``, ...; metadata from the run's config and
    state, as ``ship_policy`` would write them), or None for the shipped policy.  ``env_kwargs`` are the task
    parameters of the env it will act in (to check the observation shape).
    """
    from .baselines import BASELINES, make_baseline
    if name_or_path is not None and str(name_or_path) in BASELINES:
        return make_baseline(str(name_or_path), seed=seed)
    path = Path(name_or_path) if name_or_path is not None else SHIPPED_POLICY
    folder = path.parent if path.suffix == ".zip" else path
    run = _is_run(folder) and not (folder / "metadata.json").is_file()
    model_file = (path if path.suffix == ".zip" else
                  path / ("best_model.zip" if run else "model.zip"))
    if not model_file.is_file():
        known = ", ".join(sorted(BASELINES))
        raise PolicyLoadError(f"policy {str(name_or_path)!r} is neither a baseline ({known}) nor "
                              f"a saved policy: {model_file} does not exist")
    meta_file = folder / "metadata.json"
    if not meta_file.is_file() and not run:
        raise PolicyLoadError(f"policy {folder}: metadata.json is missing next to {model_file.name}"
                              f" (and it is not a training run's folder)")
    from .training import TrainConfig
    try:
        # a training run's model (best_model.zip, model_N.zip, ...): its metadata as shipping
        # it would write them
        meta = (run_metadata(folder, model_file.name) if run else
                json.loads(meta_file.read_text()))
        pool = int(meta["pool"])
        repeat = int(meta["action_repeat"])
        expected = tuple(meta["env_observation_shape"])
        # the training config (validated; keys a policy predates take their defaults)
        config = TrainConfig(**{**(meta.get("config") or {}), "pool": pool,
                                "action_repeat": repeat})
    except (ValueError, KeyError, TypeError) as exc:
        what = "the run's config.json / state.json are" if run else "metadata.json is"
        raise PolicyLoadError(f"policy {folder}: {what} unreadable ({exc})") from None
    actual = _env_observation_shape(env_kwargs)
    if actual != expected:
        raise PolicyLoadError(f"policy {folder} was trained for observations of shape "
                              f"{expected}, the env gives {actual}")
    if not zipfile.is_zipfile(model_file):
        raise PolicyLoadError(f"policy {model_file} is not a valid zip file (corrupt or truncated)")
    from stable_baselines3 import SAC

    from .training import ShiftAugmentedReplayBuffer, agent_for
    try:
        model = SAC.load(model_file, device="cpu",
                         custom_objects=dict(replay_buffer_class=ShiftAugmentedReplayBuffer))
    except Exception as exc:      # noqa: BLE001 - any failure of the SB3 loader is one message
        raise PolicyLoadError(f"policy {model_file} could not be loaded: "
                              f"{type(exc).__name__}: {exc}") from None
    c, h, w = expected
    want = (config.critic_state + 2 * config.last_action + 2 * bool(config.residual) + c
            + len(config.history), h // pool, w // pool)
    if tuple(model.observation_space.shape) != want:
        raise PolicyLoadError(f"policy {model_file}: the model expects {tuple(model.observation_space.shape)}"
                              f" but its metadata implies {want}")
    return agent_for(model, config, name=meta.get("name", folder.name))


def _is_run(folder: Path) -> bool:
    """Whether ``folder`` is a training run's output folder (``alhat_mj.training.train``)."""
    return (folder / "config.json").is_file() and (folder / "state.json").is_file()


def run_metadata(run: str | Path, which: str = "best_model.zip",
                 recipe: str = "training/configs/default.toml") -> dict:
    """The metadata of the model ``which`` of the training run in ``run`` (config, the recipe
    file it came from, seed, env, commit, demonstrations, its validation row)."""
    from .training import TrainConfig
    run = Path(run)
    config = json.loads((run / "config.json").read_text())
    state = json.loads((run / "state.json").read_text())
    cfg = TrainConfig(**config)
    # the validation row of the model shipped: best_model.zip -> the run's best; model_N.zip ->
    # the row at N decisions (runs keep one model per point of their curve)
    curve = state.get("curve") or []
    validation = state.get("best") if which == "best_model.zip" else None
    if which.startswith("model_") and which.endswith(".zip"):
        at = which[len("model_"):-len(".zip")]
        validation = next((r for r in curve if str(r.get("decisions")) == at), None)
    meta = dict(name="sac", source=str(which), config=config, seed=cfg.seed,
                env_kwargs=cfg.env, env_observation_shape=list(_env_observation_shape(cfg.env)),
                pool=cfg.pool, action_repeat=cfg.action_repeat,
                provenance=state.get("provenance"), best_validation=state.get("best"),
                validation=validation,
                trained_decisions=state.get("num_timesteps"), wall_s=state.get("wall_s"),
                peak_rss_mb=state.get("peak_rss_mb"), recipe=recipe,
                demonstrations=state.get("demonstrations"), resumed=state.get("resumed", []))
    return meta


def ship_policy(run: str | Path, dest: str | Path = SHIPPED_POLICY, which: str = "best_model.zip",
                recipe: str = "training/configs/default.toml") -> Path:
    """Copy a run's model ``which`` into ``dest`` with its metadata (``run_metadata``) and the
    run's curve."""
    import shutil
    run, dest = Path(run), Path(dest)
    meta = run_metadata(run, which, recipe)
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(run / which, dest / "model.zip")
    if (run / "curve.csv").is_file():
        shutil.copyfile(run / "curve.csv", dest / "curve.csv")
    (dest / "metadata.json").write_text(json.dumps(meta, indent=1))
    return dest
