"""Training: configs, the resumable loop, checkpoints and validation metrics."""
from .checkpoint import CHECKPOINT_FORMAT, CheckpointError, load_checkpoint, save_checkpoint, training_lineage
from .config import TrainConfig
from .evaluate import BatchModel, batch_forward, evaluate
from .loop import bf16_autocast_supported, build_model, evaluate_checkpoint, load_model, train

__all__ = [
    "CHECKPOINT_FORMAT", "CheckpointError", "load_checkpoint", "save_checkpoint", "training_lineage", "TrainConfig",
    "BatchModel", "batch_forward", "bf16_autocast_supported", "evaluate", "evaluate_checkpoint", "build_model", "load_model", "train",
]
