"""Choose a Vulkan driver for SAPIEN before it creates its render device.

SAPIEN 3 needs Vulkan. On a machine with a GPU driver nothing is changed. Without one, SAPIEN can
render on the CPU only through Mesa >= 25's lavapipe (Debian bookworm's Mesa 22.3 lacks a feature
SAPIEN needs); ``scripts/setup.sh`` unpacks it into ``.deps/mesa`` and this module points the
Vulkan loader at it. Call :func:`configure_renderer` before the first ``import sapien`` that
renders; every cliport6d entry point that builds a scene does.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from cliport6d.paths import SOURCE_ROOT

# scripts/setup.sh unpacks lavapipe in the checkout; an installed wheel finds it only through VK_ICD_FILENAMES
LAVAPIPE_ICD = SOURCE_ROOT / ".deps" / "mesa" / "lvp_icd.json"
SYSTEM_ICD_DIRS = (Path("/usr/share/vulkan/icd.d"), Path("/etc/vulkan/icd.d"))
GPU_VENDORS = ("nvidia", "radeon", "intel", "amd")

SETUP_HINT = (
    "No usable Vulkan device for SAPIEN. On a machine without a GPU run ./scripts/setup.sh, which "
    f"installs Mesa >= 25 lavapipe into {LAVAPIPE_ICD.parent}; with a GPU, install its Vulkan driver."
)


class RendererUnavailable(RuntimeError):
    """SAPIEN found no Vulkan device it can render with."""


def gpu_icds() -> list[Path]:
    """The system's Vulkan ICD files that belong to a GPU vendor's driver."""
    found = []
    for d in SYSTEM_ICD_DIRS:
        for f in sorted(d.glob("*.json")) if d.is_dir() else []:
            if not f.name.startswith("lvp") and any(v in f.name.lower() for v in GPU_VENDORS):
                found.append(f)
    return found


def configure_renderer() -> str:
    """Set ``VK_ICD_FILENAMES`` for lavapipe when no GPU driver is present.

    Returns a short description of the choice: ``"user"`` (``VK_ICD_FILENAMES`` already set),
    ``"gpu"`` or ``"lavapipe"``. Raises :class:`RendererUnavailable` when there is neither.
    """
    if os.environ.get("VK_ICD_FILENAMES"):
        return "user"
    if gpu_icds():
        return "gpu"
    if LAVAPIPE_ICD.is_file():
        lib = Path(json.loads(LAVAPIPE_ICD.read_text())["ICD"]["library_path"])
        if not lib.is_file():
            raise RendererUnavailable(f"{LAVAPIPE_ICD} points at {lib}, which is missing. " + SETUP_HINT)
        os.environ["VK_ICD_FILENAMES"] = str(LAVAPIPE_ICD)
        return "lavapipe"
    raise RendererUnavailable(SETUP_HINT)


def render_backend() -> str:
    """ManiSkill's ``render_backend`` for the configured driver (``"cpu"`` for lavapipe)."""
    configure_renderer()
    icd = os.environ.get("VK_ICD_FILENAMES", "")
    return "cpu" if "lvp" in Path(icd).name or Path(icd) == LAVAPIPE_ICD else "gpu"
