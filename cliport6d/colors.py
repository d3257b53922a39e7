"""CLIPort's colour palette and its seen / unseen split.

Below both the tasks and the simulator builders (``cliport6d.sim``), which both name colours.
"""

from __future__ import annotations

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
