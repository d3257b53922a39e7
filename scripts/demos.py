"""Generate oracle demonstrations: one compressed HDF5 file per successful episode.

The code and its usage: cliport6d/cli/demos.py (installed as ``cliport6d-demos``).
"""

from cliport6d.cli.demos import main

if __name__ == "__main__":
    main()
