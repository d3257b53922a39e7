"""Diagnose a checkpoint on demonstration files: per keypoint index, how far its predictions are from the labels (offline, no simulator), and with ``execute=true`` which keypoint's execution fails in the simulator and why.

The code and its usage: cliport6d/cli/diagnose.py (installed as ``cliport6d-diagnose``).
"""

from cliport6d.cli.diagnose import main

if __name__ == "__main__":
    main()
