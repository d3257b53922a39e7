"""The tabletop every cliport6d task stands on: ManiSkill's table scene, a Panda, the camera rig.

Tasks subclass :class:`TabletopEnv` and fill in ``_load_objects`` (build this episode's actors,
called at every reset because objects, colours and shapes change per episode) and
``_initialize_objects`` (place them). Physics runs on the CPU; the observation mode is ``none`` so
stepping never renders: :meth:`TabletopEnv.capture` renders the cameras when asked.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
import sapien
import torch

from cliport6d.sim import render

render.configure_renderer()

from mani_skill.envs.sapien_env import BaseEnv  # noqa: E402  (after the renderer is chosen)
from mani_skill.utils.scene_builder.table import TableSceneBuilder  # noqa: E402

from cliport6d.sim.cameras import Observation, camera_configs, load_rig_config, read_camera  # noqa: E402

# ManiSkill's TableSceneBuilder places the Panda base here; the mode configs' bounds follow it.
ROBOT_BASE_POSITION = (-0.615, 0.0, 0.0)
# Arm folded up and back (hand near x = -0.4, z = 0.5): out of the workspace, so it hides little of
# the table at capture time. Episodes start here and the executor returns here before a capture.
HOME_QPOS = (0.0, -1.2, 0.0, -2.8, 0.0, 1.7, 0.785, 0.04, 0.04)


class TabletopEnv(BaseEnv):
    """A table, a Panda from ManiSkill's shipped assets, lights and a configurable camera rig.

    Args:
        camera: a rig config (``configs/camera/*.yaml`` contents) or a rig name; default ``five``.
        robot_init_qpos_noise: std of the noise on the Panda's initial joint angles.
    """

    SUPPORTED_ROBOTS = ["panda"]

    def __init__(self, *args, camera: Mapping[str, Any] | str = "five", robot_init_qpos_noise: float = 0.0, **kwargs):
        self.rig = load_rig_config(camera) if isinstance(camera, str) else dict(camera)
        self.robot_init_qpos_noise = robot_init_qpos_noise
        kwargs.setdefault("robot_uids", "panda")
        kwargs.setdefault("obs_mode", "none")
        kwargs.setdefault("sim_backend", "physx_cpu")
        kwargs.setdefault("render_backend", render.render_backend())
        # New objects (counts, shapes, colours) every episode need a fresh scene at every reset.
        kwargs.setdefault("reconfiguration_freq", 1)
        super().__init__(*args, **kwargs)

    # ---- ManiSkill hooks --------------------------------------------------------------------------
    @property
    def _default_sensor_configs(self):
        return camera_configs(self.rig, self.agent.robot.links_map)

    @property
    def _default_human_render_camera_configs(self):
        return []

    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=list(ROBOT_BASE_POSITION)))

    def _load_scene(self, options: dict):
        self.table_scene = TableSceneBuilder(self, robot_init_qpos_noise=self.robot_init_qpos_noise)
        self.table_scene.build()
        self._load_objects(self.episode_rng, options)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        self.table_scene.initialize(env_idx)
        self.agent.reset(torch.tensor([HOME_QPOS], dtype=torch.float32))
        self._initialize_objects(self.episode_rng, options)

    # ---- for subclasses ---------------------------------------------------------------------------
    def _load_objects(self, rng: np.random.RandomState, options: dict) -> None:
        """Build this episode's actors (called at every reset, after the table)."""

    def _initialize_objects(self, rng: np.random.RandomState, options: dict) -> None:
        """Place this episode's actors (called at every reset, after the robot is placed)."""

    # ---- cliport6d API ----------------------------------------------------------------------------
    @property
    def episode_rng(self) -> np.random.RandomState:
        """The numpy RNG that ManiSkill seeds from ``reset(seed=...)``; all task randomness uses it."""
        return self._batched_episode_rng[0]

    def capture(self) -> Observation:
        """Render every camera once and return world-frame data (see ``cliport6d.sim.cameras``)."""
        for obj in self._hidden_objects:
            obj.hide_visual()
        self.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        for sensor in self.scene.sensors.values():
            sensor.capture()
        return Observation({name: read_camera(name, s) for name, s in self.scene.sensors.items()})

    def segmentation_ids(self) -> dict[str, int]:
        """Segmentation id -> name of every actor and link in the scene."""
        return {name: int(obj.per_scene_id[0]) for name, obj in self._named_objects().items()}

    def robot_segmentation_ids(self) -> list[int]:
        """Ids of the Panda's links (excluded from fused maps, as if the arm were out of view)."""
        return [int(link.per_scene_id[0]) for link in self.agent.robot.links]

    def _named_objects(self) -> dict[str, Any]:
        objs = dict(self.scene.actors)
        for art in self.scene.articulations.values():
            objs.update({link.name: link for link in art.links})
        return objs

    def evaluate(self) -> dict:
        return {}

    def _get_obs_extra(self, info: dict) -> dict:
        return {}

    def compute_dense_reward(self, obs, action, info):
        return torch.zeros(self.num_envs)

    def compute_normalized_dense_reward(self, obs, action, info):
        return self.compute_dense_reward(obs, action, info)
