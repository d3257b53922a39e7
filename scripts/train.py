"""Train a policy on demonstrations.

The code and its usage: cliport6d/cli/train.py (installed as ``cliport6d-train``).
"""

from cliport6d.cli.train import main

if __name__ == "__main__":
    main()
