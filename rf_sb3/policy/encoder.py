"""The RouteFormer encoder: a residual Gated Graph ConvNet over the areas of a mission.

Paper eqs. (h_l), (e_l), with ``AG`` the neighbourhood aggregation and ``sigma`` the sigmoid::

    h_i^{l+1} = h_i^l + ReLU(Norm(U^l h_i^l + AG_{j ∈ N(i)}(sigma(e_ij^l) ⊙ V^l h_j^l)))
    e_ij^{l+1} = e_ij^l + ReLU(Norm(A^l e_ij^l + B^l h_i^l + C^l h_j^l))

``h^0 = W_h x_i`` (``x_i`` the ``2K`` corner coordinates of area ``i``), ``e^0 = W_e f_ij + b_e``
with the edge features ``f_ij`` of ``edge_features`` (:data:`EDGE_FEATURES`):

* ``"center"`` (default, the paper's): ``f_ij = ‖p_i - p_j‖``, the center distance (``F = 1``);
* ``"corners"``: the center distance followed by the ``K × K`` corner-to-corner distances
  ``‖c_{i,a} - c_{j,b}‖`` (row-major in ``(a, b)``; ``F = 1 + K²``), the distances of every
  way to leave area ``i`` by a corner and enter area ``j`` by one (what a transit between them
  costs, which the center distance only approximates when areas are large and close).

Column 0 of ``W_e`` multiplies the center distance in both, so a ``"corners"`` encoder whose other
columns are zero computes what the ``"center"`` encoder with the same column 0 computes
(:func:`rf_sb3.algos.warm_start.init_policy_from` warm-starts one from the other that way).

Choices the paper leaves open (documented here, tested in ``tests/test_policy_encoder.py``):

* ``N(i)`` = every real area, ``i`` itself included (a self-loop with distance 0), or with
  ``knn=k`` the area itself and its ``k`` nearest real areas by center distance;
* padded areas (``area_mask`` false) are never neighbours and are excluded from normalization
  statistics, so they cannot influence real areas; their outputs are set to zero;
* the last layer's edge update is not computed and has no parameters: the decoder reads only
  ``h^L``, so ``e^L`` would be dead weight (the paper configuration then has 359,264 actor
  parameters with the paper's form of Networks II/III, close to the paper's "about 360 k");
* layer 0's ``A^0 e^0`` is computed from the low-rank form ``e^0 = f W_e^T + b``:
  ``A^0 e^0 = f (A^0 W_e)^T + A^0 b`` (same result, an ``F``-wide instead of a ``d``-wide
  product over the edges; for ``F = 1`` the rank-1 ``dist · (A^0 w) + A^0 b``).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import torch as th
from torch import nn

from rf_sb3.policy.edge_features import EDGE_FEATURES, corner_distances, n_edge_features, outer
from rf_sb3.policy.encoder_inference import dense_inference_layer, dense_inference_layers
from rf_sb3.policy.fused_edge import fused_edge_applies, fused_edge_update
from rf_sb3.policy.gated_sum import gated_sum
from rf_sb3.policy.norm import MaskedBatchNorm, MaskedNorm, check_norm
from rf_sb3.policy.scripting import scripted

AGGREGATIONS: tuple[str, ...] = ("mean", "max", "sum")
__all__ = [
    "AGGREGATIONS",
    "EDGE_FEATURES",
    "GatedGCNEncoder",
    "GatedGCNLayer",
    "corner_distances",
    "dense_inference_layer",
    "dense_inference_layers",
    "n_edge_features",
    "outer",
]


class GatedGCNLayer(nn.Module):
    """One residual gated graph-convolution layer.

    :param dim: embedding dimension ``d``
    :param norm: see :data:`rf_sb3.policy.norm.NORMS`
    :param aggregation: ``"mean"``, ``"max"`` or ``"sum"``
    :param update_edges: compute ``e^{l+1}`` (false for the last layer)
    """

    def __init__(self, dim: int, norm: str, aggregation: str, update_edges: bool = True):
        super().__init__()
        if aggregation not in AGGREGATIONS:
            raise ValueError(f"unknown aggregation {aggregation!r}; choose one of {list(AGGREGATIONS)}")
        self.aggregation = aggregation
        self.update_edges = update_edges
        self.U = nn.Linear(dim, dim)
        self.V = nn.Linear(dim, dim)
        self.norm_h = MaskedNorm(norm, dim)
        if update_edges:
            self.A = nn.Linear(dim, dim)
            self.B = nn.Linear(dim, dim)
            self.C = nn.Linear(dim, dim)
            self.norm_e = MaskedNorm(norm, dim)

    def inference_params(self) -> tuple[list[th.Tensor], list[float]] | None:
        """:func:`dense_inference_layer`'s ``p`` and ``eps`` for this layer, or ``None`` where it does not
        apply (``"max"`` aggregation, or a norm other than running-statistics BatchNorm in eval mode)."""
        norms = [self.norm_h] + ([self.norm_e] if self.update_edges else [])
        layers = [n.layer for n in norms]
        if self.aggregation == "max" or not all(
            isinstance(n, MaskedBatchNorm) and n.track_running_stats and not n.training for n in layers
        ):
            return None
        linears = [(self.U, self.V, layers[0])] + (
            [(self.A, self.B, self.C, layers[1])] if self.update_edges else []
        )
        p: list[th.Tensor] = []
        for group in linears:
            *lins, norm = group
            for lin in lins:
                p += [lin.weight, lin.bias]
            p += [norm.running_mean, norm.running_var, norm.weight, norm.bias]
        return p, [n.eps for n in layers]

    def _neighbours(self, x: th.Tensor, nbr: th.Tensor | None) -> th.Tensor:
        """``x_j`` for every edge: ``(B, 1, N, d)`` (dense, broadcast) or ``(B, N, E, d)`` (k-NN)."""
        if nbr is None:
            return x[:, None]
        b = th.arange(x.shape[0], device=x.device)[:, None, None]
        return x[b, nbr]

    def forward(
        self,
        h: th.Tensor,
        e: th.Tensor,
        graph: dict[str, th.Tensor | None],
        rank1: tuple[th.Tensor, th.Tensor, th.Tensor] | None = None,
        plain: bool = False,
    ) -> tuple[th.Tensor, th.Tensor | None]:
        """Apply the layer.

        :param h: ``(B, N, d)`` node embeddings
        :param e: ``(B, N, E, d)`` edge embeddings (``E = N`` dense, ``k + 1`` with k-NN)
        :param graph: ``nbr`` ``(B, N, E)`` neighbour indices or ``None`` (dense); ``node_mask``
            ``(B, N)``, ``edge_mask`` ``(B, N, E)`` (``None`` when nothing is padded); ``count``
            ``(B, N, 1)`` neighbours per node
        :param rank1: ``(f, w, b)`` when ``e = outer(f, w) + b`` (layer 0): ``f`` ``(B, N, E)`` with
            ``w`` ``(d,)``, or ``(B, N, E, F)`` with ``w`` ``(d, F)``; ``b`` ``(d,)``
        :param plain: the dense gated sum as plain operations, not :func:`gated_sum`'s hand-written
            backward (for ``torch.compile``, which fuses and differentiates them itself)
        :return: ``h^{l+1}`` ``(B, N, d)`` and ``e^{l+1}`` (``None`` if edges are not updated)
        """
        nbr, node_mask, edge_mask = graph["nbr"], graph["node_mask"], graph["edge_mask"]
        vh = self.V(h)
        if node_mask is not None and nbr is None:
            vh = vh * node_mask[..., None].to(vh.dtype)  # padded j contribute nothing
        vj = self._neighbours(vh, nbr)
        if edge_mask is not None and nbr is not None:
            vj = vj * edge_mask[..., None].to(vj.dtype)
        # training on CPU: the edge update (and the gated sum) in fused kernels, see fused_edge.py
        fused = self.update_edges and nbr is None and not plain and fused_edge_applies(self.norm_e, e)
        # the fused kernels take layer 0's shortcut in its rank-1 form only; with F edge features
        # they run the dense form on the materialized e^0 (the same values)
        fused_rank1 = rank1 if rank1 is not None and rank1[1].dim() == 1 else None
        e_fused = None
        if self.aggregation == "max":
            gate = th.sigmoid(e)
            msg = gate.mul_(vj) if not th.is_grad_enabled() else gate * vj
            if edge_mask is not None:
                msg = msg.masked_fill_(~edge_mask[..., None], float("-inf"))
            agg = msg.amax(dim=2)
            agg = th.where(graph["count"] > 0, agg, th.zeros_like(agg))
        else:
            if fused:
                e_fused, agg = fused_edge_update(self, h, e, edge_mask, fused_rank1, vj)
            elif nbr is None and plain:
                agg = (th.sigmoid(e) * vj).sum(dim=2)
            elif nbr is None:  # dense: one pass over e forward, one backward (padded j are zero in vj)
                agg = gated_sum(e, vj)
            else:
                gate = th.sigmoid(e)
                agg = (gate.mul_(vj) if not th.is_grad_enabled() else gate * vj).sum(dim=2)
            if self.aggregation == "mean":
                agg = agg / graph["count"].clamp_min(1.0)
        h_new = h + th.relu(self.norm_h(self.U(h) + agg, node_mask))
        if not self.update_edges:
            return h_new, None
        if fused:
            if e_fused is None:  # "max" aggregation: no gated sum to fuse
                e_fused = fused_edge_update(self, h, e, edge_mask, fused_rank1)[0]
            return h_new, e_fused
        if not th.is_grad_enabled():  # in place: no new edge tensors
            if rank1 is not None:
                dist, w, b = rank1
                pre = outer(dist, self.A.weight @ w).add_(self.A(b))
            else:
                pre = self.A(e)
            pre = pre.add_(self.B(h)[:, :, None]).add_(self._neighbours(self.C(h), nbr))
            return h_new, th.relu_(self.norm_e(pre, edge_mask)).add_(e)
        # With autograd, no in-place operation on a view of an edge tensor (``outer``'s and the
        # norm's outputs are views): autograd would record each as a CopySlices, whose backward
        # clones and copies the whole edge-sized gradient (about 80 of the encoder's ~180 passes
        # over edge-sized memory). The node parts are summed first (small), then added once.
        node_parts = self._neighbours(self.C(h), nbr) + self.B(h)[:, :, None]
        if rank1 is not None:
            dist, w, b = rank1
            pre = outer(dist, self.A.weight @ w) + (node_parts + self.A(b))
        else:
            pre = self.A(e) + node_parts
        return h_new, e + th.relu(self.norm_e(pre, edge_mask))


class GatedGCNEncoder(nn.Module):
    """``L`` gated graph-convolution layers over the areas of a mission.

    :param n_corners: corners per area ``K`` (node features are the ``2K`` corner coordinates)
    :param embed_dim: ``d``
    :param n_layers: ``L``
    :param norm: ``"batch"``, ``"batch_stats"``, ``"layer"`` or ``"none"``
    :param aggregation: ``"mean"``, ``"max"`` or ``"sum"``
    :param knn: ``None`` (every real area is a neighbour) or ``k``: self plus the ``k`` nearest areas
    :param edge_features: ``"center"`` (the center distance) or ``"corners"`` (it and the ``K × K``
        corner-to-corner distances), see :data:`EDGE_FEATURES` and the module docstring
    :param chunk_elems: in no-grad, batch-independent mode the batch is processed in chunks whose
        edge tensor holds about this many floats (cache-friendly; the result is the same)
    :param compile_layers: run the layers through ``torch.compile`` (inductor: fused C++ kernels on
        CPU, needs a C++ compiler; compiled at the first call of each mode and shape, tens of
        seconds). Off by default: the results equal the eager ones only to float rounding. If
        compiling fails the encoder warns once and stays eager.
    """

    def __init__(
        self,
        n_corners: int,
        embed_dim: int = 128,
        n_layers: int = 3,
        norm: str = "batch",
        aggregation: str = "mean",
        knn: int | None = None,
        chunk_elems: int = 1 << 18,
        compile_layers: bool = False,
        edge_features: str = "center",
    ):
        super().__init__()
        check_norm(norm)
        n_features = n_edge_features(edge_features, n_corners)
        if n_layers < 1:
            raise ValueError(f"n_layers must be >= 1, got {n_layers}")
        if knn is not None and knn < 1:
            raise ValueError(f"knn must be None or >= 1, got {knn}")
        self.embed_dim = embed_dim
        self.knn = knn
        self.chunk_elems = chunk_elems
        self.compile_layers = compile_layers
        self.edge_features = edge_features
        self._compiled_run: Callable[..., th.Tensor] | None = None
        self.node_embed = nn.Linear(2 * n_corners, embed_dim)
        self.edge_embed = nn.Linear(n_features, embed_dim)
        self.layers = nn.ModuleList(
            GatedGCNLayer(embed_dim, norm, aggregation, update_edges=i < n_layers - 1)
            for i in range(n_layers)
        )

    @property
    def batch_dependent(self) -> bool:
        """Whether a row's output depends on the other rows in the current mode (batch statistics)."""
        return any(m.batch_dependent for m in self.modules() if isinstance(m, MaskedNorm))

    def edge_weight(self) -> th.Tensor:
        """The edge embedding's weight as the layer-0 products use it: ``(d,)`` for one feature
        (its column 0, the rank-1 form), ``(d, F)`` otherwise."""
        w = self.edge_embed.weight
        return w[:, 0] if w.shape[1] == 1 else w

    def _edge_features(self, corners: th.Tensor, dist: th.Tensor, nbr: th.Tensor | None) -> th.Tensor:
        """The edge features ``f`` of the graph's edges: ``dist`` itself for ``"center"``, else
        ``(B, N, E, 1 + K²)``: ``dist`` then :func:`corner_distances` (gathered along ``nbr`` with k-NN)."""
        if self.edge_features == "center":
            return dist
        cd = corner_distances(corners)
        if nbr is not None:
            cd = th.gather(cd, 2, nbr[..., None].expand(-1, -1, -1, cd.shape[-1]))
        return th.cat([dist[..., None], cd], dim=-1)

    def _graph(self, centers: th.Tensor, area_mask: th.Tensor) -> tuple[dict, th.Tensor]:
        """Neighbourhoods and center distances: ``graph`` dict and ``dist`` ``(B, N, E)``."""
        n = centers.shape[1]
        dist = th.cdist(centers, centers)
        padded = not bool(area_mask.all())
        pair = area_mask[:, :, None] & area_mask[:, None, :]
        if self.knn is None:
            nbr = None
            edge_mask = pair if padded else None
            count = pair.sum(-1, keepdim=True).to(centers.dtype)
        else:
            e = min(self.knn + 1, n)
            big = dist.masked_fill(~pair, float("inf"))
            vals, nbr = th.topk(big, e, dim=-1, largest=False)
            edge_mask = th.isfinite(vals)
            count = edge_mask.sum(-1, keepdim=True).to(centers.dtype)
            dist = th.gather(dist, 2, nbr)
            if not padded and bool(edge_mask.all()):
                edge_mask = None
        graph = {
            "nbr": nbr,
            "node_mask": area_mask if padded else None,
            "edge_mask": edge_mask,
            "count": count,
        }
        return graph, dist

    def _run(
        self,
        corners: th.Tensor,
        dist: th.Tensor,
        graph: dict[str, th.Tensor | None],
        area_mask: th.Tensor,
        plain: bool = False,
    ) -> th.Tensor:
        """The layers on a built graph (what ``compile_layers`` compiles); ``dist`` is the edge features
        (:meth:`_edge_features`), other shapes as :meth:`forward`."""
        if not plain and not th.is_grad_enabled() and graph["nbr"] is None:
            params = [layer.inference_params() for layer in self.layers]
            if all(p is not None for p in params):  # the default inference: TorchScript, same results
                return scripted(dense_inference_layers)(
                    corners,
                    dist,
                    graph["count"] if self.layers[0].aggregation == "mean" else None,
                    graph["node_mask"],
                    area_mask,
                    [self.node_embed.weight, self.node_embed.bias, self.edge_weight(), self.edge_embed.bias],
                    [p[0] for p in params],
                    [p[1] for p in params],
                )
        h = self.node_embed(corners.flatten(2))
        w, b = self.edge_weight(), self.edge_embed.bias
        e = outer(dist, w).add_(b) if not th.is_grad_enabled() else outer(dist, w) + b  # see the layer
        rank1: tuple | None = (dist, w, b)
        for layer in self.layers:
            h, e = layer(h, e, graph, rank1, plain)
            rank1 = None
        return h * area_mask[..., None].to(h.dtype)

    def _encode(self, corners: th.Tensor, centers: th.Tensor, area_mask: th.Tensor) -> th.Tensor:
        graph, dist = self._graph(centers, area_mask)
        dist = self._edge_features(corners, dist, graph["nbr"])
        if self.compile_layers:
            if self._compiled_run is None:
                self._compiled_run = th.compile(self._run)
            try:
                return self._compiled_run(corners, dist, graph, area_mask, True)
            except Exception as err:  # no C++ compiler, an unsupported platform, ...: stay eager
                warnings.warn(
                    f"GatedGCNEncoder: torch.compile of the layers failed, running them eagerly "
                    f"({type(err).__name__}: {str(err)[:300]})",
                    stacklevel=3,
                )
                self.compile_layers = False
        return self._run(corners, dist, graph, area_mask)

    def __getstate__(self) -> dict:
        """Copies and pickles leave the compiled function out (each copy compiles its own)."""
        state = self.__dict__.copy()
        state["_compiled_run"] = None
        return state

    def forward(self, corners: th.Tensor, centers: th.Tensor, area_mask: th.Tensor) -> th.Tensor:
        """Encode a batch of missions.

        :param corners: ``(B, N, K, 2)``
        :param centers: ``(B, N, 2)``
        :param area_mask: ``(B, N)`` bool, real areas
        :return: ``h^L`` ``(B, N, d)``, zero for padded areas
        """
        bsz, n = centers.shape[:2]
        edges = n if self.knn is None else min(self.knn + 1, n)
        chunk = max(1, self.chunk_elems // max(1, n * edges * self.embed_dim))
        if th.is_grad_enabled() or bsz <= chunk or self.batch_dependent:  # cheapest test first
            return self._encode(corners, centers, area_mask)
        parts = [
            self._encode(corners[s : s + chunk], centers[s : s + chunk], area_mask[s : s + chunk])
            for s in range(0, bsz, chunk)
        ]
        return th.cat(parts, dim=0)
