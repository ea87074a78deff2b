from __future__ import annotations

from typing import Any

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from torch_geometric.nn.conv import MessagePassing
from torch_geometric.utils import degree

from .checks import check_edge_index, check_shape

__all__ = ["GraphCoVisConv"]


class GraphCoVisConv(MessagePassing):
    r"""The Graph-CoVis message-passing layer from the `"Graph-CoVis: GNN-based Multi-view
    Panorama Global Pose Estimation" <https://arxiv.org/abs/2304.13201>`_ paper (CVPR 2023
    OmniCV workshop), on sequence-valued node and edge features.

    For every edge :math:`(j, i)` (source :math:`j`, target :math:`i`):

    .. math::
        \mathbf{e}_{ji}^{\prime} &= \theta_E(\mathbf{e}_{ji})
        \qquad \text{(EFM: transformer encoder layer on the edge's } L_e \text{ tokens)}

        \mathbf{m}_{j \rightarrow i} &= \theta_M\big(\mathbf{x}_i,\;
        \mathbf{x}_j \Vert \mathbf{e}_{ji}^{\prime}\big)
        \qquad \text{(MCM: transformer decoder layer, query } \mathbf{x}_i \text{, memory of }
        L + L_e \text{ tokens)}

        \mathbf{x}_i^{\prime} &= \frac{1}{|\mathcal{N}(i)|} \sum_{j \in \mathcal{N}(i)}
        \mathbf{m}_{j \rightarrow i}
        \qquad \text{(NFM: mean aggregation)}

    where :math:`\Vert` concatenates along the token axis. Edges are updated from edges only,
    so stacking layers applies the EFMs in sequence to the input edge features.

    A node without incoming edges keeps its features (:math:`\mathbf{x}_i^{\prime} =
    \mathbf{x}_i`) instead of the zeros a plain mean aggregation would give: every message
    already contains :math:`\mathbf{x}_i` through the decoder's residual path, so this is the
    natural "no news" value. With another :obj:`aggr` (e.g. :obj:`"sum"`), that residual is
    aggregated too.

    Args:
        d_model (int): token size :math:`D` of node and edge features.
        nhead (int): attention heads of the EFM and MCM.
        dim_feedforward (int): feed-forward size of the EFM and MCM.
        dropout (float, optional): dropout of the EFM and MCM. (default: :obj:`0.0`)
        norm_first (bool, optional): pre-norm transformer layers (as
            :class:`torch.nn.TransformerEncoderLayer`). (default: :obj:`True`)
        **kwargs (optional): Additional arguments of
            :class:`torch_geometric.nn.conv.MessagePassing` (default :obj:`aggr="mean"`).

    Shapes:
        - **input:** node features :math:`(|\mathcal{V}|, L, D)`, edge indices
          :math:`(2, |\mathcal{E}|)`, edge features :math:`(|\mathcal{E}|, L_e, D)`
        - **output:** node features :math:`(|\mathcal{V}|, L, D)`, edge features
          :math:`(|\mathcal{E}|, L_e, D)`

    :math:`L = L_e = 1` gives a layer on plain vector features.
    """

    def __init__(
        self,
        d_model: int,
        nhead: int,
        dim_feedforward: int,
        dropout: float = 0.0,
        norm_first: bool = True,
        **kwargs: Any,
    ) -> None:
        kwargs.setdefault("aggr", "mean")
        super().__init__(node_dim=0, **kwargs)
        self.d_model = d_model
        self.nhead = nhead
        self.dim_feedforward = dim_feedforward
        self.dropout = dropout
        self.norm_first = norm_first
        self.efm = nn.TransformerEncoderLayer(
            d_model, nhead, dim_feedforward, dropout, batch_first=True, norm_first=norm_first
        )
        self.mcm = nn.TransformerDecoderLayer(
            d_model, nhead, dim_feedforward, dropout, batch_first=True, norm_first=norm_first
        )
        self.reset_parameters()

    def reset_parameters(self) -> None:
        super().reset_parameters()
        for layer in (self.efm, self.mcm):
            for m in layer.modules():
                if isinstance(m, nn.MultiheadAttention):
                    m._reset_parameters()  # its packed in-projection has no public reset
                elif m is not layer and hasattr(m, "reset_parameters"):
                    m.reset_parameters()

    # The decoder's self-attention step depends on the query node only, so it runs once per
    # node instead of once per edge. In the cross-attention, the query projection depends on the
    # target node only and the key/value projections of the memory's node half on the source
    # node only, so those run once per node too; only the edge half's keys/values, the attention
    # itself and the feed-forward run per edge. Together they equal ``self.mcm(x_i, x_j ‖ e_ji)``
    # (tested).
    def _self_attention_step(self, x: Tensor) -> Tensor:
        m = self.mcm
        if self.norm_first:
            h = m.norm1(x)
            return x + m.dropout1(m.self_attn(h, h, h, need_weights=False)[0])
        return m.norm1(x + m.dropout1(m.self_attn(x, x, x, need_weights=False)[0]))

    def _in_proj(self, t: Tensor, which: int) -> Tensor:
        """The cross-attention's query (0), key (1) or value (2) projection of ``t [..., D]``."""
        a, d = self.mcm.multihead_attn, self.d_model
        return F.linear(t, a.in_proj_weight[which * d:(which + 1) * d], a.in_proj_bias[which * d:(which + 1) * d])

    def _node_projections(self, x: Tensor, query: Tensor) -> dict[str, Tensor]:
        m = self.mcm
        q_in = m.norm2(query) if self.norm_first else query
        return {"q": self._in_proj(q_in, 0), "kx": self._in_proj(x, 1), "vx": self._in_proj(x, 2)}

    def _cross_and_ff_step(self, query: Tensor, q: Tensor, k: Tensor, v: Tensor) -> Tensor:
        m, a = self.mcm, self.mcm.multihead_attn
        e, length, d = q.shape
        h = self.nhead

        def heads(t: Tensor) -> Tensor:  # [E, T, D] -> [E, H, T, D / H]
            return t.view(e, t.shape[1], h, d // h).transpose(1, 2)

        att = F.scaled_dot_product_attention(heads(q), heads(k), heads(v),
                                             dropout_p=a.dropout if self.training else 0.0)
        att = a.out_proj(att.transpose(1, 2).reshape(e, length, d))
        if self.norm_first:
            y = query + m.dropout2(att)
            return y + m.dropout3(m.linear2(m.dropout(m.activation(m.linear1(m.norm3(y))))))
        y = m.norm2(query + m.dropout2(att))
        return m.norm3(y + m.dropout3(m.linear2(m.dropout(m.activation(m.linear1(y))))))

    def _propagate(self, x: Tensor, edge_index: Tensor, edge_attr: Tensor, n: int) -> Tensor:
        query = self._self_attention_step(x)
        out = self.propagate(edge_index, query=query, **self._node_projections(x, query),
                             ke=self._in_proj(edge_attr, 1), ve=self._in_proj(edge_attr, 2), size=(n, n))
        has_in = degree(edge_index[1], n, dtype=torch.long) > 0
        return torch.where(has_in.view(-1, 1, 1), out, x)

    def forward(self, x: Tensor, edge_index: Tensor, edge_attr: Tensor) -> tuple[Tensor, Tensor]:
        r"""Runs one message-passing step.

        Args:
            x (torch.Tensor): node features ``[N, L, D]``.
            edge_index (torch.Tensor): ``[2, E]``; edge ``e`` sends ``edge_index[0, e]``'s
                message to ``edge_index[1, e]``.
            edge_attr (torch.Tensor): edge features ``[E, Le, D]``.

        Returns:
            ``(x' [N, L, D], edge_attr' [E, Le, D])``.
        """
        n = check_shape(x, ("N", "L", "D"), "x", D=self.d_model)["N"]
        e = check_edge_index(edge_index, n)
        check_shape(edge_attr, ("E", "Le", "D"), "edge_attr", E=e, D=self.d_model)

        edge_attr = self.efm(edge_attr)
        return self._propagate(x, edge_index, edge_attr, n), edge_attr

    def node_update(self, x: Tensor, edge_index: Tensor, edge_attr: Tensor) -> Tensor:
        r"""The node half of :meth:`forward` (MCM and NFM) from edge features the EFM has
        *already* updated: ``forward(x, ei, e) == (node_update(x, ei, efm(e)), efm(e))``.

        Edges are updated from edges only, so callers that run several node sets over one edge
        set (origin hypotheses of a group) compute ``efm(e)`` once and call this per node set.

        Args:
            x (torch.Tensor): node features ``[N, L, D]``.
            edge_index (torch.Tensor): ``[2, E]``.
            edge_attr (torch.Tensor): this layer's EFM output ``[E, Le, D]``.

        Returns:
            ``x' [N, L, D]``.
        """
        n = check_shape(x, ("N", "L", "D"), "x", D=self.d_model)["N"]
        e = check_edge_index(edge_index, n)
        check_shape(edge_attr, ("E", "Le", "D"), "edge_attr", E=e, D=self.d_model)
        return self._propagate(x, edge_index, edge_attr, n)

    def message(self, query_i: Tensor, q_i: Tensor, kx_j: Tensor, vx_j: Tensor, ke: Tensor, ve: Tensor) -> Tensor:
        return self._cross_and_ff_step(query_i, q_i, torch.cat([kx_j, ke], dim=1), torch.cat([vx_j, ve], dim=1))

    def __repr__(self) -> str:
        return (
            f"{self.__class__.__name__}({self.d_model}, nhead={self.nhead}, "
            f"dim_feedforward={self.dim_feedforward}, aggr={self.aggr})"
        )
