"""Learning curves of training runs: val score per checkpoint, training and val losses, against
steps and minutes.

    .venv/bin/python scripts/curves.py RUN [RUN ...]      # writes RUN/learning_curves.png each
                                                          # (and logs it to RUN's MLflow run, if any)
    .venv/bin/python scripts/curves.py RUN [RUN ...] --together OUT.png [--labels A B ...]
                                                          # the runs side by side on one figure
"""

from __future__ import annotations

import argparse

from cliport6d.curves import plot_run, plot_runs
from cliport6d.tracking import log_artifacts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--together", default=None, help="one PNG with every run (val score and loss by minutes and samples)")
    ap.add_argument("--labels", nargs="*", default=None, help="--together: a label per run (default: the folders)")
    ap.add_argument("--title", default=None)
    args = ap.parse_args()
    if args.together is None:
        for run in args.runs:
            png = plot_run(run)
            print(png)
            log_artifacts(run, [png])
        return
    labels = args.labels or args.runs
    if len(labels) != len(args.runs):
        ap.error(f"--labels gives {len(labels)} labels for {len(args.runs)} runs")
    print(plot_runs(dict(zip(labels, args.runs)), args.together, args.title))


if __name__ == "__main__":
    main()
