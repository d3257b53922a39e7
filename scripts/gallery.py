"""One picture of several tasks: each task's fused top-down map with the oracle's first action drawn.

The code and its usage: cliport6d/cli/gallery.py (installed as ``cliport6d-gallery``).
"""

from cliport6d.cli.gallery import main

if __name__ == "__main__":
    main()
