"""The package layout is the architecture: imports flow one way (physics -> task -> baselines
-> evaluation -> learning -> the tools around them), modules and functions stay small, and the
repository points at no document outside it."""

import ast
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "alhat_mj"
#: layer of each subpackage; a module may import only its own layer and those below
LAYERS = {"resources": -1, "atomic": -1, "checks": -1, "physics": 0, "task": 1, "baselines": 2,
          "evaluation": 2.5, "learning": 3}
#: evaluation (any policy on seeded episodes) serves the learning's validation and the tools
TOOLS = 4  # other top-level modules: cli, results, rendering, bench, validation


def _layer(module: str) -> int:
    """Layer of a module path relative to the package ("task.envs" -> 1)."""
    head = module.split(".")[0]
    if head == "suite":  # the public name of task.suite
        return LAYERS["task"]
    return LAYERS.get(head, TOOLS)


def _imports(path: pathlib.Path):
    """(line, imported alhat_mj module relative to the package) of every import in ``path``,
    including those inside functions."""
    parts = list(path.relative_to(PACKAGE).parts[:-1])  # the module's package
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = parts[: len(parts) - node.level + 1] if node.level > 1 else parts
                target = ".".join([*base, *(node.module.split(".") if node.module else [])])
                if not node.module:  # "from . import x" / "from .. import x"
                    for alias in node.names:
                        if (
                            base
                            or (PACKAGE / alias.name).is_dir()
                            or (PACKAGE / f"{alias.name}.py").is_file()
                        ):
                            yield node.lineno, ".".join([*base, alias.name])
                    continue  # else a name of the package root

                yield node.lineno, target
            elif node.module and node.module.startswith("alhat_mj"):
                yield node.lineno, node.module[len("alhat_mj.") :]
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("alhat_mj."):
                    yield node.lineno, alias.name[len("alhat_mj.") :]


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if p.name != "__main__.py")


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_flow_one_way(path):
    """Nothing in physics imports task, baselines or learning; nothing in task imports
    baselines or learning; nothing in baselines imports learning; no layer imports the tools
    (the package ``__init__`` registers the env ids and may import the task)."""
    rel = path.relative_to(PACKAGE)
    if rel.as_posix() in ("__init__.py", "suite.py"):
        return
    own = _layer(".".join(rel.with_suffix("").parts))
    upward = [(line, target) for line, target in _imports(path) if target and _layer(target) > own]
    assert not upward, f"{rel} imports upward: {upward}"


def test_the_layer_rule_catches_an_upward_import(tmp_path):
    """The check above can fail: a physics module importing the task is reported."""
    bad = PACKAGE / "physics" / "_layout_probe.py"
    bad.write_text("from ..task import config\n")
    try:
        found = [t for _, t in _imports(bad) if _layer(t) > LAYERS["physics"]]
    finally:
        bad.unlink()
    assert found == ["task"]


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_modules_are_small_and_documented(path):
    source = path.read_text()
    tree = ast.parse(source)
    assert ast.get_docstring(tree), f"{path.name} has no module docstring"
    assert len(source.splitlines()) <= 500, f"{path.name}: {len(source.splitlines())} lines"
    hot = set()  # functions exempted: they or their class say they are a hot loop
    for node in ast.walk(tree):
        if "hand-unrolled hot loop" in (
            (isinstance(node, (ast.ClassDef, ast.FunctionDef)) and ast.get_docstring(node)) or ""
        ):
            hot |= {id(n) for n in ast.walk(node)}
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and id(node) not in hot:
            length = node.end_lineno - node.lineno + 1
            assert length <= 60, f"{path.name}:{node.lineno} {node.name}: {length} lines"


def test_no_file_points_outside_the_repository():
    tracked = [
        p
        for p in ROOT.rglob("*")
        if p.is_file()
        and p.suffix in (".py", ".md", ".toml", ".txt", ".xml", ".cfg")
        and ".venv" not in p.parts
        and "runs" not in p.parts
        and "build" not in p.parts
        and not any(part.endswith(".egg-info") for part in p.parts)
    ]
    outside = re.compile(r"\.\./shared|shared/reference|(?<![\w/])(PHYSICS|PLATFORM)\.md")
    offenders = [
        f"{p.relative_to(ROOT)}:{i + 1}"
        for p in tracked
        for i, line in enumerate(p.read_text(errors="ignore").splitlines())
        if outside.search(line) and p.name != "test_layout.py"
    ]
    assert not offenders, offenders
