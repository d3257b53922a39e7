"""Export demonstrations as a LeRobot dataset.

The code and its usage: cliport6d/cli/export_lerobot.py (installed as ``cliport6d-export-lerobot``).
"""

from cliport6d.cli.export_lerobot import main

if __name__ == "__main__":
    main()
