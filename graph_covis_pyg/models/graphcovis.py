"""Graph-CoVis: global poses of a group of panoramas by message passing (Nejatishahidin et al. 2023).

Nodes: ``x_i⁰ = ψ_i + node_embedding[node_rank_i]`` (rank 0 is the origin). Edges:
``e_st⁰ = ψ_s + seg_0 ‖ ψ_t + seg_1`` (``2W`` tokens). ``L`` :class:`GraphCoVisConv` layers, the
dense head θ_DC on ``e^L`` and the pose decoder θ_P on ``x^L`` → ``origin_T_i``.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import torch
from torch import Tensor, nn

from ..nn.checks import check_edge_index, check_shape
from ..nn.features import FeatureExtractor
from ..nn.graph_covis_conv import GraphCoVisConv
from ..nn.transformer import ResidualBlock
from .config import GraphCoVisConfig
from .covispose import CoVisPose, DenseHead, PoseDecoder

__all__ = ["GraphCoVis"]


class GraphCoVis(nn.Module):
    r"""The Graph-CoVis model.

    Args:
        cfg (GraphCoVisConfig, optional): configuration (default: the ``cpu`` preset).
        backbone_weights (str or Path, optional): torchvision ResNet ``state_dict`` file for ψ's
            trunk; never downloaded. (default: :obj:`None`)

    Outputs (dict): ``pose [N, 4]`` = ``origin_T_i`` (metres, raw ``(cos, sin)``; row of the
    origin included, the loss ignores it), and per edge ``(s, t)`` for its ``2W`` tokens (first
    ``W``: ``s``'s columns toward ``t``; last ``W``: ``t``'s toward ``s``) ``boundary [E, 2W]``
    (radians), ``corr [E, 2W, 2]`` (``(cos, sin)``), ``covis_logit [E, 2W]``.
    """

    def __init__(self, cfg: GraphCoVisConfig | None = None,
                 backbone_weights: str | Path | None = None) -> None:
        super().__init__()
        self.cfg = cfg if cfg is not None else GraphCoVisConfig.preset("cpu")
        c, d = self.cfg, self.cfg.d_model
        self.num_columns = c.feature.num_columns
        self.features = FeatureExtractor.from_config(c.feature, backbone_weights=backbone_weights)
        self.node_embedding = nn.Embedding(c.max_nodes, d)
        self.segment_embedding = nn.Embedding(2, d)
        self.convs = nn.ModuleList(
            GraphCoVisConv(d, c.nhead, c.dim_feedforward, c.dropout, c.norm_first)
            for _ in range(c.num_layers)
        )
        self.dense_head = DenseHead(d, norm=c.norm_first)
        self.pose_decoder = PoseDecoder(self.num_columns, d, c.pose_hidden, c.pose_input, c.norm_first)

    def edge_features(self, psi: Tensor, edge_index: Tensor) -> Tensor:
        """``e⁰ [E, 2W, D]`` = ``ψ_s + seg_0 ‖ ψ_t + seg_1`` for edges ``(s, t)``."""
        seg = self.segment_embedding.weight
        return torch.cat([psi[edge_index[0]] + seg[0], psi[edge_index[1]] + seg[1]], dim=1)

    def forward_features(self, psi: Tensor, edge_index: Tensor, node_rank: Tensor) -> dict[str, Tensor]:
        """Outputs from precomputed ``ψ [N, W, D]``, ``edge_index [2, E]``, ``node_rank [N]``.

        ψ does not depend on the origin, so inference over several origin hypotheses computes it
        once and calls this with different ``node_rank`` (or a batch of relabelled copies).
        """
        n = check_shape(psi, ("N", "W", "D"), "psi", W=self.num_columns, D=self.cfg.d_model)["N"]
        check_edge_index(edge_index, n)  # once, here: the layers check shapes only
        check_shape(node_rank, ("N",), "node_rank", N=n)
        self._check_node_rank(node_rank)
        x = psi + self.node_embedding(node_rank).unsqueeze(1)  # same identity on every token
        e = self.edge_features(psi, edge_index)
        for conv in self.convs:
            x, e = conv(x, edge_index, e)
        out = self.dense_head(e)
        out["pose"] = self.pose_decoder(x)
        out["tokens"] = e  # e^L [E, 2W, D], for the optional matching loss
        return out

    def edge_stack(self, psi: Tensor, edge_index: Tensor) -> list[Tensor]:
        """Edge features after every layer, ``[e¹, …, e^L]`` (each ``[E, 2W, D]``), from
        ``ψ [N, W, D]`` and ``edge_index [2, E]``.

        The EFMs read edges only, so these depend on ψ and the edge set, never on node features
        or ranks: every origin hypothesis of a group shares them, and ``dense_head(e^L)`` gives
        the dense outputs of :meth:`forward_features` without any node pass. Edge ``(s, t)``'s
        features depend on ``ψ_s, ψ_t`` only, so a sub-set of edges can be indexed out.
        """
        n = check_shape(psi, ("N", "W", "D"), "psi", W=self.num_columns, D=self.cfg.d_model)["N"]
        check_edge_index(edge_index, n)
        e = self.edge_features(psi, edge_index)
        out = []
        for conv in self.convs:
            e = conv.efm(e)
            out.append(e)
        return out

    def forward_nodes(self, psi: Tensor, edge_index: Tensor, node_rank: Tensor,
                      edges: list[Tensor]) -> Tensor:
        """Poses ``[N, 4]`` (as ``forward_features(...)["pose"]``) from ``ψ [N, W, D]``,
        ``edge_index [2, E]``, ``node_rank [N]`` and the per-layer edge features ``edges``
        (:meth:`edge_stack` of the same edge set, ``L`` tensors ``[E, 2W, D]``).

        ``forward_features(psi, ei, r)["pose"] == forward_nodes(psi, ei, r, edge_stack(psi, ei))``;
        split this way, several node sets (origin hypotheses) reuse one edge stack.
        """
        n = check_shape(psi, ("N", "W", "D"), "psi", W=self.num_columns, D=self.cfg.d_model)["N"]
        check_edge_index(edge_index, n)
        check_shape(node_rank, ("N",), "node_rank", N=n)
        if len(edges) != len(self.convs):
            raise ValueError(f"edges: expected {len(self.convs)} per-layer tensors, got {len(edges)}")
        self._check_node_rank(node_rank)
        x = psi + self.node_embedding(node_rank).unsqueeze(1)
        for conv, e in zip(self.convs, edges):
            x = conv.node_update(x, edge_index, e)
        return self.pose_decoder(x)

    def _check_node_rank(self, node_rank: Tensor) -> None:
        # The same clear error as forward_features: the identity embedding has max_nodes rows.
        if node_rank.numel() and not torch.compiler.is_compiling():
            hi = int(node_rank.max())
            if hi >= self.cfg.max_nodes or int(node_rank.min()) < 0:
                raise ValueError(
                    f"node_rank: values must lie in [0, max_nodes={self.cfg.max_nodes}) "
                    f"(GraphCoVisConfig.max_nodes), got max {hi}: the group is too large for this model"
                )

    def forward(self, data) -> dict[str, Tensor]:
        """Outputs for a PyG ``Data``/``Batch`` of groups (``img``, ``edge_index``, ``node_rank``;
        cached trunk ``taps`` instead of ``img`` run ψ after the trunk,
        :meth:`FeatureExtractor.forward_data`)."""
        return self.forward_features(self.features.forward_data(data), data.edge_index, data.node_rank)

    @classmethod
    def from_covispose(cls, covispose: CoVisPose, cfg: GraphCoVisConfig | None = None) -> "GraphCoVis":
        """A Graph-CoVis initialised from a (trained) CoVisPose model, as in the paper.

        Copies ψ, the segment embeddings, the dense head θ_DC (with its norm) and encoder layer
        ``k`` into EFM ``k`` (a :class:`~graph_covis_pyg.nn.transformer.TransformerEncoderBlock`
        loads the ``nn.TransformerEncoderLayer``'s state dict, packed in-projection split).
        With ``L`` message-passing layers and ``K`` encoder layers: ``L <= K`` copies the first
        ``L`` layers (a warning says the rest is unused); ``L > K`` makes the extra EFMs exact
        identities when ``norm_first`` (residual branches' output projections zeroed), so
        ``e^L`` still equals the CoVisPose encoder output, and leaves them randomly initialised
        otherwise (with a warning). Node embeddings, MCMs and θ_P start untrained.

        Args:
            covispose: the source model.
            cfg: target config (default: the source's sizes, its loss weights, ``max_nodes=5``);
                its ``feature`` config, ``nhead``, ``dim_feedforward`` and ``norm_first`` must
                equal the source's.
        """
        src = covispose.cfg
        if cfg is None:
            cfg = GraphCoVisConfig(
                feature=src.feature, num_layers=src.num_layers, nhead=src.nhead,
                dim_feedforward=src.dim_feedforward, dropout=src.dropout, norm_first=src.norm_first,
                loss=src.loss,
            )
        for name in ("feature", "nhead", "dim_feedforward", "norm_first"):
            if getattr(cfg, name) != getattr(src, name):
                raise ValueError(
                    f"cfg.{name}={getattr(cfg, name)!r} differs from the CoVisPose model's "
                    f"{getattr(src, name)!r}: cannot copy its weights"
                )
        model = cls(cfg)
        model.features.load_state_dict(covispose.features.state_dict())
        model.segment_embedding.load_state_dict(covispose.segment_embedding.state_dict())
        model.dense_head.load_state_dict(covispose.dense_head.state_dict())
        k = len(covispose.layers)
        for l, conv in enumerate(model.convs):
            if l < k:
                conv.efm.load_state_dict(covispose.layers[l].state_dict())
            elif cfg.norm_first:
                _zero_residual_branches(conv.efm)
        if cfg.num_layers < k:
            warnings.warn(f"from_covispose: CoVisPose encoder layers {cfg.num_layers}..{k - 1} are not used")
        elif cfg.num_layers > k and not cfg.norm_first:
            warnings.warn(f"from_covispose: EFMs {k}..{cfg.num_layers - 1} have no CoVisPose layer; "
                          "they stay randomly initialised")
        return model

    def make_identity_layers(self, start: int) -> None:
        """Make message-passing layers ``start..L-1`` exact identities, in place: each returns its
        node and edge features unchanged, yet every weight still receives gradient (so a trained
        model can grow deeper and start from its own function).

        Pre-norm layers are ``x + branch(LN(x))``: with the output projections of the EFM's
        self-attention and feed-forward zeroed the EFM is the identity; with those of the MCM's
        self-attention, cross-attention and feed-forward zeroed every message ``m_{j->i}`` is
        ``x_i``, and so is their mean.

        Raises:
            ValueError: a post-norm model (``norm_first=False``) with layers to change: a
                normalised residual sum cannot be made the identity this way.
        """
        if start < len(self.convs) and not self.cfg.norm_first:
            raise ValueError("make_identity_layers: needs a norm_first model (post-norm layers "
                             "normalise the residual sum, so they cannot start as identities)")
        for conv in self.convs[start:]:
            _zero_residual_branches(conv.efm)
            _zero_residual_branches(conv.mcm)

    def covispose_parameter_names(self) -> list[str]:
        """Names of the parameters that :meth:`from_covispose` copies (ψ, segment embeddings,
        dense head and every EFM), e.g. to train them at another learning rate."""
        copied = ("features.", "segment_embedding.", "dense_head.")
        return [n for n, _ in self.named_parameters()
                if n.startswith(copied) or (n.startswith("convs.") and ".efm." in n)]


def _zero_residual_branches(layer: nn.Module) -> None:
    # A pre-norm layer is x + SA(LN(x)) (+ CA(LN(.), memory)) + FF(LN(.)): zero outputs of every
    # branch (its output projection zeroed) make it the identity while every weight still
    # receives gradient.
    for block in layer.modules():
        if isinstance(block, ResidualBlock):
            block.zero_branch_()
