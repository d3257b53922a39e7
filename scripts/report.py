"""Gather evaluation results into a CLIPort-style table.

    .venv/bin/python scripts/report.py OUT_DIR [RESULT_FOLDER ...] [--split test]

Reads every result JSON under the result folders (default: OUT_DIR itself) and writes
OUT_DIR/report.md and OUT_DIR/report.csv.
"""

from __future__ import annotations

import argparse

from cliport6d.report import write_report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out_dir")
    ap.add_argument("folders", nargs="*")
    ap.add_argument("--split", default="test")
    args = ap.parse_args()
    path = write_report(args.folders or [args.out_dir], args.out_dir, args.split)
    print(path.read_text())
    print(f"report: {path.resolve()}")


if __name__ == "__main__":
    main()
