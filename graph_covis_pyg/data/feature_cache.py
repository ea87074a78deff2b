r"""Frozen-trunk features, computed once per (panorama, photometric variant) and kept on disk.

With a frozen trunk (``FeatureConfig(freeze_trunk=True)``, e.g. ImageNet EfficientNet-Lite0),
the trunk's taps of an image never change, so training can compute them once and run only
the rest of ψ (:meth:`FeatureExtractor.forward_from_trunk`) per step. Photometric
augmentation happens before the trunk, so each panorama gets ``num_variants`` fixed
variants (variant 0 the image itself, the others a random colour gain, exposure, gamma and
noise, deterministic by seed); the roll augmentation happens after it, on the cached taps
(:func:`roll_trunk_features`), at multiples of the trunk's stride.

Typical use::

    psi = FeatureExtractor.from_config(FeatureConfig(backbone="efficientnet_lite0", first_stage="layer2",
                                                     last_stage="layer3", image_height=128,
                                                     pretrained=True, freeze_trunk=True))
    cache = TrunkFeatureCache(psi, "~/gcv-cache/lite0", num_variants=4, seed=0)
    cache.build(all_image_paths)                      # optional: precompute, batched
    taps = stack_taps([cache.sample(p, variant=v, shift=s) for p, v, s in batch])
    tokens = psi.forward_from_trunk(taps)             # [B, W, D]

Rolling the image by ``shift`` pixels rolls ψ's ``W`` columns by ``shift * W / (2H)``: roll
every column-wise label (and rotate the pose) to match.

Files: ``<cache_dir>/<key>.pt`` (``torch.save`` of a dict, written atomically by
:mod:`graph_covis_pyg.io`), one per panorama, holding all variants' taps in float16 (``dtype``); the key
is the SHA-256 of the image file's content, the trunk's fingerprint (backbone, taps and
every weight, :func:`~graph_covis_pyg.nn.backbones.trunk_fingerprint`), the input size and the
variant recipe, so a changed image, trunk or recipe never reads stale features. A damaged
file is recomputed.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
from collections import OrderedDict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from ..io import atomic_write_bytes, file_sha256
from ..nn.backbones import trunk_fingerprint
from ..nn.features import FeatureExtractor, roll_trunk_features
from .images import load_pano

__all__ = [
    "PhotometricConfig",
    "TrunkFeatureCache",
    "photometric_variant",
    "roll_trunk_features",
    "stack_taps",
]

_FORMAT = 1


@dataclass(frozen=True)
class PhotometricConfig:
    """Ranges of the photometric variants (each drawn uniformly per image and variant).

    ``out = clip((img · gain_c · exposure) ** gamma + N(0, noise²), 0, 1)`` on images in [0, 1].

    Attributes:
        gain: per-channel colour gain range (white balance).
        exposure: global brightness factor range.
        gamma: gamma exponent range.
        noise: range of the Gaussian noise standard deviation (image units).
    """

    gain: tuple[float, float] = (0.6, 1.4)
    exposure: tuple[float, float] = (0.6, 1.3)
    gamma: tuple[float, float] = (0.7, 1.4)
    noise: tuple[float, float] = (0.0, 0.04)


def photometric_variant(img: Tensor | np.ndarray, seed: int | Sequence[int],
                        config: PhotometricConfig = PhotometricConfig()) -> Tensor:
    """A random photometric variant of ``img``, the same for the same ``seed``.

    Args:
        img: ``[3, H, W]`` (or ``[B, 3, H, W]``, one draw for all) uint8 (0..255) or float (0..1).
        seed: seed (or seed sequence) of :func:`numpy.random.default_rng`: the draw of gain,
            exposure, gamma and the noise image depends on nothing else.
        config: the ranges.

    Returns:
        float32 ``[3, H, W]`` in [0, 1] (same shape as ``img``).
    """
    x = torch.as_tensor(img)
    x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
    if x.shape[-3] != 3:
        raise ValueError(f"photometric_variant: expected [..., 3, H, W], got {tuple(x.shape)}")
    rng = np.random.default_rng(seed)
    gain = torch.from_numpy(rng.uniform(*config.gain, 3).astype(np.float32))[:, None, None]
    exposure = float(rng.uniform(*config.exposure))
    gamma = float(rng.uniform(*config.gamma))
    sd = float(rng.uniform(*config.noise))
    noise = torch.from_numpy(rng.standard_normal(tuple(x.shape), dtype=np.float32))
    y = (x * gain * exposure).clamp_min(0) ** gamma + noise * sd
    return y.clamp_(0.0, 1.0)


def stack_taps(samples: Sequence[Sequence[Tensor]]) -> list[Tensor]:
    """Batch per-image taps: ``B`` lists of ``[C_k, h_k, w_k]`` ``->`` a list of ``[B, C_k, h_k, w_k]``."""
    if not samples:
        raise ValueError("stack_taps: no samples")
    return [torch.stack(list(t)) for t in zip(*samples)]


class TrunkFeatureCache:
    """Trunk taps of panoramas and their photometric variants, computed once.

    Args:
        extractor: ψ with ``freeze_trunk=True`` (only its trunk and input size are used). The
            trunk's fingerprint is taken here: make the cache after loading the trunk's weights.
        cache_dir: folder of the ``.pt`` files (created when missing); ``None``: memory only.
        num_variants: variants per panorama ``k`` (>= 1).
        seed: seed of the photometric variants; variant ``v`` of an image draws from
            ``default_rng([seed, image digest, v])``.
        photometric: ranges of the variants.
        include_original: variant 0 is the image itself (``False``: all ``k`` are random).
        batch_size: images per trunk forward when computing.
        max_items: keep at most this many panoramas in memory (``None``: all). One panorama
            costs ``k · Σ C_k h_k w_k · 2`` bytes, :attr:`bytes_per_pano`.
        image_loader: ``(path, height) -> uint8 [3, H, 2H]`` (default
            :func:`graph_covis_pyg.data.images.load_pano`).
        dtype: storage dtype of the taps (``torch.float32`` keeps the trunk's output exactly, at
            twice the size).

    Raises:
        ValueError: when ``extractor.freeze_trunk`` is false (a trained trunk's features
            change every step), or ``num_variants < 1``.
    """

    def __init__(
        self,
        extractor: FeatureExtractor,
        cache_dir: str | os.PathLike | None = None,
        num_variants: int = 4,
        seed: int = 0,
        photometric: PhotometricConfig = PhotometricConfig(),
        include_original: bool = True,
        batch_size: int = 16,
        max_items: int | None = None,
        image_loader: Callable[[Path, int], np.ndarray] | None = None,
        dtype: torch.dtype = torch.float16,
    ) -> None:
        if not extractor.freeze_trunk:
            raise ValueError("TrunkFeatureCache: the extractor's trunk must be frozen (freeze_trunk=True)")
        if num_variants < 1:
            raise ValueError(f"TrunkFeatureCache: num_variants={num_variants} must be >= 1")
        self.extractor = extractor
        self.cache_dir = Path(cache_dir).expanduser() if cache_dir is not None else None
        self.num_variants = int(num_variants)
        self.seed = int(seed)
        self.photometric = photometric
        self.include_original = include_original
        self.batch_size = int(batch_size)
        self.max_items = max_items
        self.image_loader = image_loader or load_pano
        self.dtype = dtype
        self.height = extractor.image_height
        self.tap_strides = extractor.tap_strides
        self.tap_shapes = extractor.tap_shapes()
        loader = getattr(self.image_loader, "__qualname__", "")
        #: Everything besides the image that the cached taps depend on (part of every key).
        self.recipe = (f"format={_FORMAT}|trunk={trunk_fingerprint(extractor.trunk)}|H={self.height}|"
                       f"k={self.num_variants}|seed={self.seed}|original={include_original}|"
                       f"photometric={dataclasses.astuple(photometric)}|loader={loader}"
                       + ("" if dtype == torch.float16 else f"|dtype={dtype}"))
        self._mem: OrderedDict[str, list[Tensor]] = OrderedDict()
        self._digests: dict[tuple[str, int, int], str] = {}

    # -- keys -----------------------------------------------------------------------------
    @property
    def roll_step(self) -> int:
        """Rolls of the image (pixels) that :meth:`sample` accepts are multiples of this."""
        return max(self.tap_strides)

    @property
    def bytes_per_pano(self) -> int:
        """Bytes of one panorama's ``k`` variants (:attr:`dtype`), in memory and about on disk."""
        return torch.empty((), dtype=self.dtype).element_size() * self.num_variants * sum(c * h * w for c, h, w in self.tap_shapes)

    def image_digest(self, path: str | os.PathLike) -> str:
        """SHA-256 of the image file (memoised by path, size and modification time)."""
        path = Path(path)
        st = path.stat()
        memo = (str(path.resolve()), st.st_size, st.st_mtime_ns)
        digest = self._digests.get(memo)
        if digest is None:
            digest = self._digests[memo] = file_sha256(path)
        return digest

    def key(self, path: str | os.PathLike) -> str:
        """The cache key of ``path``: hex SHA-256 of image digest + trunk + input size + recipe."""
        return hashlib.sha256(f"{self.image_digest(path)}|{self.recipe}".encode()).hexdigest()

    def file(self, path: str | os.PathLike) -> Path | None:
        """The cache file of ``path`` (``None`` without ``cache_dir``)."""
        return self._file_of(self.key(path))

    def _file_of(self, key: str) -> Path | None:
        return None if self.cache_dir is None else self.cache_dir / f"{key}.pt"

    # -- variants -------------------------------------------------------------------------
    def _variant_seed(self, digest: str, variant: int) -> list[int]:
        return [self.seed, int(digest[:15], 16), variant]

    def variant_images(self, path: str | os.PathLike) -> Tensor:
        """All variants of the panorama at ``path``: float32 ``[k, 3, H, 2H]`` in [0, 1]."""
        path = Path(path)
        img = torch.from_numpy(np.ascontiguousarray(self.image_loader(path, self.height)))
        digest = self.image_digest(path)
        out = []
        for v in range(self.num_variants):
            if v == 0 and self.include_original:
                out.append(img.float() / 255.0)
            else:
                out.append(photometric_variant(img, self._variant_seed(digest, v), self.photometric))
        return torch.stack(out)

    # -- features -------------------------------------------------------------------------
    def _compute(self, imgs: Tensor) -> list[Tensor]:
        feats: list[list[Tensor]] = []
        with torch.no_grad():  # not inference_mode: the taps must be usable under autograd
            for i in range(0, len(imgs), self.batch_size):
                taps = self.extractor.trunk_features(imgs[i:i + self.batch_size])
                feats.append([t.to(self.dtype).contiguous() for t in taps])
        return [torch.cat(t) for t in zip(*feats)]

    def _read(self, file: Path) -> list[Tensor] | None:
        try:
            obj = torch.load(file, map_location="cpu", weights_only=True)
            taps = list(obj["taps"])
            ok = obj.get("recipe") == self.recipe and len(taps) == len(self.tap_shapes) and all(
                tuple(t.shape) == (self.num_variants, *s) and t.dtype == self.dtype
                for t, s in zip(taps, self.tap_shapes))
        except Exception:  # noqa: BLE001 - any unreadable file is rebuilt
            return None
        return taps if ok else None

    def _write(self, file: Path, taps: list[Tensor]) -> None:
        obj = {"format": _FORMAT, "recipe": self.recipe, "taps": taps}
        atomic_write_bytes(file, lambda f: torch.save(obj, f), fsync=False)

    def _remember(self, key: str, taps: list[Tensor]) -> None:
        if self.max_items is not None and self.max_items <= 0:
            return
        self._mem[key] = taps
        self._mem.move_to_end(key)
        while self.max_items is not None and len(self._mem) > self.max_items:
            self._mem.popitem(last=False)

    def get(self, path: str | os.PathLike) -> list[Tensor]:
        """All variants' taps of the panorama at ``path``: float16 ``[k, C_i, h_i, w_i]`` per tap
        (memory, else disk, else computed and stored)."""
        key = self.key(path)
        taps = self._mem.get(key)
        if taps is not None:
            self._mem.move_to_end(key)
            return taps
        file = self._file_of(key)
        if file is not None and file.exists():
            taps = self._read(file)
        if taps is None:
            taps = self._compute(self.variant_images(path))
            if file is not None:
                self._write(file, taps)
        self._remember(key, taps)
        return taps

    def build(self, paths: Iterable[str | os.PathLike], progress: bool = False) -> int:
        """Compute and store every panorama in ``paths`` that is not cached yet (batched over
        panoramas); returns how many were computed. ``progress``: a tqdm bar."""
        todo = []
        for p in paths:
            key = self.key(p)
            file = self._file_of(key)
            if key in self._mem or (file is not None and file.exists() and self._read(file) is not None):
                continue
            todo.append(Path(p))
        per = max(1, self.batch_size // self.num_variants)
        chunks = range(0, len(todo), per)
        if progress:
            from tqdm import tqdm

            chunks = tqdm(chunks, desc="trunk features", unit=f"x{per} panos")
        for i in chunks:
            group = todo[i:i + per]
            taps = self._compute(torch.cat([self.variant_images(p) for p in group]))
            for j, p in enumerate(group):
                one = [t[j * self.num_variants:(j + 1) * self.num_variants].clone() for t in taps]
                key = self.key(p)
                file = self._file_of(key)
                if file is not None:
                    self._write(file, one)
                self._remember(key, one)
        return len(todo)

    def sample(self, path: str | os.PathLike, variant: int = 0, shift: int = 0) -> list[Tensor]:
        """Taps of one variant of one panorama, rolled as the image rolled by ``shift`` pixels.

        Args:
            path: the panorama's image file.
            variant: ``0 <= variant < num_variants``.
            shift: roll in pixels of the ``[3, H, 2H]`` input, a multiple of :attr:`roll_step`
                (any sign; wraps).

        Returns:
            float16 ``[C_i, h_i, w_i]`` per tap; equal (to float16 rounding) to the taps of
            ``torch.roll(variant_images(path)[variant], shift, -1)``. With ``shift=0`` these are
            views of the cached tensors: do not modify them in place.
        """
        if not 0 <= variant < self.num_variants:
            raise ValueError(f"sample: variant={variant} outside [0, {self.num_variants})")
        taps = [t[variant] for t in self.get(path)]
        return roll_trunk_features(taps, shift, self.tap_strides) if shift else taps

    def __len__(self) -> int:
        return len(self._mem)

    def __repr__(self) -> str:
        where = str(self.cache_dir) if self.cache_dir is not None else "memory"
        return (f"TrunkFeatureCache({self.extractor.backbone_name}, H={self.height}, k={self.num_variants}, "
                f"seed={self.seed}, {where}, {self.bytes_per_pano / 1024:.0f} KiB/pano)")
