"""Result JSONs and training runs -> a static HTML evaluation browser, ``OUT/index.html``.

``index.html`` holds the results table of ``report.md`` (each cell links to its episodes), then,
per training run (a folder with ``metrics.jsonl`` holding or beside the result JSONs), its learning
curves (:func:`cliport6d.curves.plot_run`, drawn into ``OUT/curves/`` whenever the pages are
written: val score per checkpoint and task, training and val loss, against steps and minutes) and
a list of every evaluation. ``OUT/episodes/<result>.html`` has, per episode, the instructions, score, success and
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
import os
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable
from urllib.parse import quote

from cliport6d import browser3d
from cliport6d.curves import plot_run
from cliport6d.io import episode_viz_dir, safe_name, write_text_atomic
from cliport6d.report import ResultsTable, cell_text, load_published, load_results, published_rows, results_table, row_name

_STYLE = """
body { font-family: sans-serif; margin: 1.5em; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #eee; }
.fail { color: #a00; } .ok { color: #060; }
figure { display: inline-block; margin: 0 0.8em 0.8em 0; }
figure img { height: 240px; image-rendering: pixelated; border: 1px solid #ccc; }
figcaption { font-size: 0.85em; color: #555; }
figure.curves img { height: auto; width: 880px; image-rendering: auto; }
"""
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


# ---- pages ------------------------------------------------------------------------------------

def _unique_names(bases: dict) -> dict:
    """``{key: base}`` -> ``{key: name}``, the names unique: a repeated base is numbered (``-2``, ...)
    in key order."""
    out = {}
    taken: set[str] = set()
    for key in sorted(bases):
        name, k = bases[key], 1
        while name in taken:
            k += 1
            name = f"{bases[key]}-{k}"
        taken.add(name)
        out[key] = name
    return out


def _slugs(results: list[dict]) -> dict[str, str]:
    """A unique page name per result file (its file name, numbered when two folders share one)."""
    return _unique_names({r["_file"]: safe_name(Path(r["_file"]).name.removesuffix(".json")) for r in results})


def _table_html(table: ResultsTable, links: dict[str, str], theirs: list[list[str]] = ()) -> list[str]:
    """The results table; each cell links (``links``: result file -> URL) to its episodes;
    ``theirs``: rows of published scores (:func:`~cliport6d.report.published_rows`) below ours."""
    out = ["<table><tr><th>agent</th>" + "".join(f"<th>{_e(h)}</th>" for h in table.header()) + "</tr>"]
    for name in table.rows:
        cells = []
        for c in table.columns:
            r = table.cells.get((name, c))
            cells.append("<td>-</td>" if r is None else f'<td><a href="{links[r["_file"]]}">{_e(cell_text(r))}</a></td>')
        out.append(f"<tr><th>{_e(name)}</th>{''.join(cells)}</tr>")
    for name, *cells in theirs:
        out.append(f'<tr class="theirs"><th>{_e(name)}</th>' + "".join(f"<td>{_e(c)}</td>" for c in cells) + "</tr>")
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
               out: Path, curves: dict[Path, Path], published: tuple[str, dict] | None = None) -> str:
    """``index.html`` in ``out``: the ``split`` table (None: no such results) with the rows of
    ``published`` ((source, rows) of :func:`~cliport6d.report.load_published`) below it, then each
    run's curves (``curves[run.path]``, a PNG, where the run has training rows) and evaluations,
    then the results of no run."""
    body = [f"<h1>Evaluation results ({_e(split)} split)</h1>"]
    if table is not None:
        theirs = published_rows(table, published[1], None) if published else []
        body += ["<p>Mean score (0-100, CLIPort's partial-credit scale) +- 95% confidence interval over episodes; "
                 "success rate in brackets. Rows marked (privileged) read simulator state at test time. "
                 "Each cell links to its episodes.</p>", *_table_html(table, links, theirs)]
        if theirs:
            body.append(f"<p>Rows marked (theirs): published mean scores, not run here ({_e(published[0])}).</p>")
    else:
        body.append(f"<p>No {_e(split)} results; the evaluations found are listed below.</p>")
    for run in runs:
        body += [f"<h2>Training run {_e(run.path.name)}</h2>", f"<p>{_e(run.path)}</p>"]
        if run.path in curves:
            body.append(f'<figure class="curves"><img src="{_e(_href(curves[run.path], out))}" alt="learning curves">'
                        "<figcaption>learning curves (cliport6d.curves)</figcaption></figure>")
        if run.results:
            body += ["<h3>Evaluations</h3>", *_evaluations_list(run.results, links)]
    if others:
        body += ["<h2>Other evaluations</h2>", *_evaluations_list(others, links)]
    return _page("cliport6d evaluation results", body)


def write_browser(folders: Iterable[str | Path], out_dir: str | Path, split: str = "test",
                  published: str | Path | None = None) -> Path:
    """Write ``out_dir/index.html`` and one ``out_dir/episodes/<result>.html`` per result JSON
    under ``folders`` (every split; the table shows ``split``, with the rows of the ``published``
    scores file beside ours); returns the index path."""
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
    curves = _write_curves(runs, out / "curves")
    in_runs = {r["_file"] for run in runs for r in run.results}
    others = [r for r in results if r["_file"] not in in_runs]
    return write_text_atomic(out / "index.html", index_page(split, results_table(shown, split) if shown else None, runs, others,
                                                            links, out, curves,
                                                            load_published(published) if published else None))


def _write_curves(runs: list[Run], folder: Path) -> dict[Path, Path]:
    """Each run's learning curves as ``folder/<run>.png`` (runs without training rows have none);
    pictures of runs no longer shown are removed."""
    names = _unique_names({run.path: safe_name(run.path.name) for run in runs})
    curves = {}
    for run in runs:
        try:
            curves[run.path] = plot_run(run.path, folder / f"{names[run.path]}.png")
        except ValueError:  # metrics.jsonl without training rows
            continue
    for stale in set(folder.glob("*.png")) - set(curves.values()):
        stale.unlink()
    return curves
