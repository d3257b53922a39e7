"""demos -> train -> eval (val all, test best, baselines) -> report and HTML browser (loaded in
headless Chromium), on a tiny config; quiet output; re-running an evaluation."""

import json
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
TASK = "put-blocks-in-bowls-seen-colors"
TINY = ["mode=planar_tiny", "camera.width=64", "camera.height=64"]


def run(script, *args, check=True):
    p = subprocess.run([PY, str(ROOT / "scripts" / script), *args], cwd=ROOT, capture_output=True, text=True, timeout=900)
    if check and p.returncode != 0:
        raise AssertionError(f"{script} {' '.join(args)} failed:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    return p


@dataclass
class TinyRun:
    """A tiny run made once per module: 2 train and 1 val demos, 4 training steps, val on every
    checkpoint, the best on test with pictures and GIFs, and the random and oracle baselines."""

    root: Path
    run: Path
    outputs: dict[str, str]  # script -> its stdout + stderr (the last call of each)
    eval_random: list[str]  # the random baseline's eval.py arguments, to run it again


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny-run")
    data, runs = root / "data", root / "run"
    outputs = {}
    for split, n in (("train", 2), ("val", 1)):
        run("demos.py", f"task={TASK}", f"split={split}", f"n={n}", f"data_dir={data}", *TINY)
    p = run("train.py", f"task={TASK}", "model=tiny", "mode=planar_tiny", "n_demos=2", "n_val_demos=1", "steps=4",
            "save_every=2", "val_every=2", "log_every=2", f"data_dir={data}", f"run_dir={runs}")
    outputs["train.py"] = p.stdout + p.stderr
    common = [f"task={TASK}", "n_episodes=1", f"run_dir={runs}", *TINY]
    run("eval.py", "split=val", "checkpoint=all", *common)
    p = run("eval.py", "split=test", "checkpoint=best", "save_viz=true", "save_video=true", "viz_episodes=1", *common)
    outputs["eval.py"] = p.stdout + p.stderr
    eval_random = ["split=test", "agent=random", *common]
    run("eval.py", *eval_random)
    run("eval.py", "split=test", "agent=oracle", *common)
    return TinyRun(root, runs, outputs, eval_random)


@pytest.mark.slow
def test_demos_train_eval_report(tiny_run, tmp_path):
    runs = tiny_run.run
    assert sorted(p.name for p in (runs / "checkpoints").glob("*.pt")) == ["last.pt", "step0000002.pt", "step0000004.pt"]
    assert (runs / "config.yaml").is_file() and any((runs / "tb").iterdir())
    metrics = [json.loads(line) for line in (runs / "metrics.jsonl").read_text().splitlines()]
    assert any("val/total" in m for m in metrics) and any("loss/attention" in m for m in metrics)

    results = {p.name: json.loads(p.read_text()) for p in (runs / "results").glob("*.json")}
    assert len([n for n in results if "-val-" in n]) == 2
    assert not [p.name for p in (runs / "results").iterdir() if p.name.startswith(".")]  # no temporary files left
    test = [r for r in results.values() if r["split"] == "test"]
    assert {r["agent"] for r in test} == {"model", "random", "oracle"}
    for r in results.values():
        s, eps = r["summary"], r["episodes"]
        assert s["n_episodes"] == len(eps) == 1 and "config" in r
        assert s["mean_score"] == pytest.approx(sum(e["score"] for e in eps) / len(eps))
        assert s["success_rate"] == sum(e["success"] for e in eps) / len(eps)
        assert all(0 <= e["score"] <= 100 and (e["score"] == pytest.approx(100) or not e["success"]) for e in eps)
    oracle = next(r for r in test if r["agent"] == "oracle")
    assert oracle["summary"]["mean_score"] == pytest.approx(100) and oracle["privileged"]
    for name in results:  # every result has its episodes' wall-clock seconds beside it
        timing = json.loads((runs / "results" / "timing" / name).read_text())
        assert timing["result"] == name and len(timing["seconds"]) == 1 and 0 < timing["mean_s"] < 900
    viz = next((runs / "results" / "viz").iterdir()) / "episode000"
    assert (viz / "step00_pick_heatmap.png").is_file() and (viz / "step00_place1_heatmap.png").is_file()
    assert (viz / "rollout.gif").is_file()

    p = run("eval.py", "split=test", "checkpoint=last", f"task={TASK}", f"run_dir={runs}", "mode=planar", check=False)
    assert p.returncode != 0 and "another mode config" in p.stderr

    out = tmp_path / "report"
    p = run("report.py", str(out), str(runs / "results"))
    md = (out / "report.md").read_text()
    assert "cliport" in md or "tiny" in md
    assert "random" in md and "oracle (privileged)" in md
    assert "| oracle (privileged) | put-blocks-in-bowls-seen-colors (2 demos) | 1 |" in md  # its seconds per episode
    assert len((out / "report.csv").read_text().splitlines()) == 4
    assert f"browser: {(out / 'index.html').resolve()}" in p.stdout


@pytest.mark.slow
def test_library_info_logs_are_off(tiny_run):
    """A stage prints its progress bar and summary; libraries' INFO logging (open_clip's ~10
    lines per model built) is off unless log_level=INFO."""
    for script, text in tiny_run.outputs.items():
        assert "[INFO]" not in text, f"{script} printed INFO logs:\n{text[-2000:]}"
    assert "run folder:" in tiny_run.outputs["train.py"] and "score" in tiny_run.outputs["eval.py"]


def test_log_level_option_sets_the_root_logger():
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from cliport6d.sim.cameras import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        for name in ("train", "eval", "demos", "diagnose", "show_obs", "gallery"):
            c = compose(name, return_hydra_config=True)
            assert c.hydra.job_logging.root.level == "WARNING", name
        c = compose("eval", overrides=["log_level=INFO"], return_hydra_config=True)
        assert OmegaConf.to_container(c.hydra.job_logging.root, resolve=True)["level"] == "INFO"


def test_the_defaults_train_offline_and_clip_without_weights_stops_first(tmp_path):
    """No model or mode override: the CPU model and grid, shared by demos and the baselines; CLIPort's
    model with no CLIP weights here stops before any data is read, naming the key and the way out."""
    import os

    from hydra import compose, initialize_config_dir

    from cliport6d.sim.cameras import CONFIG_DIR

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        train = compose("train")
        assert (train.model.name, train.mode.name) == ("transporter_lang_cpu", "planar_cpu")
        assert compose("demos").mode.name == compose("eval").mode.name == "planar_cpu"
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf"), "XDG_CACHE_HOME": str(tmp_path / "cache")}
    p = subprocess.run([PY, str(ROOT / "scripts" / "train.py"), f"task={TASK}", "model=cliport", "mode=planar",
                        f"data_dir={tmp_path / 'no_demos'}", f"run_dir={tmp_path / 'r'}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode != 0
    assert "model.semantic.weights" in p.stderr and "transporter_lang_cpu" in p.stderr, p.stderr[-2000:]
    assert "scripts/demos.py" not in p.stderr and not (tmp_path / "r" / "checkpoints").exists()


def test_show_obs_writes_the_pictures_and_3d_files(tmp_path):
    import open3d as o3d

    p = run("show_obs.py", f"task={TASK}", "camera.width=64", "camera.height=64", f"out_dir={tmp_path}", "ply_points=5000")
    assert "oracle: 2 keypoints" in p.stdout
    assert {"fused_color.png", "fused_height.png", "fused_oracle.png", "instruction.txt"} <= {f.name for f in tmp_path.iterdir()}
    points = np.asarray(o3d.io.read_point_cloud(str(tmp_path / "cloud.ply")).points)
    assert points.shape == (5000, 3) and points[:, 2].max() > 0.01  # objects stand above the table
    frames = o3d.io.read_triangle_mesh(str(tmp_path / "oracle_keypoints.ply"))
    assert len(frames.vertices) > 0 and len(frames.triangles) > 0


def test_gallery_tiles_each_task_with_its_instruction(tmp_path):
    import imageio.v2 as imageio

    out = tmp_path / "gallery.png"
    p = run("gallery.py", "task=[stack-cubes-size,close-door]", "cols=2", "scale=1", f"out={out}",
            "camera.width=64", "camera.height=64")
    assert "2 tasks" in p.stdout
    img = imageio.imread(out)
    cell = 128 + 8  # the sixdof map is 160 x 128 (rows x cols) at scale 1, plus the padding
    assert img.shape[1] == 8 + 2 * cell and img.shape[0] > 160 + 8
    # Each cell holds a fused map, not the white background.
    for c in range(2):
        cell_img = img[8:8 + 160, 8 + c * cell:8 + c * cell + 128]
        assert (cell_img < 250).any(axis=-1).mean() > 0.9


@pytest.mark.slow
def test_eval_run_again_writes_the_same_result(tiny_run):
    """Result JSONs carry no timing fields, so re-running an evaluation (say after a kill) writes
    the same file, byte for byte."""
    path = next((tiny_run.run / "results").glob("*-test-random-*.json"))
    before = path.read_text()
    run("eval.py", *tiny_run.eval_random)
    assert path.read_text() == before


def _chromium() -> str:
    path = shutil.which("chromium")
    if path is None:
        pytest.fail("chromium is not installed; scripts/setup.sh installs it (the Debian package chromium)")
    return path


def _headless(page: Path, profile: Path, *args: str) -> subprocess.CompletedProcess:
    """Chromium, headless and offline (its profile in ``profile``), on ``page`` from file://."""
    cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
           "--disable-extensions", "--disable-background-networking", f"--user-data-dir={profile}",
           *args, page.resolve().as_uri()]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, f"{' '.join(cmd)} failed:\n{p.stderr[-3000:]}"
    return p


@pytest.mark.slow
def test_browser_renders_in_chromium(tiny_run, tmp_path_factory):
    """report.py's index.html and an episode page load in headless Chromium from file://, every
    file they reference exists and is a whole image, and the screenshots are left as artefacts
    (a mktemp folder: kept when a test fails or with --basetemp, unlike a passing test's tmp_path)."""
    from PIL import Image

    from test_browser import local_references

    tmp_path = tmp_path_factory.mktemp("browser")
    out = tmp_path / "report"
    run("report.py", str(out), str(tiny_run.run / "results"))
    index = out / "index.html"
    dom = _headless(index, tmp_path / "profile", "--dump-dom").stdout
    assert "<table>" in dom and "oracle (privileged)" in dom and dom.count('alt="learning curves"') == 1
    pages = sorted({p for tag, p in local_references(index) if tag == "a" and p.suffix == ".html"})
    assert len(pages) == 5  # one per result JSON (2 val, 3 test), from the table and the run's list
    for page in [index, *pages]:
        for tag, target in local_references(page):
            assert target.is_file(), f"{page} references {target}, which does not exist"
            if tag == "img":
                with Image.open(target) as im:
                    im.verify()  # a whole image file, not a cut-off one
    model = next(p for p in pages if "-test-model-" in p.name)
    assert len([t for tag, t in local_references(model) if tag == "img"]) >= 4  # keypoints, pick, place, GIF
    dom = _headless(model, tmp_path / "profile", "--virtual-time-budget=15000", "--dump-dom").stdout
    assert "<img" in dom
    # each recorded step in 3D: plotly drew it, and it counts the keypoints its record holds
    scenes = sorted((tiny_run.run / "results" / "viz").rglob("step*_scene3d.json"))  # the test episode's
    views = re.findall(r'<div class="scene3d[^"]*"[^>]*>', dom)
    assert scenes and len(views) == len(scenes) and all('data-rendered="yes"' in v for v in views), views
    first = json.loads(scenes[0].read_text())
    assert f'data-predicted="{len(first["keypoints"]["predicted"])}"' in views[0]
    assert len(first["keypoints"]["predicted"]) == len(first["keypoints"]["oracle"]) == 2  # planar: pick, place
    for page, shot in ((index, tmp_path / "index.png"), (model, tmp_path / "episodes.png")):
        _headless(page, tmp_path / "profile", f"--screenshot={shot}", "--window-size=1200,1600", "--hide-scrollbars")
        with Image.open(shot) as im:
            assert im.size == (1200, 1600) and len(set(im.convert("L").getdata())) > 10, f"{shot} is blank"
    print(f"screenshots: {tmp_path / 'index.png'}, {tmp_path / 'episodes.png'}")


def test_bad_inputs_give_clear_errors(tmp_path):
    p = run("train.py", "task=no-such-task", f"data_dir={tmp_path}", f"run_dir={tmp_path / 'r'}", check=False)
    assert p.returncode != 0 and "unknown task" in p.stderr
    p = run("train.py", f"task={TASK}", "model=tiny", "mode=planar_tiny", f"data_dir={tmp_path / 'empty'}",
            f"run_dir={tmp_path / 'r'}", check=False)
    assert p.returncode != 0 and "scripts/demos.py" in p.stderr
    p = run("eval.py", f"task={TASK}", "checkpoint=/nonexistent.pt", f"run_dir={tmp_path / 'r'}", check=False)
    assert p.returncode != 0 and "does not exist" in p.stderr


@pytest.mark.slow
def test_sixdof_demos_train_eval(tmp_path):
    """The 6-DoF path end to end: keypoint-sequence demos, training with the pose heads and the
    learned stop, the model driving the Panda, and the label-rounded oracle."""
    task, data, runs = "open-drawer", tmp_path / "data", tmp_path / "run"
    tiny = ["mode=sixdof_tiny", "camera.width=64", "camera.height=64"]
    for split in ("train", "val"):
        run("demos.py", f"task={task}", f"split={split}", "n=1", f"data_dir={data}", *tiny)
    run("train.py", f"task={task}", "model=tiny", "mode=sixdof_tiny", "n_demos=1", "n_val_demos=1", "steps=2",
        "save_every=2", "val_every=2", "log_every=1", f"data_dir={data}", f"run_dir={runs}")
    metrics = [json.loads(line) for line in (runs / "metrics.jsonl").read_text().splitlines()]
    assert {"loss/z", "loss/roll", "loss/pitch", "loss/gripper", "loss/stop"} <= set().union(*metrics)
    common = [f"task={task}", "n_episodes=1", f"run_dir={runs}", *tiny]
    run("eval.py", "split=val", "checkpoint=all", *common)
    run("eval.py", "split=test", "checkpoint=best", "save_viz=true", "viz_episodes=1", *common)
    run("eval.py", "split=test", "agent=oracle_labels", *common)
    results = {r["agent"]: r for r in (json.loads(p.read_text()) for p in (runs / "results").glob("*-test-*.json"))}
    assert set(results) == {"model", "oracle_labels"}
    assert results["oracle_labels"]["privileged"] and not results["model"]["privileged"]
    for r in results.values():
        s, eps = r["summary"], r["episodes"]
        assert s["n_episodes"] == len(eps) == 1 and s["mean_score"] == pytest.approx(eps[0]["score"])
        assert s["success_rate"] == float(eps[0]["success"]) and 0 <= eps[0]["score"] <= 100
    viz = next((runs / "results" / "viz").iterdir()) / "episode000"
    assert (viz / "step00_pick_heatmap.png").is_file() and (viz / "step00_action.png").is_file()
