"""Result JSONs and training runs -> a static HTML evaluation browser, ``OUT/index.html``.

``index.html`` holds the results table of ``report.md`` (each cell links to its episodes), then,
per training run (a folder with ``metrics.jsonl`` holding or beside the result JSONs), learning
curves drawn here as inline SVG (val score per checkpoint; training and val loss against steps) and
the run's ``learning_curves.png`` when :mod:`cliport6d.curves` made one, and a list of every
evaluation. ``OUT/episodes/<result>.html`` has, per episode, the instructions, score, success and
failure reasons and, where evaluation saved them (``save_viz`` / ``save_video``), the fused colour
map with the predicted keypoints, the pick and place heatmaps of each step, its 3D view
(:mod:`cliport6d.browser3d`: the point cloud with the predicted and oracle keypoints as gripper
frames) and the rollout GIF.

The pages link the result folders' files by relative paths and load nothing else (plotly's bundle is
copied beside ``index.html``), so they open from ``file://`` with no server or network; every text
they show is HTML-escaped.
"""

from __future__ import annotations

import html
import math
import os
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable
from urllib.parse import quote

from cliport6d import browser3d
from cliport6d.curves import read_metrics
from cliport6d.io import episode_viz_dir, safe_name, write_text_atomic
from cliport6d.report import ResultsTable, cell_text, load_results, results_table, row_name

_STYLE = """
body { font-family: sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #eee; }
.fail { color: #a00; } .ok { color: #060; }
figure { display: inline-block; margin: 0 0.8em 0.8em 0; }
figure img { height: 240px; image-rendering: pixelated; border: 1px solid #ccc; }
figcaption { font-size: 0.85em; color: #555; }
svg { background: #fff; border: 1px solid #ddd; margin: 0 0.8em 0.8em 0; }
"""
_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"]
# evaluation's per-step picture names (cliport6d.eval._Recorder)
_STEP_FILE = re.compile(r"step(\d+)_(action|pick_heatmap|place(\d+)_heatmap)\.png")


def _e(x: object) -> str:
    """HTML-escaped ``str(x)`` (quotes too, so it is safe inside attributes)."""
    return html.escape(str(x), quote=True)


def _href(target: Path, page_dir: Path) -> str:
    """A relative, percent-encoded URL from a page in ``page_dir`` to ``target``."""
    return quote(Path(os.path.relpath(target.resolve(), page_dir.resolve())).as_posix())


def _page(title: str, body: list[str], head: list[str] = ()) -> str:
    return "\n".join(["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">', f"<title>{_e(title)}</title>",
                      f"<style>{_STYLE}</style>", *head, "</head><body>", *body, "</body></html>", ""])


# ---- SVG line plots ----------------------------------------------------------------------------

@dataclass
class Series:
    """One line of a plot: ``points`` are (x, y); ``errors`` the half-widths of y error bars."""

    label: str
    points: list[tuple[float, float]]
    errors: list[float] | None = None
    markers: bool = False


def _nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """About ``n`` round tick values (1, 2 or 5 x 10^k apart) covering [lo, hi]."""
    if hi <= lo:
        return [lo]
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    return [k * step for k in range(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9) + 1)]


def _log_ticks(lo: float, hi: float) -> list[float]:
    """Tick values for a log axis over [lo, hi] (lo > 0): 1, 2 and 5 x 10^k, only the powers of ten
    when that makes more than 8, and round linear values when fewer than 2 fall in the range."""
    decades = range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
    for mantissas in ((1, 2, 5), (1,)):
        ticks = [m * 10.0 ** k for k in decades for m in mantissas if lo <= m * 10.0 ** k <= hi]
        if len(ticks) <= 8:
            break
    return ticks if len(ticks) >= 2 else [t for t in _nice_ticks(lo, hi) if t > 0]


def _fmt(v: float) -> str:
    """A tick or tooltip number: whole numbers in full (step 1000, not 1e+03), others to 3 digits."""
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e7 else f"{v:.3g}"


def svg_plot(series: list[Series], title: str, xlabel: str, ylabel: str, log_y: bool = False,
             y_range: tuple[float, float] | None = None, size: tuple[int, int] = (460, 280)) -> str:
    """An inline ``<svg>`` line plot of ``series``; ``size`` (CSS pixels) is the plot's without its
    legend; ``log_y`` needs every y > 0. An empty string when no series has points."""
    xs = [x for s in series for x, _ in s.points]
    ys = [y + sign * (s.errors[i] if s.errors else 0.0) for s in series for i, (_, y) in enumerate(s.points) for sign in (-1, 1)]
    if not xs:
        return ""
    if log_y:  # an error bar reaching below zero is cut at the lowest point
        ys = [y for y in ys if y > 0]
    # the legend goes below the x label, two entries a row
    w, h = size[0], size[1] + 12 * ((len(series) + 1) // 2)
    left, right, top, bottom = 58, 12, 24, 52 + 12 * ((len(series) + 1) // 2)
    x_lo, x_hi = min(0.0, min(xs)), max(xs)
    x_hi = x_hi if x_hi > x_lo else x_lo + 1
    y_lo, y_hi = y_range or (min(ys), max(ys))
    if y_hi <= y_lo:
        y_lo, y_hi = (y_lo / 2, y_hi * 2) if log_y else (y_lo - 1, y_hi + 1)
    ty = math.log10 if log_y else float

    def px(x: float) -> float:
        return left + (x - x_lo) / (x_hi - x_lo) * (w - left - right)

    def py(y: float) -> float:
        return top + (ty(y_hi) - ty(min(max(y, y_lo), y_hi))) / (ty(y_hi) - ty(y_lo)) * (h - top - bottom)

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" role="img">',
           f"<title>{_e(title)}</title>",
           f'<text x="{w / 2:.0f}" y="16" text-anchor="middle" font-size="13">{_e(title)}</text>',
           f'<rect x="{left}" y="{top}" width="{w - left - right}" height="{h - top - bottom}" fill="none" stroke="#888"/>']
    for t in _log_ticks(y_lo, y_hi) if log_y else _nice_ticks(y_lo, y_hi):
        out.append(f'<line x1="{left}" x2="{w - right}" y1="{py(t):.1f}" y2="{py(t):.1f}" stroke="#eee"/>'
                   f'<text x="{left - 4}" y="{py(t) + 4:.1f}" text-anchor="end" font-size="10">{_fmt(t)}</text>')
    for t in _nice_ticks(x_lo, x_hi):
        out.append(f'<text x="{px(t):.1f}" y="{h - bottom + 14}" text-anchor="middle" font-size="10">{_fmt(t)}</text>')
    out.append(f'<text x="{(left + w - right) / 2:.0f}" y="{h - bottom + 30}" text-anchor="middle" font-size="11">{_e(xlabel)}</text>'
               f'<text x="12" y="{(top + h - bottom) / 2:.0f}" text-anchor="middle" font-size="11" '
               f'transform="rotate(-90 12 {(top + h - bottom) / 2:.0f})">{_e(ylabel)}</text>')
    for k, s in enumerate(series):
        c = _COLORS[k % len(_COLORS)]
        pts = " ".join(f"{px(x):.1f},{py(y):.1f}" for x, y in s.points)
        out.append(f'<polyline points="{pts}" fill="none" stroke="{c}" stroke-width="1.5"><title>{_e(s.label)}</title></polyline>')
        for i, (x, y) in enumerate(s.points):
            if s.errors:
                out.append(f'<line x1="{px(x):.1f}" x2="{px(x):.1f}" y1="{py(y - s.errors[i]):.1f}" '
                           f'y2="{py(y + s.errors[i]):.1f}" stroke="{c}"/>')
            if s.markers:
                out.append(f'<circle cx="{px(x):.1f}" cy="{py(y):.1f}" r="3" fill="{c}"><title>{_e(s.label)}: step '
                           f'{_fmt(x)}, {_fmt(y)}</title></circle>')
        ly = h - bottom + 44 + 12 * (k // 2)
        lx = left + (k % 2) * (w - left - right) / 2
        out.append(f'<line x1="{lx:.0f}" x2="{lx + 16:.0f}" y1="{ly - 4}" y2="{ly - 4}" stroke="{c}" stroke-width="2"/>'
                   f'<text x="{lx + 20:.0f}" y="{ly}" font-size="10">{_e(s.label)}</text>')
    out.append("</svg>")
    return "".join(out)


# ---- runs and their curves ---------------------------------------------------------------------

@dataclass
class Run:
    """A training run folder and the result JSONs found for it."""

    path: Path
    results: list[dict] = field(default_factory=list)


def _run_of(result_file: Path) -> Path | None:
    """The training run a result belongs to: the folder holding the result JSONs, or the one above
    (``RUN/results/``), whichever has ``metrics.jsonl``."""
    for d in (result_file.parent, result_file.parent.parent):
        if (d / "metrics.jsonl").is_file():
            return d
    return None


def find_runs(folders: Iterable[str | Path], results: list[dict]) -> list[Run]:
    """Training runs of ``results``, plus any given folder (or its parent) that is a run without
    results yet; sorted by path."""
    runs: dict[Path, Run] = {}
    for f in folders:
        for d in (Path(f), Path(f).parent):
            if (d / "metrics.jsonl").is_file():
                runs.setdefault(d.resolve(), Run(d))
    for r in results:
        d = _run_of(Path(r["_file"]))
        if d is not None:
            runs.setdefault(d.resolve(), Run(d)).results.append(r)
    return [runs[k] for k in sorted(runs)]


def run_curves(run: Run) -> list[str]:
    """SVG plots of ``run``: val score per checkpoint (one line per task) and total losses."""
    train, val = read_metrics(run.path)
    by_task: dict[str, dict[int, dict]] = defaultdict(dict)
    for r in run.results:
        if r["split"] == "val" and r["agent"] == "model" and not r["privileged"] and r.get("step") is not None:
            by_task[r["task"]][int(r["step"])] = r["summary"]
    plots = []
    if by_task:
        scores = [Series(task, [(s, v["mean_score"]) for s, v in sorted(per.items())],
                         [v["ci95"] for _, v in sorted(per.items())], markers=True) for task, per in sorted(by_task.items())]
        plots.append(svg_plot(scores, "val score per checkpoint (95% CI)", "training step", "score (0-100)", y_range=(0, 100)))
    losses = [Series("train", [(r["step"], r["loss"]) for r in train])]
    if val:
        losses.append(Series("val", [(r["step"], r["val/total"]) for r in val], markers=True))
    if train or val:
        positive = all(y > 0 for s in losses for _, y in s.points)
        plots.append(svg_plot(losses, "total loss", "training step", "loss" + (" (log)" if positive else ""), log_y=positive))
    return plots


# ---- pages ------------------------------------------------------------------------------------

def _slugs(results: list[dict]) -> dict[str, str]:
    """A unique page name per result file (its file name, numbered when two folders share one)."""
    out: dict[str, str] = {}
    taken: set[str] = set()
    for r in sorted(results, key=lambda r: r["_file"]):
        base = safe_name(Path(r["_file"]).name.removesuffix(".json"))
        slug, k = base, 1
        while slug in taken:
            k += 1
            slug = f"{base}-{k}"
        taken.add(slug)
        out[r["_file"]] = slug
    return out


def _table_html(table: ResultsTable, links: dict[str, str]) -> list[str]:
    """The results table; each cell links (``links``: result file -> URL) to its episodes."""
    out = ["<table><tr><th>agent</th>" + "".join(f"<th>{_e(h)}</th>" for h in table.header()) + "</tr>"]
    for name in table.rows:
        cells = []
        for c in table.columns:
            r = table.cells.get((name, c))
            cells.append("<td>-</td>" if r is None else f'<td><a href="{links[r["_file"]]}">{_e(cell_text(r))}</a></td>')
        out.append(f"<tr><th>{_e(name)}</th>{''.join(cells)}</tr>")
    out.append("</table>")
    return out


def _result_label(r: dict) -> str:
    ck = f", {r['checkpoint']}" if r["checkpoint"] != "-" else ""
    return f"{r['task']} {r['split']}: {row_name(r)}{ck}"


def _evaluations_list(results: list[dict], links: dict[str, str]) -> list[str]:
    items = [f'<li><a href="{links[r["_file"]]}">{_e(_result_label(r))}</a>: {_e(cell_text(r))}, '
             f'{r["summary"]["n_episodes"]} episode(s)</li>' for r in sorted(results, key=lambda r: r["_file"])]
    return ["<ul>", *items, "</ul>"]


def _step_pictures(folder: Path) -> dict[int, list[tuple[str, Path]]]:
    """Per step, (caption, PNG) in the order keypoints, pick, place 1, place 2, ..."""
    found: dict[int, list[tuple[tuple[int, int], str, Path]]] = defaultdict(list)
    for f in folder.glob("step*.png"):
        m = _STEP_FILE.fullmatch(f.name)
        if m is None:
            continue
        step, kind, place = int(m.group(1)), m.group(2), m.group(3)
        if kind == "action":
            found[step].append(((0, 0), "colour map + predicted keypoints", f))
        elif kind == "pick_heatmap":
            found[step].append(((1, 0), "pick heatmap", f))
        else:
            found[step].append(((2, int(place)), f"place heatmap {place}", f))
    return {t: [(cap, f) for _, cap, f in sorted(v)] for t, v in sorted(found.items())}


def _figure(src: str, caption: str) -> str:
    return f'<figure><a href="{src}"><img src="{src}" alt="{_e(caption)}"></a><figcaption>{_e(caption)}</figcaption></figure>'


def _episode_section(i: int, ep: dict, folder: Path, page_dir: Path) -> list[str]:
    """Episode ``i``'s pictures in ``folder`` (which exists): per step its instruction and maps,
    then the rollout GIF."""
    out = [f'<h3 id="episode{i:03d}">episode {i} (seed {_e(ep["seed"])}): score {ep["score"]:.1f}</h3>']
    for t, pictures in _step_pictures(folder).items():
        txt = folder / f"step{t:02d}_instruction.txt"
        said = txt.read_text().strip() if txt.is_file() else ""
        out.append(f"<p>step {t}: {_e(said)}</p><div>" + "".join(_figure(_href(f, page_dir), cap) for cap, f in pictures) + "</div>")
        scene = folder / f"step{t:02d}_scene3d.json"
        if scene.is_file():
            out.append(browser3d.scene_html(scene, f"scene{i:03d}-{t:02d}", t))
    gif = folder / "rollout.gif"
    if gif.is_file():
        out.append("<div>" + _figure(_href(gif, page_dir), "rollout (front camera at each decision)") + "</div>")
    return out


def _has_scenes(r: dict) -> bool:
    """Whether evaluation kept any step of result ``r`` in 3D (its pages need plotly)."""
    return any(next(episode_viz_dir(r["_file"], i).glob(browser3d.SCENE_GLOB), None) for i in range(len(r["episodes"])))


def result_page(r: dict, page_dir: Path, index_href: str, plotly_href: str | None = None) -> str:
    """The page of one result JSON: its summary, a table of its episodes, their pictures and 3D
    views (``plotly_href``: plotly's bundle from the page, where ``r`` has any)."""
    s = r["summary"]
    meta = [("task", r["task"]), ("split", r["split"]), ("agent", r["agent"]), ("model", r["model"]),
            ("demos", r["n_demos"]), ("checkpoint", r["checkpoint"]), ("step", r.get("step")),
            ("privileged", r["privileged"]), ("score", cell_text(r)), ("mean steps", f"{s['mean_steps']:.2f}"),
            ("failure reasons", ", ".join(f"{k}: {v}" for k, v in sorted(s["failure_reasons"].items())) or "none"),
            ("file", r["_file"])]
    body = [f'<p><a href="{index_href}">back to the results</a></p>', f"<h1>{_e(_result_label(r))}</h1>", "<table>",
            *(f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in meta), "</table>",
            "<h2>Episodes</h2>", "<table><tr><th>#</th><th>seed</th><th>score</th><th>success</th><th>steps</th>"
            "<th>stopped</th><th>failure reasons</th><th>instructions</th><th>pictures</th></tr>"]
    sections = []
    for i, ep in enumerate(r["episodes"]):
        folder = episode_viz_dir(r["_file"], i)
        pictures = "-"
        if folder.is_dir():
            sections += _episode_section(i, ep, folder, page_dir)
            pictures = f'<a href="#episode{i:03d}">pictures</a>'
        cls = "ok" if ep["success"] else "fail"
        body.append(f"<tr><td>{i}</td><td>{_e(ep['seed'])}</td><td>{ep['score']:.1f}</td><td class=\"{cls}\">{_e(ep['success'])}</td>"
                    f"<td>{_e(ep['steps'])}</td><td>{_e(ep['stopped'])}</td><td>{_e(', '.join(ep['failures']) or '-')}</td>"
                    f"<td>{'<br>'.join(_e(x) for x in ep['instructions'])}</td>"
                    f"<td>{pictures}</td></tr>")
    body.append("</table>")
    if sections:
        body += ["<h2>Pictures</h2>", *sections]
    return _page(_result_label(r), body, browser3d.head(plotly_href) if plotly_href else [])


def index_page(split: str, table: ResultsTable | None, runs: list[Run], others: list[dict], links: dict[str, str],
               out: Path) -> str:
    """``index.html`` in ``out``: the ``split`` table (None: no such results), then each run's
    curves and evaluations, then the results of no run."""
    body = [f"<h1>Evaluation results ({_e(split)} split)</h1>"]
    if table is not None:
        body += ["<p>Mean score (0-100, CLIPort's partial-credit scale) +- 95% confidence interval over episodes; "
                 "success rate in brackets. Rows marked (privileged) read simulator state at test time. "
                 "Each cell links to its episodes.</p>", *_table_html(table, links)]
    else:
        body.append(f"<p>No {_e(split)} results; the evaluations found are listed below.</p>")
    for run in runs:
        body += [f"<h2>Training run {_e(run.path.name)}</h2>", f"<p>{_e(run.path)}</p>", "<div>", *run_curves(run), "</div>"]
        png = run.path / "learning_curves.png"
        if png.is_file():
            body.append(_figure(_href(png, out), "learning_curves.png (scripts/curves.py)"))
        if run.results:
            body += ["<h3>Evaluations</h3>", *_evaluations_list(run.results, links)]
    if others:
        body += ["<h2>Other evaluations</h2>", *_evaluations_list(others, links)]
    return _page("cliport6d evaluation results", body)


def write_browser(folders: Iterable[str | Path], out_dir: str | Path, split: str = "test") -> Path:
    """Write ``out_dir/index.html`` and one ``out_dir/episodes/<result>.html`` per result JSON
    under ``folders`` (every split; the table shows ``split``); returns the index path."""
    folders = list(folders)
    out = Path(out_dir)
    results = load_results(folders, None)
    if not results:
        raise FileNotFoundError(f"no result JSONs under {[str(f) for f in folders]}; run scripts/eval.py first")
    pages = out / "episodes"
    slugs = _slugs(results)
    written = set()
    needs_plotly = False
    for r in results:
        scenes = _has_scenes(r)
        needs_plotly |= scenes
        written.add(write_text_atomic(pages / f"{slugs[r['_file']]}.html",
                                      result_page(r, pages, "../index.html", f"../{browser3d.PLOTLY_FILE}" if scenes else None)))
    if needs_plotly:
        browser3d.write_plotly(out)
    for stale in set(pages.glob("*.html")) - written:  # pages of results no longer there
        stale.unlink()
    links = {f: f"episodes/{quote(s)}.html" for f, s in slugs.items()}
    shown = [r for r in results if r["split"] == split]
    runs = find_runs(folders, results)
    in_runs = {r["_file"] for run in runs for r in run.results}
    others = [r for r in results if r["_file"] not in in_runs]
    return write_text_atomic(out / "index.html", index_page(split, results_table(shown, split) if shown else None, runs, others, links, out))
