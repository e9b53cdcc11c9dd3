"""Normalization layers that ignore padding: masked BatchNorm and LayerNorm.

``NORMS`` (the encoder's ``norm=`` option):

* ``"batch"`` (the policy's default, chosen by the measurement in ``docs/benchmarks.md``):
  BatchNorm whose statistics are computed over the *real* entries only (real nodes, real edges);
  running statistics are tracked in training and used in eval mode (PyTorch's usual BatchNorm
  behaviour, the paper's choice), so inference does not depend on the batch;
* ``"batch_stats"``: the same BatchNorm but always normalizing with the current batch's statistics,
  in eval mode too (Joshi et al.'s "batch-statistics" BatchNorm; the output of one mission then
  depends on the other missions of its batch);
* ``"layer"``: LayerNorm over the feature dimension of each node or edge;
* ``"none"``: identity.

All of them satisfy: a padded entry never changes a real entry's output.
"""

from __future__ import annotations

import torch as th
import torch.nn.functional as F
from torch import nn

NORMS: tuple[str, ...] = ("batch", "batch_stats", "layer", "none")


def check_norm(norm: str) -> str:
    """Return ``norm`` or raise ``ValueError`` naming the valid ones."""
    if norm not in NORMS:
        raise ValueError(f"unknown norm {norm!r}; choose one of {list(NORMS)}")
    return norm


class MaskedBatchNorm(nn.Module):
    """BatchNorm over the last dimension whose statistics use only the entries where ``mask`` is true.

    :param dim: feature dimension ``d``
    :param track_running_stats: keep running mean/variance and use them in eval mode
    :param momentum: running-statistics momentum (PyTorch convention)
    :param eps: variance epsilon
    """

    def __init__(self, dim: int, track_running_stats: bool = True, momentum: float = 0.1, eps: float = 1e-5):
        super().__init__()
        self.eps = eps
        self.momentum = momentum
        self.track_running_stats = track_running_stats
        self.weight = nn.Parameter(th.ones(dim))
        self.bias = nn.Parameter(th.zeros(dim))
        if track_running_stats:
            self.register_buffer("running_mean", th.zeros(dim))
            self.register_buffer("running_var", th.ones(dim))

    def forward(self, x: th.Tensor, mask: th.Tensor | None) -> th.Tensor:
        """Normalize.

        :param x: ``(..., d)``
        :param mask: ``(...)`` bool, the real entries (``None``: all real)
        :return: ``(..., d)``
        """
        d = x.shape[-1]
        use_running = self.track_running_stats and not self.training
        if use_running or (mask is None and x.numel() > d):  # PyTorch's fused kernel, same statistics
            running = (self.running_mean, self.running_var) if self.track_running_stats else (None, None)
            out = F.batch_norm(
                x.reshape(-1, d), *running, self.weight, self.bias, not use_running, self.momentum, self.eps
            )
            return out.view(x.shape)
        flat = x.reshape(-1, d)
        m = mask.reshape(-1, 1).to(x.dtype)
        count_t = m.sum().clamp_min(1.0)
        mean = (flat * m).sum(0) / count_t
        var = (((flat - mean) ** 2) * m).sum(0) / count_t
        if self.training and self.track_running_stats:
            count = float(count_t.item())
            with th.no_grad():
                self.running_mean.lerp_(mean.detach(), self.momentum)
                self.running_var.lerp_(var.detach() * (count / max(count - 1.0, 1.0)), self.momentum)
        return (x - mean) * (self.weight * th.rsqrt(var + self.eps)) + self.bias


class MaskedNorm(nn.Module):
    """One of :data:`NORMS` behind a ``forward(x, mask)`` interface.

    :param norm: ``"batch"``, ``"batch_stats"``, ``"layer"`` or ``"none"``
    :param dim: feature dimension
    """

    def __init__(self, norm: str, dim: int):
        super().__init__()
        self.norm = check_norm(norm)
        if norm == "batch":
            self.layer: nn.Module = MaskedBatchNorm(dim, track_running_stats=True)
        elif norm == "batch_stats":
            self.layer = MaskedBatchNorm(dim, track_running_stats=False)
        elif norm == "layer":
            self.layer = nn.LayerNorm(dim)
        else:
            self.layer = nn.Identity()

    @property
    def batch_dependent(self) -> bool:
        """Whether the output of one row depends on the other rows in the current mode."""
        layer = self.layer
        return isinstance(layer, MaskedBatchNorm) and (self.training or not layer.track_running_stats)

    def forward(self, x: th.Tensor, mask: th.Tensor | None) -> th.Tensor:
        """:param x: ``(..., d)``; :param mask: ``(...)`` bool real entries or ``None``."""
        if isinstance(self.layer, MaskedBatchNorm):
            return self.layer(x, mask)
        return self.layer(x)
