"""Learning curves of training runs: val score per checkpoint, training and val losses, against steps and minutes.

The code and its usage: cliport6d/cli/curves.py (installed as ``cliport6d-curves``).
"""

from cliport6d.cli.curves import main

if __name__ == "__main__":
    main()
