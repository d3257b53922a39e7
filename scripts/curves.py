"""Learning curves of training runs: val score per checkpoint, training and val losses, against
steps and minutes.

    .venv/bin/python scripts/curves.py RUN [RUN ...]      # writes RUN/learning_curves.png each
"""

from __future__ import annotations

import argparse

from cliport6d.curves import plot_run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+")
    args = ap.parse_args()
    for run in args.runs:
        print(plot_run(run))


if __name__ == "__main__":
    main()
