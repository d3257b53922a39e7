"""The package's import graph runs one way: scripts -> train / eval -> models / policy -> data ->
rollout / tasks -> task -> sim -> perception / geometry (and the leaf helpers)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "cliport6d"
# Layer of each top-level module or subpackage; a module may import only from its layer or below.
LAYERS = {
    "geometry": 0, "colors": 0, "cpu": 0, "io": 0, "paths": 0, "cluster": 0, "tracking": 0, "journal": 0, "runlock": 0, "overrides": 0, "optim": 0, "viz": 0, "curves": 0, "report": 0, "browser": 0, "browser3d": 0,
    "perception": 1, "actions": 1,
    "sim": 2, "ply": 2, "scene3d": 2, "task": 3, "named_objects": 3, "rollout": 4, "envs": 4, "data": 5, "models": 6, "policy": 6, "train": 7, "eval": 8,
    "diagnose": 8, "cli": 9,
}


def _imports(path: Path) -> set[str]:
    """The cliport6d modules or subpackages ``path`` imports, by their top-level name."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = [node.module] if isinstance(node, ast.ImportFrom) and node.module else \
            [a.name for a in node.names] if isinstance(node, ast.Import) else []
        out |= {n.split(".")[1] for n in names if n.startswith("cliport6d.")}
    return out


def test_every_module_has_a_layer():
    tops = {p.stem if p.is_file() else p.name for p in PACKAGE.iterdir()
            if (p.suffix == ".py" and p.stem != "__init__") or (p.is_dir() and (p / "__init__.py").exists())}
    assert tops == set(LAYERS), f"give new modules a layer: {sorted(tops ^ set(LAYERS))}"


def test_imports_never_run_up_a_layer():
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        top = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
        if top == "__init__":
            continue
        upward += [f"{path.relative_to(PACKAGE.parent)} imports cliport6d.{name}"
                   for name in _imports(path) if LAYERS[name] > LAYERS[top]]
    assert not upward, upward
