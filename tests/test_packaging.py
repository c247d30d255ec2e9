"""The wheel works wherever it is installed: it is built, installed into a fresh virtualenv
outside the checkout, and runs ``gymnasium.make``, ``suite.load``, a shipped recipe and
``alhat demo`` from another directory; the env needs no torch; the package list of
pyproject.toml is the package's subpackages."""

import os
import subprocess
import sys
import sysconfig
import textwrap
import tomllib
from pathlib import Path

import pytest

from alhat_mj import __version__ as _version

ROOT = Path(__file__).resolve().parents[1]


def test_the_package_list_is_the_subpackages_on_disk():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = {p for p in config["packages"] if not p.startswith("alhat_mj._data")}
    on_disk = {".".join(p.parent.relative_to(ROOT).parts)
               for p in (ROOT / "alhat_mj").rglob("__init__.py")}
    assert listed == on_disk
    for package, folder in config["package-dir"].items():
        assert package in config["packages"] and (ROOT / folder).is_dir(), folder
    # every committed policy travels in the wheel (the recipes name them as teachers and
    # starting weights: windy_wide_edge.toml starts from sac_windy)
    shipped = {Path(f).name for f in config["package-dir"].values() if f.startswith("policies/")}
    assert shipped == {p.name for p in (ROOT / "policies").iterdir() if p.is_dir()}


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A virtualenv with the wheel installed (no dependencies: those of this environment are
    put on its path by a .pth file, without this checkout's editable install)."""
    import shutil

    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"                   # a copy: the build writes build/ into its source tree
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    for part in ("alhat_mj", *data["package-dir"].values()):     # the folders the wheel maps
        shutil.copytree(ROOT / part, src / part,
                        ignore=shutil.ignore_patterns("__pycache__", "robustness.json"))
    for part in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / part, src / part)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", str(src), "-w", str(tmp / "dist")], check=True, timeout=600,
                   capture_output=True)
    (wheel,) = (tmp / "dist").glob("alhat_mj-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                    "--no-deps", "-q", str(wheel)], check=True, timeout=600, capture_output=True)
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], check=True, capture_output=True, text=True
                          ).stdout.strip()
    Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = tmp / "elsewhere"
    work.mkdir()
    return venv, work


def _run(venv, work, *args, code=None):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    env["MUJOCO_GL"] = "egl"
    cmd = [str(venv / "bin" / "python"), "-c", textwrap.dedent(code)] if code else [
        str(venv / "bin" / args[0]), *args[1:]]
    proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_the_installed_wheel_runs_the_env_the_suite_and_a_recipe(installed):
    venv, work = installed
    out = _run(venv, work, code=f"""
        import sys
        import gymnasium as gym
        import alhat_mj
        from alhat_mj import suite
        assert alhat_mj.__file__.startswith({str(venv)!r}), alhat_mj.__file__
        env = gym.make("alhat_mj/ParafoilALHATWindy-v0", observation_backend="analytic")
        obs, info = env.reset(seed=0)
        env.step(env.action_space.sample())
        suite.load("parafoil", "alhat").reset()
        assert "torch" not in sys.modules        # the env needs no learning extra
        from alhat_mj.learning import TrainConfig
        from alhat_mj.learning.rescues import read_rescues
        rescue = TrainConfig.from_file("windy_rescue").demo_rescues     # a packaged data file
        print(len(read_rescues(rescue)[1]) > 0)
        print(TrainConfig.from_file("windy").env["condition"])
    """)
    assert out.strip().splitlines()[-2] == "True"
    assert out.strip().splitlines()[-1] == "windy"


def test_the_installed_wheel_runs_alhat_demo(installed):
    venv, work = installed
    out = _run(venv, work, "alhat", "demo", "--episodes", "1", "--videos", "0", "--out",
               str(work / "renders"))
    assert "sac" in out
    assert _run(venv, work, "alhat", "--version").strip().endswith(_version)


@pytest.mark.parametrize("given, expected", [(None, "0"), ("2", "2")])
def test_importing_the_package_sets_llvmpipe_threads_unless_given(given, expected):
    """``import alhat_mj`` makes llvmpipe rasterise in the calling thread (LP_NUM_THREADS=0,
    faster for 64 x 64 frames) unless the variable is already set."""
    env = {k: v for k, v in os.environ.items() if k != "LP_NUM_THREADS"}
    if given is not None:
        env["LP_NUM_THREADS"] = given
    out = subprocess.run([sys.executable, "-c", "import os, alhat_mj; "
                          "print(os.environ['LP_NUM_THREADS'])"],
                         env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == expected
