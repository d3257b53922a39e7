"""cliport6d's model: CLIPort's two-stream attention/transport network with 6-DoF heads and a
variable-length keypoint decoder. Variants are configs (``configs/model/*.yaml``), not classes.

Entry points: :func:`build_model`, :meth:`CLIPort6D.loss`, :meth:`CLIPort6D.act` /
:meth:`CLIPort6D.predict`, :func:`save_checkpoint`, :func:`load_checkpoint`.
"""

from cliport6d.models.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from cliport6d.models.cliport import CLIPort6D, PredictedKeypoint, Prediction, build_model
from cliport6d.models.encoders import CLIP_MEAN, CLIP_STD
from cliport6d.models.errors import CheckpointError, InputShapeError, ModelConfigError, WeightsUnavailableError

__all__ = [
    "CLIP_MEAN", "CLIP_STD", "CLIPort6D", "Checkpoint", "CheckpointError", "InputShapeError", "ModelConfigError",
    "PredictedKeypoint", "Prediction", "WeightsUnavailableError", "build_model", "load_checkpoint", "save_checkpoint",
]
