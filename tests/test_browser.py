"""The static HTML evaluation browser on a synthetic run: the table links each cell to its episodes,
every local reference resolves, the curves are cliport6d.curves' picture, text is escaped, and pictures appear
per step. (tests/test_end_to_end.py loads a real tiny run's browser in Chromium.)"""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import numpy as np

from PIL import Image

from cliport6d.browser import write_browser
from cliport6d.io import episode_viz_dir, result_name
from cliport6d.viz import save_png

TASK = "put-blocks-in-bowls-seen-colors"
EVIL = "put the <script>alert(1)</script> block & \"bowl\""


class _Refs(HTMLParser):
    """Collects (tag, attribute, value) of every src and href."""

    def __init__(self):
        super().__init__()
        self.refs: list[tuple[str, str, str]] = []

    def handle_starttag(self, tag, attrs):
        self.refs += [(tag, k, v) for k, v in attrs if k in ("src", "href") and v is not None]


def local_references(page: Path) -> list[tuple[str, Path]]:
    """(tag, file) of every src / href of ``page``, resolved beside it; fails on any URL that is
    not a relative path (a scheme, a host, an absolute path)."""
    parser = _Refs()
    parser.feed(page.read_text())
    out = []
    for tag, _, value in parser.refs:
        url = urlsplit(value)
        assert not url.scheme and not url.netloc and not url.path.startswith("/"), f"{page}: non-relative link {value}"
        if url.path:  # "#episode000" is an anchor on the same page
            out.append((tag, page.parent / unquote(url.path)))
    return out


def _result(split: str, agent: str, step: int | None, score: float, episodes: list[dict]) -> dict:
    model = agent == "model"
    return {"task": TASK, "split": split, "agent": agent, "model": "tiny" if model else agent, "n_demos": 10 if model else None,
            "checkpoint": f"step{step:07d}.pt" if model else "-", "step": step, "privileged": agent == "oracle",
            "summary": {"n_episodes": len(episodes), "mean_score": score, "ci95": 4.0, "success_rate": 0.5, "mean_steps": 2.0,
                        "failure_reasons": {"grasp": 1}},
            "episodes": episodes, "config": {}}


def _episode(seed: int, success: bool) -> dict:
    return {"seed": seed, "score": 100.0 if success else 0.0, "success": success, "steps": 2, "stopped": "success" if success else "max_steps",
            "failures": [] if success else ["grasp:empty", "timeout"], "instructions": [EVIL]}


def _write_run(run: Path) -> Path:
    """A run folder as train + eval (save_viz, save_video) leave it; returns the test result JSON."""
    results = run / "results"
    results.mkdir(parents=True)
    rows = [{"step": s, "elapsed_s": 3.0 * s, "loss": 10.0 / s} for s in range(10, 101, 10)]
    rows += [{"step": s, "elapsed_s": 3.0 * s, "val/total": 20.0 / s} for s in (50, 100)]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    for step, score in ((50, 30.0), (100, 60.0)):
        r = _result("val", "model", step, score, [_episode(10_000_000, True)])
        (results / result_name(TASK, "val", "model", 10, r["checkpoint"])).write_text(json.dumps(r))
    test = results / result_name(TASK, "test", "model", 10, "step0000100.pt")
    test.write_text(json.dumps(_result("test", "model", 100, 50.0, [_episode(20_000_000, False), _episode(20_000_001, True)])))
    oracle = _result("test", "oracle", None, 100.0, [_episode(20_000_000, True)])
    (results / result_name(TASK, "test", "oracle", None, "-")).write_text(json.dumps(oracle))
    viz = episode_viz_dir(test, 0)
    img = np.zeros((8, 4, 3), np.uint8)
    for t in (0, 1):
        for kind in ("action", "pick_heatmap", "place1_heatmap", "place2_heatmap", "place10_heatmap"):
            save_png(viz / f"step{t:02d}_{kind}.png", img)
        (viz / f"step{t:02d}_instruction.txt").write_text(EVIL + "\n")
    import imageio.v2 as imageio

    imageio.mimsave(viz / "rollout.gif", [img, img], duration=0.8, loop=0)
    return test


def test_browser_pages_link_the_run_and_its_pictures(tmp_path):
    test = _write_run(tmp_path / "run")
    out = tmp_path / "report"
    index = write_browser([tmp_path / "run" / "results"], out)
    assert index == out / "index.html"
    html = index.read_text()
    # the table: the model row and the privileged oracle row, cells linking to episode pages
    assert f"<tr><th>agent</th><th>{TASK} (10 demos)</th></tr>" in html
    rows = re.findall(r"<tr><th>([^<]*)</th>(<td>.*?)</tr>", html)
    assert [name for name, _ in rows] == ["tiny", "oracle (privileged)"]
    assert re.search(r'<td><a href="episodes/[^"]+\.html">50\.0 \+- 4\.0 \(50%\)</a></td>', rows[0][1])
    # curves: the run's val scores and losses, drawn by cliport6d.curves into the browser's folder
    curves = [p for tag, p in local_references(index) if tag == "img"]
    assert curves == [out / "curves" / "run.png"]
    picture = np.asarray(Image.open(curves[0]).convert("L"))
    assert picture.shape[1] > 600 and picture.std() > 0
    page = out / "episodes" / f"{test.name.removesuffix('.json')}.html"
    pages = {p for tag, p in local_references(index) if tag == "a" and p.suffix == ".html"}
    assert page in pages and len(pages) == 4  # every result JSON has a page: 2 val, 2 test
    for linked in pages | {index}:
        for _, target in local_references(linked):
            assert target.is_file(), f"{linked} links {target}, which does not exist"
    text = page.read_text()
    assert "<script>" not in text and "&lt;script&gt;alert(1)&lt;/script&gt; block &amp; &quot;bowl&quot;" in text
    imgs = [p for tag, p in local_references(page) if tag == "img"]
    # 2 steps x (keypoints, pick, 3 places) + the GIF, places in numeric order; episode 1 had none
    assert len(imgs) == 11 and imgs[-1].name == "rollout.gif"
    assert [p.name for p in imgs[:5]] == ["step00_action.png", "step00_pick_heatmap.png", "step00_place1_heatmap.png",
                                          "step00_place2_heatmap.png", "step00_place10_heatmap.png"]
    assert text.count('href="#episode') == 1 and 'id="episode000"' in text


def test_browser_drops_pages_of_results_no_longer_there(tmp_path):
    test = _write_run(tmp_path / "run")
    out = tmp_path / "report"
    write_browser([tmp_path / "run" / "results"], out)
    test.unlink()
    write_browser([tmp_path / "run" / "results"], out)
    assert not (out / "episodes" / f"{test.name.removesuffix('.json')}.html").exists()
    assert len(list((out / "episodes").glob("*.html"))) == 3


def _write_scene(folder: Path, t: int, n_predicted: int, n_oracle: int) -> None:
    """A step record as evaluation writes it (cliport6d.scene3d): a coloured cloud and keypoints."""
    from cliport6d.actions import GRIPPER_CLOSED, Keypoint, KeypointSequence
    from cliport6d.scene3d import SCENE_FILE, keypoint_records

    rng = np.random.default_rng(t)
    pts = rng.uniform([-0.3, -0.3, 0.0], [0.3, 0.3, 0.1], (2000, 3))
    kps = [Keypoint.from_euler([0.05 * k, 0.0, 0.1], [0.0, 0.3 * k, 0.2 * k], gripper=GRIPPER_CLOSED * (k % 2))
           for k in range(max(n_predicted, n_oracle))]
    record = {"points": pts.round(4).tolist(), "colors": rng.integers(0, 256, (len(pts), 3)).tolist(),
              "keypoints": {"predicted": keypoint_records(KeypointSequence(tuple(kps[:n_predicted]))),
                            "oracle": keypoint_records(KeypointSequence(tuple(kps[:n_oracle])))}}
    (folder / SCENE_FILE.format(t=t)).write_text(json.dumps(record))


def test_episode_pages_show_each_step_in_3d_in_chromium(tmp_path):
    """A step's point cloud and keypoint frames render with plotly's bundle copied beside the index
    (no network): the view says how many keypoints it draws, Chromium draws it on a WebGL canvas."""
    from PIL import Image

    from cliport6d import browser3d
    from test_end_to_end import _headless

    test = _write_run(tmp_path / "run")
    _write_scene(episode_viz_dir(test, 0), 0, n_predicted=2, n_oracle=3)
    out = tmp_path / "report"
    write_browser([tmp_path / "run" / "results"], out)
    page = out / "episodes" / f"{test.name.removesuffix('.json')}.html"
    text = page.read_text()
    assert text.count('class="scene3d"') == 1 and 'data-predicted="2" data-oracle="3"' in text
    assert "2 predicted keypoints" in text and "3 oracle keypoints" in text
    assert ("script", out / "episodes" / "../plotly.min.js") in local_references(page)
    assert (out / browser3d.PLOTLY_FILE).stat().st_size > 1_000_000  # the whole bundle, not a stub
    assert "&lt;script&gt;alert(1)" in text  # the instruction stays escaped beside the scripts
    dom = _headless(page, tmp_path / "profile", "--virtual-time-budget=15000", "--dump-dom").stdout
    view = re.search(r'(<div class="scene3d[^"]*"[^>]*>)(.*?)<p class="scene3d-caption">', dom, re.S)
    assert view is not None and 'data-rendered="yes"' in view.group(1), view and view.group(1)
    assert "<canvas" in view.group(2)
    # the same view alone on a page, screenshotted: the cloud's colours are on the canvas
    alone = out / "episodes" / "alone.html"
    alone.write_text("<html><head>" + "".join(browser3d.head("../plotly.min.js")) + "</head><body style='margin:0'>"
                     + browser3d.scene_html(episode_viz_dir(test, 0) / "step00_scene3d.json", "v", 0) + "</body></html>")
    shot = tmp_path / "view.png"
    _headless(alone, tmp_path / "profile", "--virtual-time-budget=15000", f"--screenshot={shot}", "--window-size=720,540")
    with Image.open(shot) as im:
        rgb = np.asarray(im.convert("RGB")).reshape(-1, 3)
    coloured = (rgb.max(1) - rgb.min(1)) > 40  # not white, grey or black: the cloud's random colours
    assert coloured.mean() > 0.02 and len({tuple(c) for c in rgb[coloured][::7]}) > 100
