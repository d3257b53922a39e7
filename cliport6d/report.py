"""Result JSONs -> ``report.md`` and ``report.csv``: a table shaped like CLIPort's Appendix D.

Rows are agents (model variants, baselines); columns are task x demo count; a cell is the mean
score (0-100) with its 95% confidence interval. Rows that used privileged information at test time
are marked. Only the checkpoint each row was reported with is shown (test split by default).
The HTML browser (:mod:`cliport6d.browser`) shows the same table, built by :func:`results_table`.
Markdown tables here and in :mod:`cliport6d.diagnose` are written by :func:`markdown_table`.
"""

from __future__ import annotations

import collections
import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

from cliport6d.io import timing_file, write_text_atomic

Column = tuple[str, int | None]  # (task, n_demos); n_demos None: a baseline's only column


def markdown_table(header: Sequence[object], rows: Iterable[Sequence[object]]) -> list[str]:
    """A markdown table's lines: ``header``, the ``|---|`` rule, then one line per row. Cells are
    ``str(cell)`` with ``|`` escaped and line breaks made spaces, so a cell never splits its row."""

    def line(cells: Sequence[object]) -> str:
        return "| " + " | ".join(str(c).replace("|", "\\|").replace("\n", " ") for c in cells) + " |"

    return [line(header), "|" + "---|" * len(header), *(line(r) for r in rows)]


def load_results(folders: Iterable[str | Path], split: str | None) -> list[dict]:
    """Every result JSON under ``folders`` of ``split`` (None: every split), each with its path
    in ``_file``."""
    rows = []
    for d in folders:
        for f in sorted(Path(d).rglob("*.json")):
            try:
                r = json.loads(f.read_text())
            except json.JSONDecodeError as e:
                raise ValueError(f"{f}: not a readable result file ({e})") from e
            if isinstance(r, dict) and "summary" in r and (split is None or r.get("split") == split):
                r["_file"] = str(f)
                rows.append(r)
    return rows


def row_name(r: dict) -> str:
    """The table row of result ``r``: the model's name or the baseline agent, marked if privileged,
    and a model trained on several tasks marked with how many (so that one model config trained
    single-task and multi-task gets two rows)."""
    name = r["model"] if r["agent"] == "model" else r["agent"]
    trained_on = r.get("trained_on") or []
    if r["agent"] == "model" and len(trained_on) > 1:
        name += f" (multi-task, {len(trained_on)} tasks)"
    return name + (" (privileged)" if r["privileged"] else "")


def load_published(path: str | Path) -> tuple[str, dict[str, dict[str, dict[int, float]]]]:
    """A published-scores file (``configs/published/*.yaml``: ``source`` and ``rows: {row: {task:
    {n_demos: score}}}``) -> (source, rows); a clear error naming the file when it is malformed."""
    from omegaconf import OmegaConf

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no published-scores file (see configs/published/)")
    try:
        data = OmegaConf.to_container(OmegaConf.load(path))
        rows = {str(row): {str(t): {int(n): float(v) for n, v in cells.items()} for t, cells in tasks.items()}
                for row, tasks in data["rows"].items()}
        return str(data["source"]), rows
    except (KeyError, TypeError, AttributeError, ValueError) as e:
        raise ValueError(f"{path}: expected 'source' and 'rows: {{row: {{task: {{n_demos: score}}}}}}' ({e})") from e


@dataclass
class ResultsTable:
    """The report's table: ``cells[(row, column)]`` is the result JSON (a dict) shown there;
    ``hidden[(row, column)]`` the cell's other results (earlier steps, other runs of the row)."""

    split: str
    columns: list[Column]
    rows: list[str]
    cells: dict[tuple[str, Column], dict]
    hidden: dict[tuple[str, Column], list[dict]]

    def header(self) -> list[str]:
        """Column titles, e.g. ``put-blocks-in-bowls-seen-colors (10 demos)``."""
        return [f"{t} ({n} demos)" if n is not None else t for t, n in self.columns]


def cell_text(r: dict) -> str:
    """``mean +- ci95 (success %)`` of result ``r``."""
    s = r["summary"]
    return f"{s['mean_score']:.1f} +- {s['ci95']:.1f} ({100 * s['success_rate']:.0f}%)"


def results_table(results: list[dict], split: str) -> ResultsTable:
    """Arrange ``results`` (of one split) into rows and columns; a cell shows its latest step."""
    cols = sorted({(r["task"], r["n_demos"]) for r in results}, key=lambda c: (c[0], -1 if c[1] is None else c[1]))
    rows = sorted({row_name(r) for r in results}, key=lambda n: (n.startswith(("random", "oracle")), n))
    found: dict[tuple[str, Column], list[dict]] = collections.defaultdict(list)
    for r in results:
        for c in cols:
            # baselines (no demos) fill every demo-count column of their task
            if r["task"] == c[0] and (r["n_demos"] == c[1] or r["n_demos"] is None):
                found[(row_name(r), c)].append(r)
    cols = [c for c in cols if c[1] is not None] or cols
    cell, hidden = {}, {}
    for key, rs in found.items():
        cell[key] = max(rs, key=lambda r: r.get("step") or 0)  # the first found of the latest step
        if len(rs) > 1:
            hidden[key] = [r for r in rs if r is not cell[key]]
    return ResultsTable(split, cols, rows, cell, hidden)


def _which(r: dict) -> str:
    """Which evaluation result ``r`` is: its checkpoint file and result folder."""
    return f"{r['checkpoint']} ({Path(r['_file']).parent})"


def timing_section(table: ResultsTable) -> list[str]:
    """Markdown lines: wall-clock seconds per episode of each cell's result (read from its
    :func:`~cliport6d.io.timing_file`), or no lines when none has one."""
    rows = []
    for name in table.rows:
        for c, column in zip(table.columns, table.header()):
            r = table.cells.get((name, c))
            t = timing_file(r["_file"]) if r is not None else None
            if t is None or not t.is_file():
                continue
            t = json.loads(t.read_text())
            rows.append([name, column, len(t["seconds"]), f"{t['mean_s']:.1f}", f"{t['median_s']:.1f}", f"{t['max_s']:.1f}",
                         t["threads"]])
    if not rows:
        return []
    return ["", "Seconds per episode (wall clock on the evaluating machine: observation, fusion, the policy, "
            "planning and execution; episodes that saved pictures included):", "",
            *markdown_table(["agent", "column", "episodes", "mean s", "median s", "max s", "threads"], rows)]


def _largest_columns(table: ResultsTable, tasks: list[str], has: Callable[[Column], bool]) -> list[Column]:
    """For each of ``tasks`` with a column that ``has`` a value, the one of its largest demo count."""
    out = []
    for t in tasks:
        cols = [c for c in table.columns if c[0] == t and has(c)]
        if cols:
            out.append(max(cols, key=lambda c: c[1] or 0))
    return out


def _of_tasks(text: str, got: int, tasks: list[str]) -> str:
    return text if got == len(tasks) else f"{text}, {got} of {len(tasks)} tasks"


def mean_cell(table: ResultsTable, row: str, tasks: list[str]) -> str:
    """The mean score and success rate of ``row`` over the columns of ``tasks`` (each task's
    largest demo count), with how many of them it has when not all."""
    got = [table.cells[(row, c)]["summary"] for c in _largest_columns(table, tasks, lambda c: (row, c) in table.cells)]
    if not got:
        return "-"
    text = f"{sum(s['mean_score'] for s in got) / len(got):.1f} ({100 * sum(s['success_rate'] for s in got) / len(got):.0f}%)"
    return _of_tasks(text, len(got), tasks)


def published_rows(table: ResultsTable, published: dict[str, dict[str, dict[int, float]]],
                   mean_over: list[str] | None) -> list[list[str]]:
    """Markdown rows of published scores, one per published row, in the table's columns (a cell
    where the source has the column's task at its demo count, ``-`` elsewhere), each marked as theirs."""
    out = []
    for name, tasks in published.items():
        cells = [f"{tasks[t][n]:.1f}" if n in tasks.get(t, {}) else "-" for t, n in table.columns]
        if mean_over:  # as mean_cell: each task's largest demo count among the table's columns
            got = [tasks[t][n] for t, n in _largest_columns(table, mean_over, lambda c: c[1] in tasks.get(c[0], {}))]
            cells.append("-" if not got else _of_tasks(f"{sum(got) / len(got):.1f}", len(got), mean_over))
        out.append([f"{name} (theirs)", *cells])
    return out


def write_report(folders: Iterable[str | Path], out_dir: str | Path, split: str = "test",
                 mean_over: list[str] | None = None, published: str | Path | None = None) -> Path:
    """Gather results under ``folders`` into ``out_dir/report.md`` and ``report.csv``; with
    ``mean_over`` (task names), a last column gives each row's mean over those tasks; with
    ``published`` (a :func:`load_published` file), rows of published scores beside ours."""
    folders = list(folders)
    results = load_results(folders, split)
    if not results:
        raise FileNotFoundError(f"no {split} result JSONs under {[str(f) for f in folders]}; run scripts/eval.py split={split} first")
    table = results_table(results, split)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = [f"# Results ({split} split)", "",
          "Mean score (0-100, CLIPort's partial-credit scale) +- 95% confidence interval over episodes; "
          "success rate in brackets. Rows marked (privileged) read simulator state at test time.", ""]
    rows = []
    csv_rows = [["agent", "task", "n_demos", "mean_score", "ci95", "success_rate", "n_episodes", "checkpoint", "file"]]
    for name in table.rows:
        cells = []
        for c in table.columns:
            r = table.cells.get((name, c))
            if r is None:
                cells.append("-")
                continue
            s = r["summary"]
            cells.append(cell_text(r))
            csv_rows.append([name, c[0], c[1], f"{s['mean_score']:.2f}", f"{s['ci95']:.2f}", f"{s['success_rate']:.3f}",
                             s["n_episodes"], r["checkpoint"], r["_file"]])
        if mean_over:
            cells.append(mean_cell(table, name, mean_over))
        rows.append([name, *cells])
    source = None
    if published is not None:
        source, theirs = load_published(published)
        rows += published_rows(table, theirs, mean_over)
    md += markdown_table(["agent", *table.header(), *([f"mean over {len(mean_over)} tasks"] if mean_over else [])], rows)
    if source is not None:
        md += ["", f"Rows marked (theirs): published mean scores, not run here ({source}; {Path(published).name})."]
    for name in table.rows:
        for c, title in zip(table.columns, table.header()):
            if rs := table.hidden.get((name, c)):
                md += ["", f"{name}, {title}: the cell shows {_which(table.cells[(name, c)])}; also evaluated: "
                       + "; ".join(f"{_which(r)}: {cell_text(r)}" for r in rs) + "."]
    if mean_over:
        md += ["", f"Mean over {len(mean_over)} tasks: the unweighted mean score (success rate) over "
               + ", ".join(mean_over) + "; a row with fewer of them says how many."]
    md += timing_section(table)
    md += ["", "Episodes per cell: " + ", ".join(sorted({str(r['summary']['n_episodes']) for r in results})) + ".",
           "Sources: " + ", ".join(sorted({str(Path(r['_file']).parent) for r in results})) + "."]
    buf = io.StringIO()
    csv.writer(buf).writerows(csv_rows)
    write_text_atomic(out / "report.csv", buf.getvalue())
    return write_text_atomic(out / "report.md", "\n".join(md) + "\n")
