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
``evals (k,)``, ``evecs (n, k)``, ``grad_x``/``grad_y`` (:class:`SparseOperator` ``(n, n)``) and ``faces (m, 3)``,
as torch tensors (see :func:`diffusion_tensors` to build it from
:func:`pandas_nb.operators.diffusion_operators`). Spectral diffusion only depends on the span of
each eigenspace (equal eigenvalues get equal coefficients), so the network is invariant to the
sign and to rotations of eigenvectors inside repeated eigenvalues.

Denormal guard: ``exp(-lambda t)`` underflows to float32 denormals for large ``lambda t``, and
arithmetic on denormals is slow on CPUs; coefficients below :data:`DENORMAL_FLOOR` are set to zero
(locally, no global flush-to-zero switch). The often quoted "100x slower" is for matmuls full of
denormals; here only a few percent of the coefficients underflow, and the guard makes the hand's
encoder about 1.25x faster forward and backward (``python benchmarks/bench_train_step.py
--denormals``; ``docs/measured.md``).
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
import torch
import torch.nn as nn

__all__ = [
    "DENORMAL_FLOOR",
    "DiffusionTensors",
    "diffusion_tensors",
    "SparseOperator",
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
    grad_x, grad_y: :class:`SparseOperator` (n, n), tangent-gradient components in the vertex frames.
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


def _csr_tensor(crow, col, values, shape, device) -> torch.Tensor:
    """A torch CSR tensor. torch warns once per process that CSR support is "in beta"; the products
    used here (CSR times dense, forward only) are covered by this package's tests, so that one
    warning is not shown (it would also print on every notebook's stderr)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta", category=UserWarning)
        return torch.sparse_csr_tensor(crow, col, values, shape, device=device, check_invariants=False)


class _SparseProduct(torch.autograd.Function):
    """``A @ x`` for a fixed sparse ``A``: the backward is ``A^T @ g`` with the stored transpose."""

    @staticmethod
    def forward(ctx, x, op):
        ctx.op = op
        return op.matrix @ x

    @staticmethod
    def backward(ctx, g):
        return ctx.op.transposed @ g, None


class SparseOperator:
    """A fixed sparse ``(r, c)`` matrix applied to dense ``(c, C)`` features with autograd: ``op @ x``.

    Stored twice in CSR, as ``matrix`` and its ``transposed``, so that the forward product and the
    backward one (``A^T g``) are both row-major sparse products: on CPU about 3x faster forward,
    and 5x faster forward and backward together, than a COO tensor with ``torch.sparse.mm``
    (``benchmarks/bench_train_step.py``). ``shape``, ``dtype``, ``device`` and :meth:`to_dense`
    describe it like a tensor; the matrix itself has no gradient.
    """

    def __init__(self, matrix: torch.Tensor, transposed: torch.Tensor):
        if matrix.layout != torch.sparse_csr or transposed.layout != torch.sparse_csr:
            raise ValueError("SparseOperator: both matrices must be sparse CSR tensors")
        if tuple(transposed.shape) != tuple(matrix.shape)[::-1]:
            raise ValueError(f"SparseOperator: the transpose must be {tuple(matrix.shape)[::-1]}, "
                             f"got {tuple(transposed.shape)}")
        self.matrix, self.transposed = matrix, transposed

    @classmethod
    def from_scipy(cls, A, dtype=torch.float32, device=None) -> "SparseOperator":
        """The operator of a scipy sparse matrix (values cast to ``dtype``)."""
        def csr(M):
            M = M.tocsr()
            M.sort_indices()
            return _csr_tensor(torch.from_numpy(M.indptr.astype(np.int64)), torch.from_numpy(M.indices.astype(np.int64)),
                               torch.from_numpy(np.asarray(M.data, dtype=np.float64)).to(dtype), M.shape, device)
        return cls(csr(A), csr(A.T))

    @staticmethod
    def block_diagonal(ops: list["SparseOperator"]) -> "SparseOperator":
        """One operator acting on B stacked inputs: ``diag(A_1, ..., A_B)`` of equal-shape blocks."""
        def stack(mats):
            r, c = mats[0].shape
            crow = [mats[0].crow_indices()]
            cols, vals, nnz = [], [], 0
            for i, M in enumerate(mats):
                if i:
                    crow.append(M.crow_indices()[1:] + nnz)
                cols.append(M.col_indices() + i * c)
                vals.append(M.values())
                nnz += int(M.values().numel())
            return _csr_tensor(torch.cat(crow), torch.cat(cols), torch.cat(vals), (len(mats) * r, len(mats) * c),
                               mats[0].device)
        return SparseOperator(stack([o.matrix for o in ops]), stack([o.transposed for o in ops]))

    @property
    def shape(self) -> torch.Size:
        return self.matrix.shape

    @property
    def dtype(self) -> torch.dtype:
        return self.matrix.dtype

    @property
    def device(self) -> torch.device:
        return self.matrix.device

    def to_dense(self) -> torch.Tensor:
        """The dense ``(r, c)`` matrix."""
        return self.matrix.to_dense()

    def __matmul__(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 2 or x.shape[0] != self.shape[1]:
            raise ValueError(f"SparseOperator: expected a ({self.shape[1]}, C) input, got {tuple(x.shape)}")
        return _SparseProduct.apply(x, self)


def sparse_to_torch(A, dtype=torch.float32, device=None) -> SparseOperator:
    """A scipy sparse matrix as a :class:`SparseOperator` of the same shape (``op @ x`` with autograd)."""
    return SparseOperator.from_scipy(A, dtype, device)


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

    return DiffusionTensors(
        mass=torch.stack([it.mass for it in items]),
        evals=torch.stack([it.evals for it in items]),
        evecs=torch.stack([it.evecs for it in items]),
        grad_x=SparseOperator.block_diagonal([it.grad_x for it in items]),
        grad_y=SparseOperator.block_diagonal([it.grad_y for it in items]),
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
        # [b_re, b_im] = gx [A_re^T, A_im^T] + gy [-A_im^T, A_re^T]: two products instead of four
        Wr, Wi = self.A_re.weight, self.A_im.weight
        C = Wr.shape[0]
        b = gx @ torch.cat([Wr, Wi]).T + gy @ torch.cat([-Wi, Wr]).T
        return torch.tanh(gx * b[..., :C] + gy * b[..., C:])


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
        gx = (ops.grad_x @ flat).reshape(d.shape)
        gy = (ops.grad_y @ flat).reshape(d.shape)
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
