"""Evaluate a policy in the simulator.

The code and its usage: cliport6d/cli/eval.py (installed as ``cliport6d-eval``).
"""

from cliport6d.cli.eval import main

if __name__ == "__main__":
    main()
