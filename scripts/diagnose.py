"""Diagnose a checkpoint on demonstration files: per keypoint index, how far its predictions are Usage: cliport6d/cli/diagnose.py (installed as ``cliport6d-diagnose``)."""

from cliport6d.cli.diagnose import main

if __name__ == "__main__":
    main()
