r"""An NJF-style baseline (Neural Jacobian Fields, Aigerman et al. 2022): ``J = h(features, z_T)``.

What PaNDaS is compared with when the network, not the geometry, does the interpolation:

* per-face features of the source, ``f_j = (c_j, n_j)`` (m, 6): the face centroid (centred at the
  surface centroid, divided by ``config.arch.coord_scale``) and the unit face normal;
* a global code of the target, PointNet-style: the same six numbers on every face of T go through
  a shared MLP ``point_layers x (Linear(point_width), ReLU)``, a max over the faces and a linear
  layer, ``z_T`` in ``R^r``. Any connectivity works (a scan's faces are its points);
* ``J_j = I + h(f_j, z_T)``: an MLP ``gen_layers x (Linear(gen_width), GroupNorm, ReLU)`` then
  ``Linear(gen_width, 9)`` whose weight and bias start at zero (so training starts from the
  identity, as PaNDaS does); then the same Poisson solve and the same loss as PaNDaS.

What it does *not* have are PaNDaS's contributions: the code is the target's own code, not the
difference ``z(T) - z(S)``, and there is no exact identity at zero (``h(f, z_S)`` is whatever the
network learned for the source). Giving the baseline either would make the locality comparison true
by construction.

**Interface.** The model is a :class:`pandas_nb.nn.base.JacobianModel`, like
:class:`pandas_nb.nn.model.PaNDaS`, so it trains with :func:`pandas_nb.train.train` and
interpolates through the same code path. Its capabilities: a global code (``has_global_code``);
no raw targets, no alignment and no identity at the zero code (the Interpolator takes the generic
decode path). One convention makes the Interpolator's codes mean what they should for a model
whose code is not a difference: codes at the interface are **offsets from the source's code**,
:meth:`NJF.code` returns ``z_T - z_S`` and :meth:`NJF.code_jacobians` feeds ``z_S + z`` to ``h``.
Then the Interpolator's ``t z`` is the latent interpolation ``(1 - t) z_S + t z_T``, its masked
code ``M_j z`` is the per-face blend ``M_j z_T + (1 - M_j) z_S``, and pose-to-pose codes
``(1 - t) z_A + t z_B`` (offsets) are ``(1 - t) z_A + t z_B`` (absolute). The network only ever
sees absolute codes: ``J = I + h(f, z_S + z)``, never an identity by construction.

Contexts are the plain :class:`~pandas_nb.nn.context.SourceContext` (no eigenbasis is computed),
cached in memory by content.

>>> import torch
>>> from pandas_nb.config import NJFConfig
>>> from pandas_nb.operators import icosphere
>>> model = NJF(NJFConfig.preset("tiny")).eval()
>>> V, F = icosphere(1)
>>> ctx = model.prepare(V, F)
>>> X, J = model.decode(ctx, torch.zeros(model.config.arch.code_dim))
>>> bool(torch.equal(J, torch.eye(3).expand(len(F), 3, 3)))   # untrained: the last layer is zero
True
"""

from __future__ import annotations

import torch
import torch.nn as nn

from ..config import NJFConfig
from ..mesh import as_mesh_arrays, bounding_box_diagonal, face_areas, face_edges, face_normals
from .base import JacobianModel
from .context import EncodingContext, SourceContext
from .generator import GroupNorm

__all__ = ["PointNetEncoder", "NJFGenerator", "NJF"]

#: per-face input size: centroid (3) and normal (3)
N_FEATURES = 6


class PointNetEncoder(nn.Module):
    """``forward(points (..., m, c_in)) -> (..., code_dim)``: shared MLP, max over the m points, linear."""

    def __init__(self, c_in: int, width: int, n_layers: int, code_dim: int):
        super().__init__()
        layers: list[nn.Module] = []
        c = int(c_in)
        for _ in range(int(n_layers)):
            layers += [nn.Linear(c, width), nn.ReLU()]
            c = width
        self.shared = nn.Sequential(*layers)
        self.linear = nn.Linear(c, code_dim)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return self.linear(self.shared(points).max(dim=-2).values)


class NJFGenerator(nn.Module):
    """``forward(f (m, c), z (..., r) or (..., m, r)) -> J (..., m, 3, 3)``: ``I + MLP([f_j, z_j])``."""

    def __init__(self, c_in: int, code_dim: int, width: int, n_layers: int, groups: int):
        super().__init__()
        layers: list[nn.Module] = []
        c = int(c_in) + int(code_dim)
        for _ in range(int(n_layers)):
            layers += [nn.Linear(c, width), GroupNorm(groups, width), nn.ReLU()]
            c = width
        self.hidden = nn.Sequential(*layers)
        self.out = nn.Linear(width, 9)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)
        self.code_dim = int(code_dim)

    def forward(self, f: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        m = f.shape[0]
        if z.shape[-1] != self.code_dim:
            raise ValueError(f"NJFGenerator: codes must end with dimension {self.code_dim}, got {tuple(z.shape)}")
        if z.dim() < 2 or z.shape[-2] != m:  # one code per shape
            z = z.unsqueeze(-2).expand(*z.shape[:-1], m, z.shape[-1])
        x = torch.cat([f.expand(*z.shape[:-1], f.shape[-1]), z], dim=-1)
        lead = x.shape[:-1]
        A = self.out(self.hidden(x.reshape(-1, x.shape[-1]))).reshape(*lead, 3, 3)
        return torch.eye(3, dtype=A.dtype, device=A.device) + A


class NJF(JacobianModel):
    """The NJF-style model (see the module docstring). ``NJF(config: NJFConfig)``."""

    def __init__(self, config: NJFConfig | None = None, max_cached_contexts: int = 4096):
        super().__init__(NJFConfig() if config is None else config, max_cached_contexts)
        a = self.config.arch
        self.f = PointNetEncoder(N_FEATURES, a.point_width, a.point_layers, a.code_dim)
        self.h = NJFGenerator(N_FEATURES, a.code_dim, a.gen_width, a.gen_layers, a.gen_groups)

    def prepare(self, V, F, cache_dir=None) -> SourceContext:
        """The :class:`~pandas_nb.nn.context.SourceContext` of ``V (n, 3)``, ``F (m, 3)`` (``cache_dir``
        is accepted for the training loop's sake and unused: nothing is cached on disk)."""
        V, F = as_mesh_arrays(V, F, "NJF.prepare")
        A = face_areas(V, F)
        if not A.sum() > 0:
            raise ValueError("NJF.prepare: the mesh has zero area")

        def build():
            return SourceContext(
                V=V, F=F, key=key,
                verts=self._tensor(V, torch.float64),
                x_in=self._network_input(V, (A[:, None] * V[F].mean(1)).sum(0) / A.sum()),
                face_areas=self._tensor(A),
                face_normals=self._tensor(face_normals(V, F), torch.float64),
                edges=self._tensor(face_edges(V, F), torch.float64),
                bbox_diagonal=float(bounding_box_diagonal(V)),
            )

        key = self._context_key("njf-context", V, F)
        return self._cached_context(key, build)

    def local_features(self, ctx: EncodingContext) -> torch.Tensor:
        """``f (m, 6)``: each face's centroid (network coordinates) and unit normal."""
        faces = torch.tensor(ctx.F, device=ctx.x_in.device)          # a copy: ctx.F may be a read-only array
        centroids = ctx.x_in[faces].mean(dim=1)
        return torch.cat([centroids, ctx.face_normals.to(ctx.x_in.dtype)], dim=-1)

    def shape_code(self, ctx: EncodingContext) -> torch.Tensor:
        """``z_T (r,)``: the PointNet code of a mesh (absolute, not a difference)."""
        return self.f(self.local_features(ctx))

    def shape_codes(self, ctxs: list[EncodingContext]) -> torch.Tensor:
        """(B, r) :meth:`shape_code` of B meshes (one batched pass when they share a face count)."""
        if len({c.n_faces for c in ctxs}) == 1:
            return self.f(torch.stack([self.local_features(c) for c in ctxs]))
        return torch.stack([self.shape_code(c) for c in ctxs])

    def jacobians(self, u: torch.Tensor, z_abs: torch.Tensor) -> torch.Tensor:
        """``J = I + h(f, z_T)`` for absolute codes ``(..., r)`` or per-face ``(..., m, r)``."""
        return self.h(u, z_abs.to(device=self.device, dtype=self.dtype))

    def code_jacobians(self, ctx_S: SourceContext, u: torch.Tensor, z: torch.Tensor,
                       batched: bool = False) -> torch.Tensor:
        """``J = I + h(f, z_S + z)`` for offset codes ``z`` ((r,), (m, r); batched (B, r), (B, m, r))."""
        Z = z if batched else z[None]
        z_S = self.shape_code(ctx_S)
        J = self.jacobians(u, Z + (z_S if Z.dim() == 2 else z_S[None, None, :]))
        return J if batched else J[0]

    def reconstruct(self, ctx_S: SourceContext, ctx_Ts: list[EncodingContext],
                    centroids: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Reconstruction of several targets of one source (what training calls): ``J = I + h(f_S, z_T)``
        with each target's own code; X (B, n, 3), J (B, m, 3, 3); one solve (NaN vertices for
        non-finite Jacobians, as :meth:`pandas_nb.nn.model.PaNDaS.reconstruct`)."""
        ctx_S = self._source(ctx_S, "reconstruct")
        J = self.jacobians(self.local_features(ctx_S), self.shape_codes(list(ctx_Ts)))
        return self._solve(ctx_S, J, centroids, nonfinite="nan"), J

    def forward(self, ctx_S: SourceContext, ctx_T: EncodingContext, centroids: torch.Tensor | None = None) -> torch.Tensor:
        """``X (n, 3)``: the source deformed towards the target, through :meth:`reconstruct` (the
        target's absolute code, what training optimises)."""
        return self.reconstruct(ctx_S, [ctx_T], None if centroids is None else centroids[None])[0][0]
