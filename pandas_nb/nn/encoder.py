"""The two feature networks of PaNDaS.

* the local feature network ``g`` is a :class:`~pandas_nb.nn.diffusion_net.DiffusionNet` with
  outputs at faces, run on the source S: ``u (m, l)``;
* the global encoder ``f`` (:class:`GlobalEncoder`) runs a second DiffusionNet on the target T,
  aggregates its per-face features ``b (m, C)`` with the spectral aggregator (or a pooling
  alternative, :mod:`pandas_nb.spectral`, built by the model from its configuration) and maps the
  result linearly to ``z(T)`` in ``R^r``.
"""

from __future__ import annotations

import torch
import torch.nn as nn

from .diffusion_net import DiffusionNet, DiffusionTensors

__all__ = ["LocalFeatureNet", "GlobalEncoder"]


class LocalFeatureNet(DiffusionNet):
    """``g``: ``forward(x (n, c_in), ops) -> u (m, local_dim)`` (DiffusionNet, outputs at faces)."""

    def __init__(self, c_in: int, local_dim: int, width: int = 128, n_blocks: int = 4, dropout: float = 0.0):
        super().__init__(c_in, local_dim, width, n_blocks, outputs_at="faces", dropout=dropout)


class GlobalEncoder(nn.Module):
    """``f``: per-face DiffusionNet features, an aggregator, then ``Linear(aggregate.out_dim, code_dim)``.

    ``forward(x (n, c_in), ops, face_areas (m,), face_evecs (m, s'), evals (s',)) -> (code_dim,)``
    (a batch: a leading B on every argument). ``aggregate`` is one of the modules of
    :mod:`pandas_nb.spectral` (:func:`~pandas_nb.spectral.make_aggregator`) for ``channels``
    features; the spectral one needs ``s'`` at least its ``n_coeffs``.
    """

    def __init__(self, c_in: int, channels: int, code_dim: int, aggregate: nn.Module, width: int = 128,
                 n_blocks: int = 4, dropout: float = 0.0):
        super().__init__()
        self.features = DiffusionNet(c_in, channels, width, n_blocks, outputs_at="faces", dropout=dropout)
        self.aggregate = aggregate
        self.linear = nn.Linear(self.aggregate.out_dim, code_dim)

    def forward(self, x: torch.Tensor, ops: DiffusionTensors, face_areas: torch.Tensor,
                face_evecs: torch.Tensor, evals: torch.Tensor) -> torch.Tensor:
        b = self.features(x, ops)
        return self.linear(self.aggregate(b, face_areas, face_evecs, evals))
