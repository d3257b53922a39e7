"""Gather evaluation results into a CLIPort-style table and a static HTML browser.

    .venv/bin/python scripts/report.py OUT_DIR [RESULT_FOLDER ...] [--split test] [--mean-over TASK ...]
        [--published configs/published/cliport.yaml]

Reads every result JSON under the result folders (default: OUT_DIR itself), e.g. RUN/results, and
writes OUT_DIR/report.md, OUT_DIR/report.csv and OUT_DIR/index.html (open it in a browser from
file://: the table, each training run's learning curves, every episode with its pictures).
``--mean-over`` adds a column: each row's mean over those tasks (a benchmark's headline number).
``--published`` adds rows of published scores in the same columns, marked as theirs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cliport6d.browser import write_browser
from cliport6d.report import write_report
from cliport6d.tracking import log_artifacts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out_dir")
    ap.add_argument("folders", nargs="*")
    ap.add_argument("--split", default="test")
    ap.add_argument("--mean-over", nargs="+", default=None, metavar="TASK")
    ap.add_argument("--published", default=None, metavar="FILE")
    args = ap.parse_args()
    folders = args.folders or [args.out_dir]
    path = write_report(folders, args.out_dir, args.split, args.mean_over, args.published)
    index = write_browser(folders, args.out_dir, args.split, args.published)
    for folder in folders:  # a run's results folder: the report goes to that run's MLflow run, if any
        log_artifacts(Path(folder).parent, [path, path.with_suffix(".csv")], "report")
    print(path.read_text())
    print(f"report: {path.resolve()}")
    print(f"browser: {index.resolve()}")


if __name__ == "__main__":
    main()
