"""Render a scene's cameras and fused top-down maps to PNGs.

The code and its usage: cliport6d/cli/show_obs.py (installed as ``cliport6d-show-obs``).
"""

from cliport6d.cli.show_obs import main

if __name__ == "__main__":
    main()
