"""Where the Hydra configs and the bundled task files are.

In a checkout they are the source tree's ``configs/`` and ``tasks/`` beside the package; a wheel
installs copies inside the package (``cliport6d/configs``, ``cliport6d/tasks``: the package-dir
mapping in pyproject.toml), which are used when present.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
SOURCE_ROOT = PACKAGE.parent  # the checkout (meaningful only when the package is not installed from a wheel)


def _installed_or_source(name: str) -> Path:
    inside = PACKAGE / name
    return inside if inside.is_dir() else SOURCE_ROOT / name


CONFIG_DIR = _installed_or_source("configs")
TASKS_DIR = _installed_or_source("tasks")
