r"""Groups of panoramas as PyG graphs: the data contract between data, models and losses.

One group of ``N`` panoramas of one space is one :class:`torch_geometric.data.Data`:

=================  ===================  ==========================================================
attribute          shape / type         meaning
=================  ===================  ==========================================================
``img``            ``[N, 3, H, 2H]``    uint8 RGB panoramas (the model normalises)
``taps``           ``[N, F]``           instead of ``img`` (:func:`build_group_from_taps`):
                                        cached frozen-trunk taps of each panorama,
                                        flattened (:func:`~graph_covis_pyg.nn.features.flatten_taps`)
``variant``        ``[N]`` long         with ``taps``: the photometric variant of each panorama
``edge_index``     ``[2, E]`` long      complete directed graph, ``E = N (N - 1)``; edge
                                        ``e = (s, t) = edge_index[:, e]`` carries source ``s``'s
                                        message to target ``t``; order: for ``s`` in ``0..N-1``,
                                        for ``t != s`` (so the reverse of every edge is present)
``node_rank``      ``[N]`` long         position of the node in the group's input list; 0 is
                                        the origin (the node-identity embedding uses it)
``pose``           ``[N, 4]`` float     ground truth ``origin_T_i`` = (t_x, t_y, cos, sin),
                                        metres, in node 0's (the origin's) pano frame
``world_pose``     ``[N, 3]`` float64   ground truth ``world_T_i`` = (x, y, yaw), metres
``boundary``       ``[N, W]`` float     floor-wall boundary elevation of each node's columns
                                        (radians, < 0)
``covis``          ``[E, W]`` float     1 where column ``u`` of the *source* is seen by target
``corr``           ``[E, W]`` float     azimuth (radians) in the *target*'s image of the source's
                                        column ``u``'s boundary point; NaN where not co-visible
``score``          ``[E]`` float        pair co-visibility score of the edge's pair (symmetric)
``pano_id``        ``list[str]``        length ``N``
``space_id``       ``str``              e.g. ``"0000/floor_01/complete_room_06"``
=================  ===================  ==========================================================

Model dense outputs per edge have ``2W`` tokens: the first ``W`` describe the source's columns
toward the target (labels ``covis[e]``, ``corr[e]``), the last ``W`` the target's columns toward
the source (labels of the reverse edge, see :func:`reverse_edge_perm`).

No attribute name but ``edge_index`` contains "index": PyG increments such attributes when
batching. Batch with :class:`torch_geometric.loader.DataLoader`. A pair (CoVisPose) is a group of
``N = 2``: ``pose[1]`` is then ``0_T_1``, the relative pose of pano 1 in pano 0's frame.
"""
from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import Tensor
from torch_geometric.data import Data, Dataset

from ..geometry import frames
from ..geometry.labels import pair_labels, pair_score_matrix
from ..nn.features import flatten_taps, roll_trunk_features
from .zind import Pano, Space

if TYPE_CHECKING:
    from .feature_cache import TrunkFeatureCache


def complete_edge_index(num_nodes: int) -> Tensor:
    """Complete directed ``edge_index [2, N (N - 1)]`` in the order documented above."""
    src = torch.arange(num_nodes).repeat_interleave(num_nodes)
    dst = torch.arange(num_nodes).repeat(num_nodes)
    keep = src != dst
    return torch.stack([src[keep], dst[keep]])


def reverse_edge_perm(edge_index: Tensor) -> tuple[Tensor, Tensor]:
    """For each edge ``(s, t)`` the position of ``(t, s)`` in ``edge_index [2, E]``.

    Returns ``(perm [E] long, found [E] bool)``; ``perm`` is 0 where the reverse edge is absent.
    Works on batched graphs (global node ids).
    """
    s, t = edge_index
    n = int(edge_index.max()) + 1 if edge_index.numel() else 0
    key = s * n + t
    rkey = t * n + s
    order = torch.argsort(key)
    pos = torch.searchsorted(key[order], rkey).clamp(max=max(key.numel() - 1, 0))
    found = key[order][pos] == rkey if key.numel() else torch.zeros(0, dtype=torch.bool)
    perm = torch.where(found, order[pos], torch.zeros_like(pos))
    return perm, found


# ----------------------------------------------------------------------------
# Building one group
# ----------------------------------------------------------------------------
ImageLoader = Callable[[Pano], np.ndarray]


def build_group(
    space: Space,
    panos: Sequence[Pano],
    width: int,
    images: Sequence[np.ndarray],
    *,
    rolls: Sequence[int] | None = None,
    scores: np.ndarray | None = None,
    space_id: str | None = None,
) -> Data:
    """One group of panoramas of ``space`` as a PyG :class:`Data` (see the module docstring).

    Args:
        space: the space the panoramas belong to (walls and occluders give the labels).
        panos: the ``N`` panoramas in input order; ``panos[0]`` is the origin.
        width: ``W``, the number of feature columns the labels are computed for.
        images: ``N`` uint8 arrays ``[3, H, 2H]``, the panoramas as the model sees them
            (unrolled; :class:`ImageCache` gives them).
        rolls: per panorama, a horizontal roll by ``k`` *feature columns* (``k * 2H / W``
            image columns); the pose changes accordingly (``frames.roll_yaw``) and every label
            is re-derived from geometry for the rolled pose.
        scores: optional precomputed ``[N, N]`` pair co-visibility scores (rolls do not change
            them); computed from geometry when omitted.
        space_id: stored id (default ``space.space_id``).
    """
    rolls, px_per_col = _check_group("build_group", panos, width, len(images), images[0].shape[-1] if len(images) else 0,
                                     rolls)
    imgs = np.stack([np.roll(im, k * px_per_col, axis=-1) if k else im for im, k in zip(images, rolls)])
    return Data(img=torch.from_numpy(np.ascontiguousarray(imgs)),
                **_group_labels(space, panos, width, rolls, scores, space_id))


def build_group_from_taps(
    space: Space,
    panos: Sequence[Pano],
    width: int,
    taps: Sequence[Sequence[Tensor]],
    tap_strides: Sequence[int],
    image_width: int,
    *,
    rolls: Sequence[int] | None = None,
    variants: Sequence[int] | None = None,
    scores: np.ndarray | None = None,
    space_id: str | None = None,
) -> Data:
    """:func:`build_group` from cached frozen-trunk taps instead of images: ``taps [N, F]``
    (:func:`~graph_covis_pyg.nn.features.flatten_taps`) in place of ``img``, the same labels.

    Args:
        taps: per panorama, its unrolled trunk taps ``[C_k, h_k, w_k]``
            (:meth:`~graph_covis_pyg.data.feature_cache.TrunkFeatureCache.sample`).
        tap_strides: the trunk's stride of each tap (pixels per tap column).
        image_width: ``2H``, the width of the images the taps were computed from.
        rolls: per panorama, a roll by ``k`` feature columns as in :func:`build_group`; ``k``
            image columns per feature column times ``k`` must be a multiple of
            ``max(tap_strides)`` (:func:`~graph_covis_pyg.nn.features.roll_trunk_features`).
        variants: stored as ``variant [N]`` (default zeros).
        space, panos, width, scores, space_id: as :func:`build_group`.

    Raises:
        ValueError: as :func:`build_group`, and for a roll that is not a whole number of tap columns.
    """
    rolls, px_per_col = _check_group("build_group_from_taps", panos, width, len(taps), image_width, rolls,
                                     "tap lists")
    flat = torch.stack([flatten_taps(roll_trunk_features(list(t), k * px_per_col, tap_strides) if k else list(t))
                        for t, k in zip(taps, rolls)])
    n = len(panos)
    variant = torch.zeros(n, dtype=torch.long) if variants is None else torch.as_tensor(variants, dtype=torch.long)
    return Data(taps=flat, variant=variant, **_group_labels(space, panos, width, rolls, scores, space_id))


def _check_group(where: str, panos: Sequence[Pano], width: int, num_inputs: int, img_w: int,
                 rolls: Sequence[int] | None, inputs: str = "images") -> tuple[list[int], int]:
    """Checked rolls (in ``[0, W)``) and image columns per feature column."""
    n = len(panos)
    if n < 2:
        raise ValueError(f"{where}: a group needs at least 2 panoramas, got {n}")
    if num_inputs != n:
        raise ValueError(f"{where}: {num_inputs} {inputs} for {n} panoramas")
    if img_w % width:
        raise ValueError(f"{where}: image width {img_w} is not a multiple of W={width}")
    return ([0] * n if rolls is None else [int(k) % width for k in rolls]), img_w // width


def _group_labels(space: Space, panos: Sequence[Pano], width: int, rolls: list[int],
                  scores: np.ndarray | None, space_id: str | None) -> dict:
    """Every attribute of a group but its images, for panoramas rolled by ``rolls`` columns."""
    n = len(panos)
    rolled = [
        dataclasses.replace(p, yaw=float(frames.roll_yaw(p.yaw, k, width))) if k else p
        for p, k in zip(panos, rolls)
    ]
    world = np.stack([p.pose for p in rolled])  # [N, 3]
    origin_T = frames.se2_relative(world[0], world)  # [N, 3]
    edge_index = complete_edge_index(n)
    if scores is None:
        scores = pair_score_matrix(space, rolled, width)
    boundary = np.empty((n, width), dtype=np.float32)
    covis = np.empty((edge_index.shape[1], width), dtype=np.float32)
    corr = np.empty((edge_index.shape[1], width), dtype=np.float32)
    for e, (s, t) in enumerate(edge_index.T.tolist()):
        lab = pair_labels(space, rolled[s], rolled[t], width)
        covis[e] = lab.covis
        corr[e] = lab.corr
        boundary[s] = lab.boundary  # the same for every target of s
    src, dst = edge_index
    return dict(
        edge_index=edge_index,
        node_rank=torch.arange(n),
        pose=torch.from_numpy(frames.pose_to_vec4(origin_T)).float(),
        world_pose=torch.from_numpy(world),
        boundary=torch.from_numpy(boundary),
        covis=torch.from_numpy(covis),
        corr=torch.from_numpy(corr),
        score=torch.from_numpy(np.asarray(scores, dtype=np.float32)[src.numpy(), dst.numpy()]),
        pano_id=[p.pano_id for p in panos],
        space_id=space_id or space.space_id,
        num_nodes=n,
    )


# ----------------------------------------------------------------------------
# Datasets of groups
# ----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class GroupSpec:
    """One group: the space's position in the dataset's list and the ordered pano positions."""

    space: int
    panos: tuple[int, ...]


class GroupDataset(Dataset):
    """Groups of ``group_sizes`` panoramas drawn from spaces, as PyG graphs.

    Two modes:

    * ``train``: item ``k`` of epoch ``e`` draws a random space that has enough panoramas, a
      random subset of a random size from ``group_sizes`` in random order (random origin) and, with
      ``augment``, a random roll of every panorama (paper §3.5). The draw is a pure function of
      ``(seed, epoch, k)``, so a resumed run sees the same groups; call :meth:`set_epoch`.
    * ``eval``: a fixed, seeded list of up to ``groups_per_size`` distinct groups per size, drawn
      without replacement over (space, subset), no augmentation (:attr:`groups`).

    Args:
        spaces: the spaces (each with its panoramas).
        width: ``W``, feature columns of the labels.
        image_loader: ``pano -> uint8 [3, H, 2H]`` (an :class:`ImageCache`).
        group_sizes: the sizes to draw (2 gives CoVisPose pairs).
        mode: ``"train"`` or ``"eval"``.
        epoch_size: items per training epoch (default: one per space and size).
        groups_per_size: eval groups per size.
        min_pair_score: drop groups that contain a pair with a ground-truth co-visibility score at
            or below this value (e.g. ``0.1`` for CoVisPose pairs: a pair that sees nothing in
            common has no defined relative pose to regress from images). ``None`` keeps all.
        augment: random rolls in train mode.
        seed: base seed.
        trunk_cache: with a cache of frozen-trunk taps, groups carry ``taps`` (cached trunk
            features, :func:`build_group_from_taps`) instead of ``img``: in train mode a random
            photometric variant of each panorama per draw, in eval mode variant 0 (the image
            itself); the rolls of ``augment`` are then multiples of :attr:`roll_step` columns,
            so that the taps roll by whole columns of the trunk's stride, and the labels with them.
            (default: ``None``, images)
    """

    def __init__(
        self,
        spaces: Sequence[Space],
        width: int,
        image_loader: ImageLoader,
        *,
        group_sizes: Sequence[int] = (3, 4, 5),
        mode: str = "train",
        epoch_size: int | None = None,
        groups_per_size: int = 100,
        min_pair_score: float | None = None,
        augment: bool = True,
        seed: int = 0,
        trunk_cache: TrunkFeatureCache | None = None,
    ) -> None:
        super().__init__()
        if mode not in ("train", "eval"):
            raise ValueError(f"GroupDataset: mode must be 'train' or 'eval', got {mode!r}")
        self.width = width
        self.image_loader = image_loader
        self.group_sizes = tuple(sorted(int(n) for n in group_sizes))
        self.mode = mode
        self.augment = augment and mode == "train"
        self.seed = seed
        self.min_pair_score = min_pair_score
        self.epoch = 0
        self.trunk_cache = None
        self.set_trunk_cache(trunk_cache)
        # Pair scores are a function of the layout and the positions only: compute them once.
        self.spaces = [s for s in spaces if len(s.panos) >= min(self.group_sizes)]
        self.scores = [pair_score_matrix(s, s.panos, width) for s in self.spaces]
        self._eligible = {n: [i for i, s in enumerate(self.spaces) if len(s.panos) >= n] for n in self.group_sizes}
        if not any(self._eligible.values()):
            raise ValueError(
                f"GroupDataset: no space has at least {min(self.group_sizes)} panoramas "
                f"({len(spaces)} spaces given)"
            )
        self.epoch_size = epoch_size or len(self.spaces) * len(self.group_sizes)
        self.groups: list[GroupSpec] = self._eval_groups(groups_per_size) if mode == "eval" else []

    # -- selection --------------------------------------------------------------------------
    def _ok(self, space: int, panos: Sequence[int]) -> bool:
        if self.min_pair_score is None:
            return True
        sub = self.scores[space][np.ix_(panos, panos)]
        return bool((sub[np.triu_indices(len(panos), 1)] > self.min_pair_score).all())

    def _eval_groups(self, per_size: int) -> list[GroupSpec]:
        rng = np.random.default_rng([self.seed, 7919])
        out: list[GroupSpec] = []
        for n in self.group_sizes:
            pool = [
                GroupSpec(i, c)
                for i in self._eligible[n]
                for c in itertools.combinations(range(len(self.spaces[i].panos)), n)
                if self._ok(i, c)
            ]
            # Balance over spaces: big spaces would otherwise dominate the enumeration.
            weights = np.array([1.0 / math.comb(len(self.spaces[g.space].panos), n) for g in pool])
            k = min(per_size, len(pool))
            if k:
                pick = rng.choice(len(pool), size=k, replace=False, p=weights / weights.sum())
                out.extend(pool[j] for j in sorted(pick))
        return out

    def _draw(self, idx: int) -> tuple[GroupSpec, list[int]]:
        rng = np.random.default_rng([self.seed, self.epoch, idx])
        sizes = [n for n in self.group_sizes if self._eligible[n]]
        for _ in range(100):
            n = int(rng.choice(sizes))
            space = int(rng.choice(self._eligible[n]))
            panos = tuple(int(p) for p in rng.permutation(len(self.spaces[space].panos))[:n])
            if self._ok(space, panos):
                break
        if not self.augment:
            rolls = [0] * n
        elif self.trunk_cache is None:
            rolls = rng.integers(0, self.width, size=n).tolist()
        else:
            step = self.roll_step
            rolls = (rng.integers(0, max(1, self.width // step), size=n) * step).tolist()
        return GroupSpec(space, panos), rolls

    def _variants(self, idx: int, n: int) -> list[int]:
        """Photometric variants of training item ``idx``'s ``n`` panoramas (a pure function of
        ``(seed, epoch, idx)``, drawn apart from the group so that the groups stay those of
        image training)."""
        rng = np.random.default_rng([self.seed, self.epoch, idx, 1])
        return rng.integers(0, self.trunk_cache.num_variants, size=n).tolist()

    @property
    def roll_step(self) -> int:
        """Training rolls are multiples of this many feature columns: 1 with images; with a
        ``trunk_cache``, the fewest columns whose image width is a multiple of the trunk's stride."""
        if self.trunk_cache is None:
            return 1
        px_per_col = 2 * self.trunk_cache.height // self.width
        return self.trunk_cache.roll_step // math.gcd(self.trunk_cache.roll_step, px_per_col)

    def set_trunk_cache(self, cache: TrunkFeatureCache | None) -> None:
        """Read cached trunk taps from ``cache`` (``None``: images), see the class docstring.

        Raises:
            ValueError: when the cache's image width ``2H`` is not a multiple of ``W``.
        """
        if cache is not None and (2 * cache.height) % self.width:
            raise ValueError(f"GroupDataset: the trunk cache's image width {2 * cache.height} is not a "
                             f"multiple of W={self.width}")
        self.trunk_cache = cache

    def set_epoch(self, epoch: int) -> None:
        """Select the training epoch (the random draws depend on it)."""
        self.epoch = int(epoch)

    # -- Dataset API ------------------------------------------------------------------------
    def len(self) -> int:
        return len(self.groups) if self.mode == "eval" else self.epoch_size

    def spec(self, idx: int) -> GroupSpec:
        """The group of item ``idx`` (for evaluation: which space and panoramas)."""
        return self.groups[idx] if self.mode == "eval" else self._draw(idx)[0]

    def get(self, idx: int) -> Data:
        if self.mode == "eval":
            g, rolls = self.groups[idx], None
        else:
            g, rolls = self._draw(idx)
        space = self.spaces[g.space]
        panos = [space.panos[p] for p in g.panos]
        if self.trunk_cache is not None:
            cache = self.trunk_cache
            variants = [0] * len(panos) if self.mode == "eval" else self._variants(idx, len(panos))
            return build_group_from_taps(
                space, panos, self.width,
                [cache.sample(p.image_path, variant=v) for p, v in zip(panos, variants)],
                cache.tap_strides, 2 * cache.height,
                rolls=rolls, variants=variants, scores=self.scores[g.space][np.ix_(g.panos, g.panos)],
            )
        data = build_group(
            space,
            panos,
            self.width,
            [self.image_loader(p) for p in panos],
            rolls=rolls,
            scores=self.scores[g.space][np.ix_(g.panos, g.panos)],
        )
        return data
