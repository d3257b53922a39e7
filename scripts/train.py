"""Train a policy on demonstrations. Usage: cliport6d/cli/train.py (installed as ``cliport6d-train``)."""

from cliport6d.cli.train import main

if __name__ == "__main__":
    main()
