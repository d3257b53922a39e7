"""CLIPort's colour palette, its seen / unseen split, and the pools and shades tasks draw colours from.

Below both the tasks and the simulator builders (``cliport6d.sim``), which both name colours.
"""

from __future__ import annotations

import numpy as np

COLORS = {
    "blue": (78, 121, 167), "red": (255, 87, 89), "green": (89, 169, 79), "orange": (242, 142, 43),
    "yellow": (237, 201, 72), "purple": (176, 122, 161), "pink": (255, 157, 167), "cyan": (118, 183, 178),
    "brown": (156, 117, 95), "gray": (186, 176, 172), "white": (255, 255, 255),
}
# CLIPort trains on TRAIN_COLORS; its "unseen" evaluations add orange, purple, pink and white.
SEEN_COLORS = ("blue", "red", "green", "yellow", "brown", "gray", "cyan")
UNSEEN_COLORS = ("orange", "purple", "pink", "white")


def rgba(name: str) -> list[float]:
    r, g, b = COLORS[name]
    return [r / 255, g / 255, b / 255, 1.0]


def goal_colors(variant: str, split: str) -> tuple[str, ...]:
    """Colours the instruction's objects are drawn from.

    ``seen`` variants use the seen colours in every split. ``unseen`` variants train on seen colours
    and are validated / tested on the unseen ones, so every evaluated instruction names a colour
    never seen in training. ``all`` is the union (distractors).
    """
    if variant == "all":
        return SEEN_COLORS + UNSEEN_COLORS
    if variant == "seen" or split == "train":
        return SEEN_COLORS
    if variant == "unseen":
        return UNSEEN_COLORS
    raise ValueError(f"unknown colour variant '{variant}'; expected seen, unseen or all")


# CLIPort's evaluation palette is the unseen colours plus these three seen ones; tasks that need more
# distinct colours than the unseen set holds (six pyramid blocks, five kit pieces) draw from it.
CLIPORT_EVAL_EXTRA = ("blue", "red", "green")


def color_pool(variant: str, split: str, k: int) -> list[str]:
    """The colours a task with ``k`` distinct colours draws from: the variant's goal colours, padded
    with CLIPort's shared evaluation colours when there are fewer than ``k`` (unseen val / test)."""
    pool = list(goal_colors(variant, split))
    for c in CLIPORT_EVAL_EXTRA:
        if len(pool) >= k:
            break
        if c not in pool:
            pool.append(c)
    if len(pool) < k:
        raise ValueError(f"only {len(pool)} colours for {k} distinct objects ({variant}, {split})")
    return pool


def brown_shades(n: int) -> list[list[float]]:
    """``n`` RGBA browns from lightest to darkest (the stands' "lighter / darker brown" sides)."""
    light, dark = np.array([214, 178, 140]) / 255, np.array([94, 62, 40]) / 255
    return [[*(light + (dark - light) * t).tolist(), 1.0] for t in np.linspace(0, 1, n)]


BROWN_BOX = rgba("brown")  # packing boxes
