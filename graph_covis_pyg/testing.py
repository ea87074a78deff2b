"""Helpers for tests (ours and yours): a model config small enough for seconds on a CPU, and
checkpoints of it in the format the CLI and the benchmark load."""
from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: Environment variable naming the folder of the public ZInD sample (``zind_partition.json`` and
#: tour ``000``) that the real-data tests read; default ``../shared/zind_sample`` beside the clone.
ZIND_SAMPLE_ENV = "GRAPH_COVIS_ZIND_SAMPLE"


def zind_sample_root(skip: bool = False) -> Path:
    """The public ZInD sample folder: ``$GRAPH_COVIS_ZIND_SAMPLE``, else ``../shared/zind_sample``
    beside the repository root.

    Args:
        skip: when the folder (with its tour ``000``) is absent, skip the calling pytest test
            with a message that says what it needs, instead of returning the missing path.
    """
    env = os.environ.get(ZIND_SAMPLE_ENV)
    root = Path(env).expanduser() if env else Path(__file__).resolve().parents[1].parent / "shared" / "zind_sample"
    if skip and zind_sample_missing():
        import pytest

        pytest.skip(zind_sample_missing())
    return root


def zind_sample_missing() -> str:
    """``""`` when the ZInD sample tour is there (:func:`zind_sample_root`), else the skip message
    saying what a test needs (for ``pytest.mark.skipif(bool(...), reason=...)``)."""
    root = zind_sample_root()
    if (root / "000" / "zind_data.json").is_file():
        return ""
    return (f"needs the public ZInD sample tour at {root} (set {ZIND_SAMPLE_ENV} to its folder, "
            "the one holding zind_partition.json and 000/)")

@dataclass
class StubRoom:
    """A hand-made room for the label geometry (:class:`~graph_covis_pyg.geometry.labels.SpaceLike`):
    ``walls [M, 2]`` polygon and ``occluders`` (``[K, 2]`` polygons), metres, world frame."""

    walls: np.ndarray
    occluders: list[np.ndarray] = field(default_factory=list)


@dataclass
class StubPano:
    """A hand-placed camera (:class:`~graph_covis_pyg.geometry.labels.PanoLike`): ``xy [2]``
    (metres, world), ``yaw`` (radians), ``camera_height`` (metres)."""

    xy: np.ndarray
    yaw: float
    camera_height: float = 1.5

    @property
    def pose(self) -> np.ndarray:
        """``[3]`` world pose (x m, y m, yaw rad)."""
        return np.array([self.xy[0], self.xy[1], self.yaw])


#: Model config overrides (``from_dict``-able for CoVisPose and Graph-CoVis) of a tiny model:
#: 32×64 input, W = 16 columns, d_model 32, one layer everywhere.
TINY_MODEL: dict[str, Any] = {
    "feature": {"backbone": "resnet18", "last_stage": "layer2", "image_height": 32, "num_columns": 16,
                "compress_channels": 16, "d_model": 32, "nhead": 2, "num_layers": 1, "dim_feedforward": 64,
                "first_stage": "layer1", "pretrained": False, "freeze_trunk": False},
    "num_layers": 1, "nhead": 2, "dim_feedforward": 64, "pose_hidden": 32,
}


#: The same tiny sizes with the ``lite0`` preset's trunk: EfficientNet-Lite0 stages ``layer2`` to
#: ``layer3`` (strides 8, 16), frozen, randomly initialised (``pretrained=False``: no weights
#: package needed). Use with ``preset="lite0"`` or on its own; the trunk can be cached
#: (``TrainConfig.feature_cache``).
TINY_LITE0_MODEL: dict[str, Any] = {
    **TINY_MODEL,
    "feature": {**TINY_MODEL["feature"], "backbone": "efficientnet_lite0", "first_stage": "layer2",
                "last_stage": "layer3", "pretrained": False, "freeze_trunk": True},
}


def tiny_model_config(**changes: Any) -> dict[str, Any]:
    """A copy of :data:`TINY_MODEL` with top-level ``changes`` applied."""
    cfg = copy.deepcopy(TINY_MODEL)
    cfg.update(changes)
    return cfg


def save_tiny_checkpoints(
    folder: str | os.PathLike, *, seed: int = 0, suffix: str = "_cpu",
    train_config: dict[str, Any] | None = None, data: dict[str, Any] | None = None, **changes: Any,
) -> dict[str, Path]:
    """Randomly initialised tiny CoVisPose and Graph-CoVis checkpoints
    ``folder/{covispose,graphcovis}{suffix}.pt`` (with ``train_config`` and ``data`` records
    when given); returns ``{kind: path}``."""
    import torch

    from .models import CoVisPose, CoVisPoseConfig, GraphCoVis, GraphCoVisConfig
    from .training.checkpoint import save_checkpoint

    folder = Path(folder)
    torch.manual_seed(seed)
    out = {}
    for kind, cfg_cls, model_cls in (("covispose", CoVisPoseConfig, CoVisPose),
                                     ("graphcovis", GraphCoVisConfig, GraphCoVis)):
        cfg = cfg_cls.from_dict(tiny_model_config(**changes))
        payload = {"kind": kind, "model_config": cfg.to_dict(), "model": model_cls(cfg).state_dict()}
        if train_config is not None:
            payload["train_config"] = train_config
        if data is not None:
            payload["data"] = data
        out[kind] = folder / f"{kind}{suffix}.pt"
        save_checkpoint(out[kind], payload)
    return out


def random_group(n: int, seed: int, image_height: int = 64, width: int = 16):
    """A group ``Data`` with random images and random but contract-consistent labels
    (``data/groups.py``): ``N = n`` nodes, ``W = width`` columns, images ``[n, 3, H, 2H]``."""
    import numpy as np
    import torch
    from torch_geometric.data import Data

    from .data.groups import complete_edge_index
    from .geometry import frames

    rng = np.random.default_rng(seed)
    world = np.concatenate([rng.uniform(-3, 3, (n, 2)), rng.uniform(-np.pi, np.pi, (n, 1))], 1)
    ei = complete_edge_index(n)
    e = ei.shape[1]
    covis = (rng.random((e, width)) < 0.5).astype(np.float32)
    corr = np.where(covis > 0, rng.uniform(-np.pi, np.pi, (e, width)), np.nan).astype(np.float32)
    return Data(
        img=torch.from_numpy(rng.integers(0, 256, (n, 3, image_height, 2 * image_height), dtype=np.uint8)),
        edge_index=ei,
        node_rank=torch.arange(n),
        pose=torch.from_numpy(frames.pose_to_vec4(frames.se2_relative(world[:1], world))).float(),
        world_pose=torch.from_numpy(world),
        boundary=torch.from_numpy(rng.uniform(-1.2, -0.2, (n, width))).float(),
        covis=torch.from_numpy(covis),
        corr=torch.from_numpy(corr),
        score=torch.full((e,), 0.5),
        num_nodes=n,
    )


def floor_line_segments(pose: np.ndarray, corners: np.ndarray, camera_height: float, pieces: int = 6,
                        extra: Any = ()) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The floor-wall edges of a polygonal room as a panorama at ``pose`` sees them, exactly, as
    :class:`~graph_covis_pyg.geometry.manhattan.LineSegments` fields.

    Args:
        pose: ``world_T_pano [3]`` (x m, y m, yaw rad).
        corners: ``[K, 2]`` the room's corners (metres, world frame, in order).
        camera_height: the camera's height above the floor (metres).
        pieces: segments per edge.
        extra: more horizontal lines ``(a [2], b [2], z)`` (metres; ``z`` above the floor).

    Returns:
        ``normal, start, end [M, 3]`` (great-circle normals and end bearings, pano frame) and
        ``length [M]`` (radians).
    """
    from .geometry.frames import se2_apply, se2_inverse

    corners = np.asarray(corners, dtype=np.float64)
    lines = [(corners[k], corners[(k + 1) % len(corners)], 0.0) for k in range(len(corners))] + list(extra)
    starts, ends = [], []
    for a, b, z in lines:
        pts = a[None] + np.linspace(0.0, 1.0, pieces + 1)[:, None] * (np.asarray(b) - a)[None]
        local = se2_apply(se2_inverse(np.asarray(pose, dtype=np.float64)), pts)
        v = np.column_stack([local, np.full(len(local), z - camera_height)])
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        starts.append(v[:-1])
        ends.append(v[1:])
    start, end = np.concatenate(starts), np.concatenate(ends)
    cross = np.cross(start, end)
    sine = np.linalg.norm(cross, axis=1)
    return cross / sine[:, None], start, end, np.arctan2(sine, np.sum(start * end, axis=1))
