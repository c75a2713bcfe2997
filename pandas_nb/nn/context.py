r"""What a model precomputes about a mesh: contexts, and the in-memory cache that keeps them.

Two roles, two types:

* an :class:`EncodingContext` is what an encoder needs to compute the code of a shape (a target,
  or a source's own code). A raw target (a point cloud, or a mesh that fails
  :func:`pandas_nb.mesh.validate_mesh`) only ever has one: it can be encoded, never deformed;
* a :class:`SourceContext` extends it with what a decode needs: the source's edges (the normal
  term of the loss), its Poisson solver (factored on first use) and the translation convention.

Each model kind fills them with what its networks read. PaNDaS's encoder needs the spectral
operators, so its contexts are :class:`SpectralEncodingContext` (raw targets) and
:class:`SpectralSourceContext` (clean meshes: a source and an encoding context at once); the
NJF-style baseline needs no eigenbasis and uses the two plain types. A context is built by the
model (``model.prepare``, ``PaNDaS.prepare_target``), never by hand, and the model keeps the ones
it built in a :class:`ContextCache`.

Shapes: ``n`` vertices (or points), ``m`` faces; "model dtype" is the networks' float dtype and
every tensor is on the model's device.

>>> import torch
>>> from pandas_nb.config import NJFConfig
>>> from pandas_nb.nn.njf import NJF
>>> from pandas_nb.operators import icosphere
>>> ctx = NJF(NJFConfig.preset("tiny")).prepare(*icosphere(1))
>>> isinstance(ctx, SourceContext), isinstance(ctx, EncodingContext), tuple(ctx.edges.shape)
(True, True, (80, 2, 3))
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import torch

from .diffusion_net import DiffusionTensors

__all__ = ["EncodingContext", "SourceContext", "SpectralEncodingContext", "SpectralSourceContext", "ContextCache"]


@dataclass(eq=False, kw_only=True)
class EncodingContext:
    """What encoding one mesh (or point set) needs, for any model kind.

    Attributes:
        V: (n, 3) float64 numpy vertices (the points of a point cloud).
        F: (m, 3) int64 numpy faces.
        key: content hash (vertex and face bytes and the model's settings that shape the
            context); two contexts with one key are the same shape for the model.
        verts: (n, 3) float64 tensor of ``V``.
        x_in: (n, 3) network input in the model dtype: ``V`` centred at its area-weighted
            centroid and divided by ``config.arch.coord_scale``.
        face_areas: (m,) face areas in the model dtype.
        face_normals: (m, 3) float64 unit face normals.
        bbox_diagonal: length of the bounding-box diagonal of ``V``.
    """

    V: np.ndarray
    F: np.ndarray
    key: str
    verts: torch.Tensor
    x_in: torch.Tensor
    face_areas: torch.Tensor
    face_normals: torch.Tensor
    bbox_diagonal: float

    @property
    def n_vertices(self) -> int:
        return len(self.V)

    @property
    def n_faces(self) -> int:
        return len(self.F)


@dataclass(eq=False, kw_only=True)
class SourceContext(EncodingContext):
    """An :class:`EncodingContext` of a clean manifold mesh that can also be deformed (a source).

    Attributes:
        edges: (m, 2, 3) float64 edges ``v1 - v0`` and ``v2 - v0`` of each face (the normal term
            of the loss, :func:`pandas_nb.losses.jacobian_normals`).
        solver: the :class:`pandas_nb.poisson.PoissonSolver` of the mesh, factored on first use.
    """

    edges: torch.Tensor
    _solver: object = field(default=None, repr=False)

    @property
    def solver(self):
        """The :class:`pandas_nb.poisson.PoissonSolver` of this mesh (factored on first use)."""
        if self._solver is None:
            from ..poisson import PoissonSolver

            self._solver = PoissonSolver(self.V, self.F)
        return self._solver

    def component_centroids(self, X: torch.Tensor) -> torch.Tensor:
        """(C, 3) or (B, C, 3) vertex means of ``X`` ((n, 3) or (B, n, 3)) per connected component
        of this mesh, as float64 tensors (the translation convention of the Poisson solve)."""
        labels = torch.as_tensor(self.solver.component_labels, device=X.device)
        C = self.solver.n_components
        X3 = (X if X.dim() == 3 else X[None]).to(torch.float64)
        sums = torch.zeros(X3.shape[0], C, 3, dtype=torch.float64, device=X.device).index_add(1, labels, X3)
        counts = torch.bincount(labels, minlength=C).to(torch.float64)
        out = sums / counts[None, :, None]
        return out if X.dim() == 3 else out[0]


@dataclass(eq=False, kw_only=True)
class SpectralEncodingContext(EncodingContext):
    """PaNDaS's encoding context: an :class:`EncodingContext` with the spectral operators.

    Attributes:
        ops: :class:`~pandas_nb.nn.diffusion_net.DiffusionTensors` in the model dtype (masses,
            eigenpairs, tangent gradients: what DiffusionNet reads).
        face_evecs: (m, K) face values of the eigenvectors (the spectral aggregator's basis).
        evals: (K,) eigenvalues.

    A raw target (:meth:`pandas_nb.nn.model.PaNDaS.prepare_target` of a point cloud or of a
    mesh that failed validation) is one of these and nothing more: ``V`` holds its points,
    ``F`` one degenerate face ``(i, i, i)`` per point, ``face_areas`` the robust masses,
    ``face_evecs`` the eigenvectors at the points and ``face_normals`` the point normals, so the
    encoder's face outputs are its point outputs and the spectral integral is the point
    quadrature.
    """

    ops: DiffusionTensors
    face_evecs: torch.Tensor
    evals: torch.Tensor


@dataclass(eq=False, kw_only=True)
class SpectralSourceContext(SourceContext, SpectralEncodingContext):
    """PaNDaS's context of a clean manifold mesh: a :class:`SourceContext` and a
    :class:`SpectralEncodingContext` at once (what :meth:`pandas_nb.nn.model.PaNDaS.prepare` returns)."""


class ContextCache:
    """Contexts by content key, kept in memory: :meth:`put` evicts the least recently used ones
    beyond ``limit``, :meth:`get` marks a hit as the most recently used."""

    def __init__(self) -> None:
        self._items: OrderedDict[str, EncodingContext] = OrderedDict()

    def get(self, key: str) -> EncodingContext | None:
        ctx = self._items.get(key)
        if ctx is not None:
            self._items.move_to_end(key)
        return ctx

    def put(self, key: str, ctx: EncodingContext, limit: int) -> EncodingContext:
        self._items[key] = ctx
        while len(self._items) > limit:
            self._items.popitem(last=False)
        return ctx

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)
