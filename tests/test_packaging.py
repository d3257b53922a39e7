"""The wheel alone: ``pip install`` of the built wheel into a clean venv gives entry points that make
a demo and train the default CPU model for a step, run from outside the source tree."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cliport6d.sim.render import LAVAPIPE_ICD

ROOT = Path(__file__).resolve().parents[1]
TASK = "put-blocks-in-bowls-seen-colors"


@pytest.mark.slow
@pytest.mark.packaging
def test_the_wheel_installed_alone_makes_demos_and_trains(tmp_path):
    def sh(*cmd, **kw):
        p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=1800, **kw)
        assert p.returncode == 0, f"{' '.join(map(str, cmd))}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
        return p

    sh(sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", tmp_path / "dist", ROOT)
    (wheel,) = (tmp_path / "dist").glob("cliport6d-*.whl")
    venv = tmp_path / "venv"
    sh(sys.executable, "-m", "venv", venv)
    sh(venv / "bin" / "python", "-m", "pip", "install", "-q", "-c", ROOT / "scripts" / "constraints.txt", wheel)

    work = tmp_path / "elsewhere"  # no checkout here: configs and tasks must come from the wheel
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    if "VK_ICD_FILENAMES" not in env and LAVAPIPE_ICD.is_file():  # the renderer is the machine's, not the wheel's
        env["VK_ICD_FILENAMES"] = str(LAVAPIPE_ICD)
    where = sh(venv / "bin" / "python", "-c", "import cliport6d.paths as p; print(p.CONFIG_DIR); print(p.TASKS_DIR)",
               cwd=work, env=env).stdout.split()
    assert all(Path(d).is_relative_to(venv) for d in where), where

    tiny = ["mode=planar_tiny", "camera.width=64", "camera.height=64"]
    sh(venv / "bin" / "cliport6d-demos", f"task={TASK}", "split=train", "n=1", "data_dir=data", *tiny, cwd=work, env=env)
    assert len(list((work / "data" / f"{TASK}-train").glob("*.h5"))) == 1
    # no model override: the default, transporter_lang_cpu with the offline MiniLM sentence encoder
    sh(venv / "bin" / "cliport6d-train", f"task={TASK}", "n_demos=1", "n_val_demos=0", "steps=1", "save_every=1",
       "data_dir=data", "run_dir=run", "threads=2", "mode=planar_tiny", cwd=work, env=env)
    assert (work / "run" / "checkpoints" / "last.pt").is_file()
    assert "name: transporter_lang_cpu" in (work / "run" / "config.yaml").read_text()


def test_the_wheel_lists_every_subpackage():
    """setuptools takes the packages named in pyproject.toml, so a new subpackage left off the list
    would be missing from the wheel."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "cliport6d").rglob("__init__.py")}
    assert found <= listed, f"add to [tool.setuptools] packages: {sorted(found - listed)}"
