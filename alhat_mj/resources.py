"""Where the package's data lie: the MJCF models, the shipped policy and the training recipes.

In a checkout they are the repository's top-level folders ``models/``, ``policies/`` and
``training/configs/``; a wheel maps the same folders into the package as ``alhat_mj/_data/...``
at build time (``pyproject.toml``, ``[tool.setuptools] package-dir``), so an installed package
finds them wherever it is installed and whatever the working directory.  Every path the code
uses to read them comes from here; this module imports nothing of the package.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["data_path", "MODELS", "POLICIES", "RECIPES", "SHIPPED_NAME", "WEIGHTS_FILE",
           "recipe_path", "policy_path", "rescue_path", "policy_files_digest", "files_digest",
           "RESCUES"]

_PACKAGE = Path(__file__).resolve().parent


def data_path(*parts: str) -> Path:
    """``parts`` (e.g. ``"models", "parafoil"``) inside the installed package's data, or, in a
    checkout, below the repository's root."""
    installed = _PACKAGE.joinpath("_data", *parts)
    return installed if installed.exists() else _PACKAGE.parent.joinpath(*parts)


#: the MJCF folder, the shipped policies, the training recipes (``*.toml``)
MODELS = data_path("models")
POLICIES = data_path("policies")
RECIPES = data_path("training", "configs")
#: the rescue files the recipes name (``learning.rescues``)
RESCUES = data_path("training", "rescues")
#: the folder of ``POLICIES`` that holds the shipped policy
SHIPPED_NAME = "sac_default"
#: the weights file of a shipped policy's folder (``learning.policy_file``)
WEIGHTS_FILE = "policy.safetensors"


def recipe_path(name_or_path: str | Path) -> Path:
    """A recipe file: an existing path as given, else the packaged recipe of that name
    (``"windy"`` or ``"windy.toml"`` -> ``RECIPES / "windy.toml"``); a ValueError lists the
    shipped ones when neither exists."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = RECIPES / (path.name if path.suffix == ".toml" else f"{path.name}.toml")
    if len(path.parts) == 1 and shipped.is_file():
        return shipped
    known = ", ".join(sorted(p.stem for p in RECIPES.glob("*.toml")))
    raise ValueError(f"config file {name_or_path} does not exist (shipped recipes: {known})")


def rescue_path(path: str | Path) -> Path:
    """A rescue file (``TrainConfig.demo_rescues``): an existing path as given, else the
    packaged file of that name (a recipe's ``training/rescues/NAME.npz`` in a wheel), else the
    path as given (whose absence the caller reports)."""
    path = Path(path)
    if not path.is_file() and (RESCUES / path.name).is_file():
        return RESCUES / path.name
    return path


def policy_path(name_or_path: str | Path) -> Path:
    """A policy folder or file: ``"shipped"`` -> the shipped policy's folder; an existing path
    as given, else the committed policy of that name (``"sac_calm"`` -> ``POLICIES /
    "sac_calm"``) where there is one, else the path as given (whose absence the caller
    reports)."""
    if str(name_or_path) == "shipped":
        return POLICIES / SHIPPED_NAME
    path = Path(name_or_path)
    if not path.exists() and len(path.parts) == 1 and (POLICIES / path.name).is_dir():
        return POLICIES / path.name
    return path


#: the files of a policy folder that define the policy (``policy_files_digest``): a shipped
#: policy's weights and metadata (not its result tables, which are rewritten), else every
#: model and JSON file but a training run's state, which changes while it trains
_SHIPPED_FILES = (WEIGHTS_FILE, "metadata.json")
_POLICY_SUFFIXES, _RUN_STATE = (".zip", ".json"), ("state.json", "checkpoint.json")


def files_digest(files) -> str:
    """SHA-256 over the name and the bytes' SHA-256 of each of ``files``, in the order given."""
    digest = hashlib.sha256()
    for f in map(Path, files):
        with open(f, "rb") as handle:
            digest.update(f"{f.name}\0{hashlib.file_digest(handle, 'sha256').hexdigest()}\0"
                          .encode())
    return digest.hexdigest()


def policy_files_digest(path: str | Path) -> str | None:
    """``files_digest`` of the files that hold the policy at ``path`` (``policy_path``'s
    answer): a file itself; a shipped policy's folder: its policy.safetensors and
    metadata.json; another folder (a run, a composite policy): every .zip and .json file
    directly in it but a run's state.json and checkpoint.json.  None where nothing is there."""
    path = Path(path)
    if path.is_file():
        files = [path]
    elif (path / _SHIPPED_FILES[0]).is_file():
        files = [path / name for name in _SHIPPED_FILES if (path / name).is_file()]
    elif path.is_dir():
        files = sorted(f for f in path.iterdir() if f.is_file()
                       and f.suffix in _POLICY_SUFFIXES and f.name not in _RUN_STATE)
    else:
        return None
    return files_digest(files)
