"""Gather evaluation results into a CLIPort-style table and a static HTML browser.

The code and its usage: cliport6d/cli/report.py (installed as ``cliport6d-report``).
"""

from cliport6d.cli.report import main

if __name__ == "__main__":
    main()
