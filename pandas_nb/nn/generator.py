r"""The Jacobian generator ``h``: per-face MLP on ``(u_j, z_j)`` giving a 3x3 deformation gradient.

.. math:: J_j = I + h(u_j, z_j) - h(u_j, 0)

where ``h`` is ``n_layers x (Linear(width), GroupNorm(groups), ReLU)`` then ``Linear(width, 9)``
with a zero-initialised weight (the authors' design). The subtraction of ``h(u_j, 0)`` makes
``J_j = I`` at ``z_j = 0`` **by construction**, whatever the weights (a zero-initialised last
layer alone only gives the identity until the first optimiser step). To make it exact in floating
point too (matrix products are not guaranteed to round a row identically in two calls of
different shapes), faces whose code is exactly zero get ``J_j = I`` exactly. The last layer has
no bias since a bias cancels in the difference.

Shapes: ``u (m, l)``; ``z`` one of ``(r,)`` (same code on every face), ``(m, r)`` (per face, e.g.
``mask[:, None] * z``), ``(B, r)`` or ``(B, m, r)`` with ``batched=True``. Output ``(m, 3, 3)`` or
``(B, m, 3, 3)``; row ``i`` of ``J_j`` is the gradient of output coordinate ``i`` on face ``j``.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = ["GroupNorm", "JacobianGenerator"]


class GroupNorm(nn.Module):
    """``nn.GroupNorm`` for (N, C) inputs, computed with ``layer_norm`` on (N, groups, C/groups).

    Same maths and parameters (``weight``, ``bias`` of shape (C,)) as ``nn.GroupNorm(groups, C)``;
    about 3x faster on CPU for the many-rows, few-channels inputs of a per-face MLP.
    """

    def __init__(self, groups: int, channels: int, eps: float = 1e-5):
        super().__init__()
        if channels % groups:
            raise ValueError(f"GroupNorm: channels ({channels}) must be divisible by groups ({groups})")
        self.groups, self.channels, self.eps = int(groups), int(channels), float(eps)
        self.weight = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))

    def forward(self, x):
        n = x.shape[0]
        y = F.layer_norm(x.reshape(n, self.groups, self.channels // self.groups), (self.channels // self.groups,),
                         eps=self.eps)
        return y.reshape(n, self.channels) * self.weight + self.bias


class JacobianGenerator(nn.Module):
    """See the module docstring. ``forward(u, z, batched=False) -> J`` evaluates every face;
    :meth:`jacobians_at` only the faces a per-face code touches (what a slider frame needs)."""

    def __init__(self, local_dim: int, code_dim: int, width: int = 128, n_layers: int = 4, groups: int = 4):
        super().__init__()
        if width % groups != 0:
            raise ValueError(f"JacobianGenerator: width ({width}) must be divisible by groups ({groups})")
        if n_layers < 1:
            raise ValueError(f"JacobianGenerator: n_layers must be >= 1, got {n_layers}")
        self.local_dim, self.code_dim = int(local_dim), int(code_dim)
        layers: list[nn.Module] = []
        c = self.local_dim + self.code_dim
        for _ in range(n_layers):
            layers += [nn.Linear(c, width), GroupNorm(groups, width), nn.ReLU()]
            c = width
        self.hidden = nn.Sequential(*layers)
        self.out = nn.Linear(width, 9, bias=False)
        nn.init.zeros_(self.out.weight)
        self._compiled = None

    def compile_for_training(self) -> None:
        """Evaluate :meth:`raw_shared` (the training steps' hot path) through ``torch.compile``
        whenever gradients are on; with gradients off (inference, validation) it stays eager.
        The values are those of the eager code up to float round-off."""
        self._compiled = torch.compile(self._raw_shared, dynamic=False)

    def raw(self, u: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``h(u, z)``: (..., m, 9) for ``u (m, l)`` and ``z (..., m, r)`` (no identity, no subtraction)."""
        x = torch.cat([u.expand(*z.shape[:-1], u.shape[-1]), z], dim=-1)
        lead = x.shape[:-1]
        return self.out(self.hidden(x.reshape(-1, x.shape[-1]))).reshape(*lead, 9)

    def raw_shared(self, u: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """``h(u, z)`` for one code per shape: ``z (..., r)`` -> (..., m, 9).

        Same value as :meth:`raw` with ``z`` repeated on every face (up to round-off), cheaper: the
        first layer ``W [u; z] + b`` is split into ``W_u u`` (computed once for all codes) plus
        ``W_z z + b`` (once per code).
        """
        if self._compiled is not None and torch.is_grad_enabled():
            return self._compiled(u, z)
        return self._raw_shared(u, z)

    def _raw_shared(self, u: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        first = self.hidden[0]
        l = self.local_dim
        a = F.linear(u, first.weight[:, :l])  # (m, w)
        c = F.linear(z, first.weight[:, l:], first.bias)  # (..., w)
        x = a + c.unsqueeze(-2)  # (..., m, w)
        lead = x.shape[:-1]
        return self.out(self.hidden[1:](x.reshape(-1, x.shape[-1]))).reshape(*lead, 9)

    def reference(self, u: torch.Tensor) -> torch.Tensor:
        """``h(u, 0)``: (m, 9) the output at the zero code, which every Jacobian subtracts (cache it
        when the same ``u`` is decoded many times, see :meth:`jacobians_at`)."""
        return self.raw(u, u.new_zeros(u.shape[0], self.code_dim))

    def _identity_plus(self, A: torch.Tensor, zero: torch.Tensor) -> torch.Tensor:
        """``I + A`` as (..., 3, 3) from ``A (..., 9)``, exactly ``I`` where ``zero`` (the code is 0)."""
        A = torch.where(zero, torch.zeros_like(A), A)
        eye = torch.eye(3, dtype=A.dtype, device=A.device).reshape(9)
        return (eye + A).reshape(*A.shape[:-1], 3, 3)

    def jacobians_at(self, u: torch.Tensor, Z: torch.Tensor, active: torch.Tensor | None = None,
                     h0: torch.Tensor | None = None) -> torch.Tensor:
        """Jacobians for per-face codes, running ``h`` only on the ``active`` faces.

        Args:
            u: (m, l) local features.
            Z: (..., m, r) per-face codes (any leading batch shape).
            active: (a,) long indices of the faces to evaluate; every other face gets exactly ``I``
                (so its code must be zero). Default: the faces whose code is non-zero somewhere
                in ``Z`` (a mask's region).
            h0: (m, 9) :meth:`reference` of ``u``, when cached by the caller.

        Returns:
            (..., m, 3, 3) ``I + h(u_j, z_j) - h(u_j, 0)``, exactly ``I`` where ``z_j = 0``.
        """
        m = u.shape[0]
        if Z.ndim < 2 or Z.shape[-2] != m or Z.shape[-1] != self.code_dim:
            raise ValueError(f"JacobianGenerator: per-face codes must be (..., {m}, {self.code_dim}), got {tuple(Z.shape)}")
        if active is None:
            active = torch.nonzero((Z != 0).any(dim=-1).reshape(-1, m).any(dim=0)).reshape(-1)
        h0 = self.reference(u) if h0 is None else h0
        if active.numel() == m:
            A = self.raw(u, Z) - h0
            return self._identity_plus(A, (Z == 0).all(dim=-1, keepdim=True))
        J = torch.eye(3, dtype=u.dtype, device=u.device).expand(*Z.shape[:-1], 3, 3).clone()
        if active.numel():
            Za = Z[..., active, :]
            A = self.raw(u[active], Za) - h0[active]
            J[..., active, :, :] = self._identity_plus(A, (Za == 0).all(dim=-1, keepdim=True))
        return J

    def forward(self, u: torch.Tensor, z: torch.Tensor, batched: bool = False) -> torch.Tensor:
        if u.ndim != 2 or u.shape[1] != self.local_dim:
            raise ValueError(f"JacobianGenerator: u must be (m, {self.local_dim}), got {tuple(u.shape)}")
        m = u.shape[0]
        z = z.to(u.dtype)
        if z.shape[-1] != self.code_dim:
            raise ValueError(f"JacobianGenerator: code must end with dimension {self.code_dim}, got {tuple(z.shape)}")
        want = 3 if batched else 2
        if z.ndim == want and z.shape[-2] == m:  # a code per face
            return self.jacobians_at(u, z, torch.arange(m, device=u.device))
        if z.ndim != want - 1:
            shapes = "(B, r) or (B, m, r)" if batched else "(r,) or (m, r)"
            raise ValueError(f"JacobianGenerator: code must be {shapes} with m={m}, r={self.code_dim}; got {tuple(z.shape)}")
        # the same code on every face
        A = self.raw_shared(u, z) - self.raw_shared(u, z.new_zeros(self.code_dim))
        return self._identity_plus(A, (z == 0).all(dim=-1)[..., None, None])
