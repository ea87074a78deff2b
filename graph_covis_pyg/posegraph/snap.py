r"""The Manhattan snap: any method's poses with their yaws moved onto the panoramas' Manhattan yaws.

Each panorama's line segments give its yaw modulo 90° (:mod:`graph_covis_pyg.geometry.manhattan`).
Given a method's poses of a group, the snap (:func:`snap_poses`) moves panoramas' yaws onto their
line hypotheses (in the group's frame, whose walls' angle the group itself tells), then solves the
positions again with the yaws fixed, from the method's own relative translations (robust least
squares, :func:`~graph_covis_pyg.geometry.known_rotation.resolve_positions`).

- ``auto`` (the default): the wall angle that the most panoramas agree with, and only the
  panoramas whose main or second line direction lies within :attr:`SnapParams.max_change_deg`
  of the method's yaw under it; the others (lines on a wrong peak, too few lines, a method far
  off) keep their yaw.
- ``on``: every panorama with a yaw takes the hypothesis nearest the method's yaw.
- ``off``: the method's poses.

A group with fewer than two snapped panoramas is left as it is (one panorama alone says nothing
about the others).

:func:`manhattan_of_files` reads panoramas from their files at up to :data:`MANHATTAN_WIDTH`
pixels wide (the yaw needs the image's detail: see docs/manhattan.md), with a memo shared by
groups with common panoramas and an optional cache on disk.
"""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, MutableMapping, Sequence

import numpy as np

from ..geometry.known_rotation import resolve_positions
from ..geometry.manhattan import ManhattanParams, ManhattanYaw, manhattan_yaw, snap_yaws

if TYPE_CHECKING:
    from ..inference import GroupPrediction

__all__ = ["MANHATTAN_MODES", "MANHATTAN_WIDTH", "SnapParams", "default_cache_dir", "manhattan_of_files", "snap_poses", "snap_prediction"]

#: ``--manhattan`` choices: ``auto`` snaps the panoramas whose line directions (main or second
#: peak) agree with the method's yaw within :attr:`SnapParams.max_change_deg` under one wall angle
#: for the group; ``on`` every panorama with a yaw, to the hypothesis nearest the method's yaw;
#: ``off`` none.
MANHATTAN_MODES = ("auto", "on", "off")


@dataclasses.dataclass(frozen=True)
class SnapParams:
    """Settings of the ``auto`` snap (:func:`~graph_covis_pyg.geometry.manhattan.snap_yaws`).

    Args:
        max_change_deg: largest yaw change; a panorama whose lines disagree more with the
            method's yaw keeps it (default: 20, set on synthetic homes, docs/manhattan.md).
        second_peak: the second line direction (chamfered walls) is a candidate too (default: on).
    """

    max_change_deg: float = 20.0
    second_peak: bool = True

    def __post_init__(self) -> None:
        if not 0.0 < self.max_change_deg <= 45.0:
            raise ValueError(f"SnapParams.max_change_deg: expected (0, 45] degrees, got {self.max_change_deg}")


#: Widest image the Manhattan yaw reads (pixels); wider files are downsized to it.
MANHATTAN_WIDTH = 2048
#: Version of the cached answers' contents (2: with the floor lines), part of the cache key.
CACHE_FORMAT = "f2"


def _params_key(params: ManhattanParams) -> str:
    import hashlib
    import json

    text = json.dumps(dataclasses.asdict(params), sort_keys=True) + f"w{MANHATTAN_WIDTH}" + CACHE_FORMAT
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _from_json(d: dict) -> ManhattanYaw:
    lines = d.pop("floor_lines", None)
    return ManhattanYaw(**{k: (float("nan") if v is None else v) for k, v in d.items()},
                        floor_lines=None if lines is None else np.asarray(lines, dtype=np.float32).reshape(-1, 4))


def _to_json(m: ManhattanYaw) -> dict:
    from ..io import json_safe

    d = dataclasses.asdict(m)
    d["floor_lines"] = None if m.floor_lines is None else np.round(m.floor_lines.astype(np.float64), 6).tolist()
    return json_safe(d)


def _one_file(args: tuple[str, ManhattanParams]) -> ManhattanYaw:
    from ..data.images import check_pano_image, load_pano

    path, params = args
    _, height = check_pano_image(path)
    return manhattan_yaw(load_pano(path, min(height, MANHATTAN_WIDTH // 2)), params)   # [3, H, 2H] uint8


def manhattan_of_files(paths: Sequence[str | os.PathLike], memo: MutableMapping[str, ManhattanYaw] | None = None,
                       params: ManhattanParams = ManhattanParams(), cache_dir: str | os.PathLike | None = None,
                       workers: int = 1, progress: bool = False) -> list[ManhattanYaw]:
    """:class:`~graph_covis_pyg.geometry.manhattan.ManhattanYaw` of each image file, read at its own
    size (at most :data:`MANHATTAN_WIDTH` wide).

    Args:
        paths: the image files.
        memo: answers by resolved path, shared by groups with common panoramas (read and filled).
        params: the detector's settings.
        cache_dir: a folder of answers on disk, one small JSON per image content (sha256) and
            settings, so that a second run reads instead of detecting (default: none).
        workers: processes for the images not found in ``memo`` or ``cache_dir`` (default: 1).
        progress: a progress bar over the images detected.
    """
    import json

    from ..io import atomic_write_json, file_sha256

    keys = [str(Path(p).resolve()) for p in paths]
    memo = {} if memo is None else memo
    cache = None if cache_dir is None else Path(cache_dir)
    todo: dict[str, Path | None] = {}
    for key in dict.fromkeys(keys):
        if key in memo:
            continue
        entry = None if cache is None else cache / f"{file_sha256(key)[:32]}-{_params_key(params)}.json"
        if entry is not None and entry.is_file():
            try:
                memo[key] = _from_json(json.loads(entry.read_text()))
                continue
            except (ValueError, TypeError, KeyError):
                pass                                     # a damaged entry: detect again
        todo[key] = entry
    if todo:
        from tqdm.auto import tqdm

        jobs = [(k, params) for k in todo]
        bar = dict(total=len(jobs), desc="Manhattan yaw", unit="pano", disable=not progress)

        def keep(found: Iterable[ManhattanYaw]) -> None:  # each answer cached as it comes
            for (key, entry), m in zip(todo.items(), tqdm(found, **bar)):
                memo[key] = m
                if entry is not None:
                    entry.parent.mkdir(parents=True, exist_ok=True)
                    atomic_write_json(entry, _to_json(m))

        if workers > 1 and len(jobs) > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=mp.get_context("fork")) as pool:
                keep(pool.map(_one_file, jobs, chunksize=4))
        else:
            keep(map(_one_file, jobs))
    return [memo[k] for k in keys]


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/graph-covis/manhattan`` (``~/.cache/graph-covis/manhattan``)."""
    from ..io import user_cache_dir

    return user_cache_dir("manhattan")


def snap_poses(poses: np.ndarray, manhattan: Sequence[ManhattanYaw | None], origin: int,
               mode: str = "auto", params: SnapParams = SnapParams()) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``[N, 3]`` (x m, y m, yaw rad) snapped to the Manhattan yaws, and the ``[N]`` mask of
    the snapped panoramas.

    Args:
        poses: a method's ``origin_T_i [N, 3]``.
        manhattan: one answer (or ``None``) per panorama.
        origin: the panorama whose frame ``poses`` are in; its position stays where it is, and
            the result is put back in its frame (its pose ``(0, 0, 0)``).
        mode: ``"auto"``, ``"on"`` or ``"off"`` (:data:`MANHATTAN_MODES`).
        params: the ``auto`` snap's settings.
    """
    if mode not in MANHATTAN_MODES:
        raise ValueError(f"manhattan: expected one of {MANHATTAN_MODES}, got {mode!r}")
    poses = np.asarray(poses, dtype=np.float64)
    n = len(poses)
    if mode == "off":
        return poses.copy(), np.zeros(n, dtype=bool)
    if mode == "on":
        yaws, mask = snap_yaws(poses[:, 2], manhattan, flagged_only=False)
    else:
        yaws, mask = snap_yaws(poses[:, 2], manhattan, max_change_deg=params.max_change_deg,
                               second_peak=params.second_peak, flagged_only=False)
    if mask.sum() < 2:
        return poses.copy(), np.zeros(n, dtype=bool)
    from .origin import in_origin_frame

    return in_origin_frame(resolve_positions(poses, yaws, origin=origin), origin), mask


def snap_prediction(pred: "GroupPrediction", manhattan: Sequence[ManhattanYaw | None],
                    mode: str = "auto") -> "GroupPrediction":
    """A copy of ``pred`` with :func:`snap_poses`' poses, ``method`` suffixed ``+manhattan``,
    ``snapped`` set to the mask of snapped panoramas and ``manhattan`` to the answers it read
    (Graph-CoVis's per-origin hypotheses are dropped: they are not snapped)."""
    poses, mask = snap_poses(pred.poses, manhattan, pred.origin, mode)
    return dataclasses.replace(pred, poses=poses, hypotheses=None, method=f"{pred.method}+manhattan",
                               snapped=mask, manhattan=list(manhattan))
