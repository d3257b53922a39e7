"""cliport6d: language-conditioned planar and 6-DoF manipulation on SAPIEN / ManiSkill3."""

__version__ = "0.1.0"
