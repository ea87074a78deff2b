"""CoVisPose: pairwise pose and dense column-wise cues of two panoramas (Hutchcroft et al. 2022).

``ψ_a + seg_0 ‖ ψ_b + seg_1`` (``2W`` tokens) → transformer encoder → dense head θ_DC on every
token and pose head on all tokens → ``a_T_b`` (pose of ``b`` in ``a``'s frame).

The encoder is a plain ``ModuleList`` of ``nn.TransformerEncoderLayer`` without a final norm; the
pre-norm final ``LayerNorm`` belongs to each head instead. So Graph-CoVis, whose EFMs are these
layers, reproduces this encoder's output exactly (:meth:`GraphCoVis.from_covispose`).
"""
from __future__ import annotations

import math
from pathlib import Path

import torch
from torch import Tensor, nn

from ..nn.checks import check_shape
from ..nn.features import FeatureExtractor
from .config import CoVisPoseConfig

__all__ = ["CoVisPose", "DenseHead", "PoseDecoder"]


class DenseHead(nn.Module):
    r"""θ_DC: one linear layer per token → boundary, correspondence and co-visibility.

    ``tokens [..., T, D] -> dict(boundary [..., T], corr [..., T, 2], covis_logit [..., T])``.

    * ``boundary``: floor-wall boundary elevation (radians), ``-π/2 · sigmoid(z)``, so always in
      ``(-π/2, 0)`` (below the horizon, as every label) and ``-π/4`` at initialisation.
    * ``corr``: raw ``(cos, sin)`` of the corresponding azimuth in the other image (wrap-safe;
      the angle is ``atan2(sin, cos)``, any scale).
    * ``covis_logit``: co-visibility logit.

    Args:
        d_model (int): token size.
        norm (bool): ``LayerNorm`` before the linear layer (the pre-norm encoder's final norm).
    """

    def __init__(self, d_model: int, norm: bool = True) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(d_model) if norm else nn.Identity()
        self.linear = nn.Linear(d_model, 4)

    def forward(self, tokens: Tensor) -> dict[str, Tensor]:
        z = self.linear(self.norm(tokens))
        return {
            "boundary": -0.5 * math.pi * torch.sigmoid(z[..., 0]),
            "corr": z[..., 1:3],
            "covis_logit": z[..., 3],
        }


class PoseDecoder(nn.Module):
    r"""θ_P: three fully connected layers, Mish between the first two (as the paper states).

    ``tokens [B, T, D] -> [B, 4] = (t_x, t_y, cos, sin)`` (metres, raw rotation vector).
    ``input="flatten"`` feeds all ``T·D`` numbers (keeps each column's position, ties the head to
    ``T``, fixed per config); ``"mean"`` pools the tokens first.
    """

    def __init__(self, num_tokens: int, d_model: int, hidden: int, input: str = "flatten",
                 norm: bool = True) -> None:
        super().__init__()
        self.num_tokens = num_tokens
        self.input = input
        self.norm = nn.LayerNorm(d_model) if norm else nn.Identity()
        in_features = num_tokens * d_model if input == "flatten" else d_model
        self.mlp = nn.Sequential(
            nn.Linear(in_features, hidden), nn.Mish(), nn.Linear(hidden, hidden), nn.Linear(hidden, 4)
        )

    def forward(self, tokens: Tensor) -> Tensor:
        check_shape(tokens, ("B", "T", "D"), "tokens", T=self.num_tokens)
        h = self.norm(tokens)
        h = h.flatten(1) if self.input == "flatten" else h.mean(dim=1)
        return self.mlp(h)


def _encoder_layer(d_model: int, nhead: int, dim_feedforward: int, dropout: float,
                   norm_first: bool) -> nn.TransformerEncoderLayer:
    return nn.TransformerEncoderLayer(
        d_model, nhead, dim_feedforward, dropout, batch_first=True, norm_first=norm_first
    )


class CoVisPose(nn.Module):
    r"""Pairwise CoVisPose model.

    Args:
        cfg (CoVisPoseConfig, optional): configuration (default: the ``cpu`` preset).
        backbone_weights (str or Path, optional): torchvision ResNet ``state_dict`` file (e.g.
            ImageNet weights) for ψ's trunk; never downloaded. (default: :obj:`None`)

    Outputs (dict) for a batch of ``B`` pairs ``(a, b)``: ``pose [B, 4]`` = ``a_T_b`` (metres,
    raw ``(cos, sin)``), and for the ``2W`` tokens (first ``W``: ``a``'s columns toward ``b``;
    last ``W``: ``b``'s toward ``a``) ``boundary [B, 2W]`` (radians), ``corr [B, 2W, 2]``
    (``(cos, sin)`` of the azimuth in the other image), ``covis_logit [B, 2W]``.
    """

    def __init__(self, cfg: CoVisPoseConfig | None = None,
                 backbone_weights: str | Path | None = None) -> None:
        super().__init__()
        self.cfg = cfg if cfg is not None else CoVisPoseConfig.preset("cpu")
        c, d = self.cfg, self.cfg.d_model
        self.num_columns = c.feature.num_columns
        self.features = FeatureExtractor.from_config(c.feature, backbone_weights=backbone_weights)
        self.segment_embedding = nn.Embedding(2, d)
        self.layers = nn.ModuleList(
            _encoder_layer(d, c.nhead, c.dim_feedforward, c.dropout, c.norm_first)
            for _ in range(c.num_layers)
        )
        self.dense_head = DenseHead(d, norm=c.norm_first)
        self.pose_head = PoseDecoder(2 * self.num_columns, d, c.pose_hidden, c.pose_input, c.norm_first)

    def encode_pair(self, feat_a: Tensor, feat_b: Tensor) -> Tensor:
        """Encoder output ``[B, 2W, D]`` (before the heads' norm) of ``ψ_a, ψ_b [B, W, D]``."""
        d = self.cfg.d_model
        dims = check_shape(feat_a, ("B", "W", "D"), "feat_a", W=self.num_columns, D=d)
        check_shape(feat_b, ("B", "W", "D"), "feat_b", B=dims["B"], W=self.num_columns, D=d)
        seg = self.segment_embedding.weight
        h = torch.cat([feat_a + seg[0], feat_b + seg[1]], dim=1)
        for layer in self.layers:
            h = layer(h)
        return h

    def forward_features(self, feat_a: Tensor, feat_b: Tensor) -> dict[str, Tensor]:
        """Outputs from precomputed ``ψ_a, ψ_b [B, W, D]`` (compute ψ once per panorama)."""
        h = self.encode_pair(feat_a, feat_b)
        out = self.dense_head(h)
        out["pose"] = self.pose_head(h)
        out["tokens"] = h  # encoder output [B, 2W, D], for the optional matching loss
        return out

    def forward(self, img_a: Tensor, img_b: Tensor) -> dict[str, Tensor]:
        """Outputs for panoramas ``img_a, img_b [B, 3, H, 2H]`` (uint8 or float in [0, 1])."""
        b = img_a.shape[0]
        if img_b.shape != img_a.shape:
            raise ValueError(f"img_b: expected shape {list(img_a.shape)} (as img_a), got {list(img_b.shape)}")
        feat = self.features(torch.cat([img_a, img_b], dim=0))
        return self.forward_features(feat[:b], feat[b:])

    def forward_batch(self, data) -> dict[str, Tensor]:
        """Outputs for a PyG batch of ``B`` pairs (groups of ``N = 2``, see ``data/groups.py``).

        Row ``g`` is graph ``g``'s pair ``(0, 1)``: ``pose`` predicts ``data.pose[1]`` = ``0_T_1``;
        dense tokens follow edge ``0 → 1`` (see :func:`graph_covis_pyg.losses.pair_edges`).
        ψ runs on ``data.img``, or after the trunk on cached ``data.taps`` when present
        (:meth:`FeatureExtractor.forward_data`).
        """
        first = _pair_first_nodes(data)
        feat = self.features.forward_data(data)
        return self.forward_features(feat[first], feat[first + 1])


def _pair_first_nodes(data) -> Tensor:
    """Global id of node 0 of each graph of a batch of pairs, ``[B]``; checks ``N = 2``."""
    ptr = getattr(data, "ptr", None)
    if ptr is None:
        ptr = torch.tensor([0, data.num_nodes], device=data.edge_index.device)
    sizes = ptr[1:] - ptr[:-1]
    if not torch.compiler.is_compiling() and bool((sizes != 2).any()):
        raise ValueError(f"data: CoVisPose expects groups of N = 2 panoramas, got sizes {sizes.tolist()}")
    return ptr[:-1]
