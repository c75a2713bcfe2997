r"""DiffusionNet (Sharp, Attaiki, Crane, Ovsjanikov 2022), written for this package.

A DiffusionNet block maps per-vertex features ``x (n, C)`` to ``x + MLP([x, d, g])`` where

* ``d = exp(-t_c \Lambda)`` applied in the spectral basis: :math:`d = \Phi\, e^{-\lambda t}
  \odot (\Phi^\top M x)` with one learned, non-negative diffusion time ``t_c`` per channel
  (:class:`LearnedTimeDiffusion`);
* ``g = tanh(Re(conj(grad d) * (A grad d)))`` are the spatial gradient features: the tangent
  gradient of each diffused channel, as a complex number in the vertex frame, dotted with a learned
  complex-linear mix of the gradients (:class:`SpatialGradientFeatures`). They are invariant to the
  choice of tangent frame up to the learned rotation.

Everything the network needs from a mesh is a :class:`DiffusionTensors`: ``mass (n,)``,
``evals (k,)``, ``evecs (n, k)``, ``grad_x``/``grad_y`` (sparse ``(n, n)``) and ``faces (m, 3)``,
as torch tensors (see :func:`diffusion_tensors` to build it from
:func:`pandas_nb.operators.diffusion_operators`). Spectral diffusion only depends on the span of
each eigenspace (equal eigenvalues get equal coefficients), so the network is invariant to the
sign and to rotations of eigenvectors inside repeated eigenvalues.

Denormal guard: ``exp(-lambda t)`` underflows to float32 denormals for large ``lambda t``, which
makes CPU matmuls about 100x slower; coefficients below :data:`DENORMAL_FLOOR` are set to zero
(locally, no global flush-to-zero switch).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
import torch.nn as nn

__all__ = [
    "DENORMAL_FLOOR",
    "DiffusionTensors",
    "diffusion_tensors",
    "sparse_to_torch",
    "stack_diffusion_tensors",
    "LearnedTimeDiffusion",
    "SpatialGradientFeatures",
    "DiffusionNetBlock",
    "DiffusionNet",
]

#: diffusion coefficients ``exp(-lambda t)`` below this are replaced by exact zeros
DENORMAL_FLOOR = 1e-30


class DiffusionTensors(NamedTuple):
    """Torch view of one mesh's DiffusionNet operators (all on one device, one float dtype).

    mass: (n,) lumped vertex areas. evals: (k,) ascending. evecs: (n, k) M-orthonormal.
    grad_x, grad_y: sparse COO (n, n), tangent-gradient components in the vertex frames.
    faces: (m, 3) int64.

    A *batch* of B meshes with one connectivity (:func:`stack_diffusion_tensors`) has mass (B, n),
    evals (B, k), evecs (B, n, k), block-diagonal grad_x/grad_y (B n, B n) and the shared faces.
    """

    mass: torch.Tensor
    evals: torch.Tensor
    evecs: torch.Tensor
    grad_x: torch.Tensor
    grad_y: torch.Tensor
    faces: torch.Tensor


def sparse_to_torch(A, dtype=torch.float32, device=None) -> torch.Tensor:
    """A scipy sparse matrix as a coalesced torch sparse COO tensor of the same shape."""
    A = A.tocoo()
    idx = torch.from_numpy(np.vstack([A.row, A.col]).astype(np.int64))
    val = torch.from_numpy(np.asarray(A.data, dtype=np.float64)).to(dtype)
    return torch.sparse_coo_tensor(idx, val, A.shape, device=device, check_invariants=False).coalesce()


def stack_diffusion_tensors(items: list[DiffusionTensors]) -> DiffusionTensors:
    """One batched :class:`DiffusionTensors` from B single-mesh ones of equal ``n``, ``k`` and faces."""
    if not items:
        raise ValueError("stack_diffusion_tensors: need at least one mesh")
    first = items[0]
    n, k = first.evecs.shape
    for it in items[1:]:
        if it.evecs.shape != (n, k) or it.faces.shape != first.faces.shape or not (
                it.faces is first.faces or torch.equal(it.faces, first.faces)):
            raise ValueError("stack_diffusion_tensors: meshes must share vertex count, eigenpair count and faces")

    def block(mats):
        idx = torch.cat([A.indices() + i * n for i, A in enumerate(mats)], dim=1)
        val = torch.cat([A.values() for A in mats])
        B = len(mats)
        # blocks of coalesced matrices, in order, are coalesced: no re-sort needed
        return torch.sparse_coo_tensor(idx, val, (B * n, B * n), check_invariants=False, is_coalesced=True)

    return DiffusionTensors(
        mass=torch.stack([it.mass for it in items]),
        evals=torch.stack([it.evals for it in items]),
        evecs=torch.stack([it.evecs for it in items]),
        grad_x=block([it.grad_x for it in items]),
        grad_y=block([it.grad_y for it in items]),
        faces=first.faces,
    )


def diffusion_tensors(ops, F, k: int | None = None, dtype=torch.float32, device=None) -> DiffusionTensors:
    """Build :class:`DiffusionTensors` from a :class:`pandas_nb.operators.DiffusionOperators`.

    Args:
        ops: object with ``mass (n,)``, ``evals (K,)``, ``evecs (n, K)``, ``grad_x``, ``grad_y``
            (scipy sparse ``(n, n)``), float64.
        F: (m, 3) integer faces.
        k: keep the first ``k <= K`` eigenpairs (default: all).
    """
    K = len(ops.evals)
    k = K if k is None else int(k)
    if not 1 <= k <= K:
        raise ValueError(f"diffusion_tensors: k must be in [1, {K}] (eigenpairs available), got {k}")
    t = lambda a: torch.tensor(np.asarray(a), dtype=dtype, device=device)  # noqa: E731
    return DiffusionTensors(
        mass=t(ops.mass),
        evals=t(ops.evals[:k]),
        evecs=t(ops.evecs[:, :k]),
        grad_x=sparse_to_torch(ops.grad_x, dtype, device),
        grad_y=sparse_to_torch(ops.grad_y, dtype, device),
        faces=torch.tensor(np.asarray(F, dtype=np.int64), device=device),
    )


class LearnedTimeDiffusion(nn.Module):
    r"""Heat diffusion for a learned time per channel, in the spectral basis.

    ``forward(x (n, C), mass (n,), evals (k,), evecs (n, k)) -> (n, C)``, or batched with a
    leading B on every argument:

    .. math:: \mathrm{out} = \Phi \,\big(c \odot \Phi^\top (M x)\big), \quad
              c_{kc} = e^{-\lambda_k t_c}, \quad t_c = \max(\theta_c, 10^{-8})

    with ``c`` set to 0 where it is below ``floor`` (denormal guard). Times start at 0, where the
    layer is the projection on the first ``k`` eigenvectors (a low-pass filter of the input); the
    clamp passes gradients straight through so that they can grow.
    """

    def __init__(self, channels: int, floor: float = DENORMAL_FLOOR):
        super().__init__()
        self.channels = int(channels)
        self.floor = float(floor)
        self.diffusion_time = nn.Parameter(torch.zeros(self.channels))

    def coefficients(self, evals: torch.Tensor) -> torch.Tensor:
        """(..., k, C) spectral multipliers ``exp(-lambda_k t_c)`` (evals (..., k)), denormal guard applied."""
        theta = self.diffusion_time
        # clamped value, identity gradient: a clamp alone has zero gradient below 1e-8, so times
        # initialised at 0 would never move
        t = theta + (theta.clamp(min=1e-8) - theta).detach()
        c = torch.exp(-evals[..., :, None] * t)
        return torch.where(c < self.floor, torch.zeros_like(c), c)

    def forward(self, x, mass, evals, evecs):
        if x.ndim not in (2, 3) or x.shape[-1] != self.channels:
            raise ValueError(f"LearnedTimeDiffusion: expected x of shape ([B,] n, {self.channels}), got {tuple(x.shape)}")
        spec = evecs.transpose(-1, -2) @ (mass[..., None] * x)  # (..., k, C)
        return evecs @ (self.coefficients(evals) * spec)


class SpatialGradientFeatures(nn.Module):
    r"""``tanh(Re(conj(w) * (A w)))`` per channel, where ``w = gx + i gy`` is the tangent gradient.

    ``A = A_re + i A_im`` is a learned complex ``C x C`` matrix (no bias), so the feature is a
    learned inner product between gradients of different channels, invariant to rotating all
    tangent frames. ``forward(gx (n, C), gy (n, C)) -> (n, C)``.
    """

    def __init__(self, channels: int):
        super().__init__()
        self.A_re = nn.Linear(channels, channels, bias=False)
        self.A_im = nn.Linear(channels, channels, bias=False)

    def forward(self, gx, gy):
        b_re = self.A_re(gx) - self.A_im(gy)
        b_im = self.A_re(gy) + self.A_im(gx)
        return torch.tanh(gx * b_re + gy * b_im)


class DiffusionNetBlock(nn.Module):
    """One block: diffusion, spatial gradient features, per-vertex MLP on ``[x, d, g]``, residual.

    ``forward(x (n, C) or (B, n, C), ops: DiffusionTensors) -> same shape``. The MLP is
    ``Linear(3C, C) -> ReLU -> Linear(C, C) -> ReLU -> Linear(C, C)`` (dropout before the
    hidden layers when ``dropout > 0``).
    """

    def __init__(self, width: int, dropout: float = 0.0):
        super().__init__()
        self.diffusion = LearnedTimeDiffusion(width)
        self.gradient_features = SpatialGradientFeatures(width)
        layers: list[nn.Module] = [nn.Linear(3 * width, width), nn.ReLU()]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        layers += [nn.Linear(width, width), nn.ReLU()]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        layers.append(nn.Linear(width, width))
        self.mlp = nn.Sequential(*layers)

    def parts(self, x, ops: DiffusionTensors) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """What the block's MLP sees besides ``x``: ``(d, gx, gy, g)``, each shaped like ``x``.

        ``d`` is the diffused input (:class:`LearnedTimeDiffusion`), ``gx``/``gy`` the components
        of its tangent gradient in the vertex frames, ``g`` the spatial gradient features
        (:class:`SpatialGradientFeatures`).
        """
        d = self.diffusion(x, ops.mass, ops.evals, ops.evecs)
        flat = d.reshape(-1, d.shape[-1])  # a batch is stacked along the vertex axis (block-diagonal grads)
        gx = torch.sparse.mm(ops.grad_x, flat).reshape(d.shape)
        gy = torch.sparse.mm(ops.grad_y, flat).reshape(d.shape)
        return d, gx, gy, self.gradient_features(gx, gy)

    def forward(self, x, ops: DiffusionTensors):
        d, _, _, g = self.parts(x, ops)
        return x + self.mlp(torch.cat([x, d, g], dim=-1))


class DiffusionNet(nn.Module):
    """DiffusionNet: ``Linear(c_in, width)``, ``n_blocks`` :class:`DiffusionNetBlock`, ``Linear(width, c_out)``.

    ``forward(x (n, c_in), ops: DiffusionTensors) -> (n, c_out)`` at vertices, or ``(m, c_out)``
    at faces (the mean of the three vertex outputs) when ``outputs_at="faces"``; with a batched
    ``ops`` (:func:`stack_diffusion_tensors`) ``x`` is (B, n, c_in) and the output gets a leading B.
    """

    def __init__(self, c_in: int, c_out: int, width: int = 128, n_blocks: int = 4,
                 outputs_at: str = "faces", dropout: float = 0.0):
        super().__init__()
        if outputs_at not in ("vertices", "faces"):
            raise ValueError(f"DiffusionNet: outputs_at must be 'vertices' or 'faces', got {outputs_at!r}")
        if min(c_in, c_out, width, n_blocks) < 1:
            raise ValueError("DiffusionNet: c_in, c_out, width and n_blocks must be positive")
        self.c_in, self.c_out, self.outputs_at = int(c_in), int(c_out), outputs_at
        self.first = nn.Linear(c_in, width)
        self.blocks = nn.ModuleList(DiffusionNetBlock(width, dropout) for _ in range(n_blocks))
        self.last = nn.Linear(width, c_out)

    def forward(self, x, ops: DiffusionTensors):
        want = (*ops.mass.shape, self.c_in)
        if tuple(x.shape) != want:
            raise ValueError(f"DiffusionNet: expected input of shape {want}, got {tuple(x.shape)}")
        h = self.first(x)
        for block in self.blocks:
            h = block(h, ops)
        h = self.last(h)
        if self.outputs_at == "faces":
            f = ops.faces
            h = (h[..., f[:, 0], :] + h[..., f[:, 1], :] + h[..., f[:, 2], :]) / 3.0
        return h
