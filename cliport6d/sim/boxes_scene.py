"""A scene of coloured boxes on the table: for pictures (``scripts/show_obs.py``) and perception tests."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import sapien
from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env

from cliport6d.sim.scene import TabletopEnv

BOX_COLORS = {"red": (0.9, 0.1, 0.1), "green": (0.1, 0.7, 0.2), "blue": (0.1, 0.3, 0.9), "yellow": (0.95, 0.85, 0.1)}


@register_env("cliport6d-boxes", max_episode_steps=1)
class BoxesEnv(TabletopEnv):
    """Boxes resting on the table.

    **Randomisations** (when ``boxes`` is not given): four boxes, one per colour of ``BOX_COLORS``,
    half sizes 2-4 cm, positions in the centre of the workspace, yaw in [0, 2 pi).

    Args:
        boxes: explicit boxes, each ``{"half_size": (3,), "xy": (2,), "yaw": float, "color": (3,)}``;
            the box rests on the table.
    """

    def __init__(self, *args, boxes: Sequence[dict[str, Any]] | None = None, **kwargs):
        self.box_specs = None if boxes is None else [dict(b) for b in boxes]
        super().__init__(*args, **kwargs)

    def _load_objects(self, rng, options):
        specs = self.box_specs or [
            {
                "half_size": rng.uniform(0.02, 0.04, size=3).tolist(),
                "xy": [rng.uniform(-0.25, 0.05), rng.uniform(-0.25, 0.25)],
                "yaw": float(rng.uniform(0, 2 * np.pi)),
                "color": BOX_COLORS[name],
            }
            for name in BOX_COLORS
        ]
        self.episode_boxes = specs
        self.boxes = [
            actors.build_box(self.scene, half_sizes=list(s["half_size"]), color=[*s["color"], 1.0], name=f"box{i}",
                             body_type="static", initial_pose=sapien.Pose(p=[s["xy"][0], s["xy"][1], s["half_size"][2]],
                                                                          q=[np.cos(s["yaw"] / 2), 0, 0, np.sin(s["yaw"] / 2)]))
            for i, s in enumerate(specs)
        ]
