r"""PaNDaS as an ``nn.Module``: local features, spectral code, Jacobian generator, Poisson solve.

For a source S and a target T (see ``docs/design.md``, "The method, in the code's notation"):

* ``u = g(S)`` (m, l): per-face local features of S (:meth:`PaNDaS.local_features`);
* ``z = f(T) - f(S)`` (r,): the code (:meth:`PaNDaS.code`), zero when T = S;
* ``J_j = I + h(u_j, z_j) - h(u_j, 0)`` (m, 3, 3) and ``X = Poisson_S(J)`` (n, 3)
  (:meth:`PaNDaS.decode`). A per-face code ``z_j = M_j z`` localises the deformation; faces with
  ``z_j = 0`` get exactly the identity Jacobian.

Inputs of both feature networks are the vertex positions, centred at the area-weighted centroid
and divided by ``config.coord_scale`` (set by training to the source's bounding-box diagonal), so
the code does not depend on where the mesh sits in space. Jacobians are unitless, so the decoded
shape has the source's units.

Everything mesh-dependent is precomputed once in a :class:`MeshContext` by :meth:`PaNDaS.prepare`
(operators from :func:`pandas_nb.operators.diffusion_operators`, with its disk cache, plus an
in-memory cache keyed by the mesh's content); the Poisson factorisation is built the first time a
context is used as a source.

A model trained on a decimated mesh (:mod:`pandas_nb.coarse`) has ``config.encode_faces > 0``: the
global encoder sees a mesh with more faces on the coarse mesh of its connectivity
(:meth:`PaNDaS.encoding_context`; the source's decimation, every pose of it carried by the same
barycentric map, :class:`pandas_nb.resolution.CoarseMeshes`), while ``u`` (unless
``config.local_features_at == "coarse"``), the Jacobians and the Poisson solve stay on the mesh
itself. Callers use such a model as any other.

>>> import torch
>>> from pandas_nb.operators import icosphere
>>> model = PaNDaS(PaNDaSConfig.preset("tiny"))
>>> V, F = icosphere(1)
>>> ctx = model.prepare(V, F, cache_dir=False)
>>> X, J = model.decode(ctx, torch.zeros(model.config.code_dim))
>>> bool(torch.equal(J, torch.eye(3).expand(len(F), 3, 3))), bool((X - torch.as_tensor(V)).abs().max() < 1e-10)
(True, True)
"""

from __future__ import annotations

from collections import OrderedDict
import dataclasses
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn as nn

from ..cache import content_key
from ..config import PRESETS, PaNDaSConfig
from ..mesh import as_mesh_arrays, bounding_box_diagonal, face_areas, face_normals
from ..operators import diffusion_operators, vertex_to_face
from ..resolution import CoarseMeshes, ResolutionMap
from .diffusion_net import DiffusionTensors, diffusion_tensors, stack_diffusion_tensors
from .encoder import GlobalEncoder, LocalFeatureNet
from .generator import JacobianGenerator

__all__ = ["PaNDaSConfig", "MeshContext", "PaNDaS", "PRESETS"]


@dataclass(eq=False)
class MeshContext:
    """Everything PaNDaS needs about one mesh, precomputed (from :meth:`PaNDaS.prepare`).

    Attributes:
        V: (n, 3) float64 numpy vertices; F: (m, 3) int64 numpy faces; key: content hash.
        verts: (n, 3) float64 tensor of ``V``; x_in: (n, 3) network input (centred, scaled).
        ops: :class:`~pandas_nb.nn.diffusion_net.DiffusionTensors` in the model's dtype.
        face_areas: (m,); face_evecs: (m, K) face values of the eigenvectors; evals: (K,).
        face_normals: (m, 3) float64 unit normals; edges: (m, 2, 3) float64 edges
            ``v1 - v0`` and ``v2 - v0`` of each face (the normal term of the loss).
        bbox_diagonal: float.
        raw: True for a raw target (:meth:`PaNDaS.prepare_target`: a point cloud or a mesh that
            failed validation). Its ``V`` holds the points (referenced vertices), ``F`` one
            degenerate face ``(i, i, i)`` per point, ``face_areas`` the robust masses and
            ``face_evecs`` the eigenvectors at the points, so the encoder's face outputs are its
            point outputs and the spectral integral is the point quadrature; ``face_normals`` are
            the point normals and ``edges`` zero. It can be encoded but not be a source.
    """

    V: np.ndarray
    F: np.ndarray
    key: str
    verts: torch.Tensor
    x_in: torch.Tensor
    ops: DiffusionTensors
    face_areas: torch.Tensor
    face_evecs: torch.Tensor
    evals: torch.Tensor
    face_normals: torch.Tensor
    edges: torch.Tensor
    bbox_diagonal: float
    _solver: object = field(default=None, repr=False)
    raw: bool = False

    @property
    def n_vertices(self) -> int:
        return len(self.V)

    @property
    def n_faces(self) -> int:
        return len(self.F)

    @property
    def solver(self):
        """The :class:`pandas_nb.poisson.PoissonSolver` of this mesh (factored on first use)."""
        if self.raw:
            raise ValueError("this context is a raw target (a point cloud or a non-manifold mesh): it can be "
                             "encoded but not deformed; a source needs a clean manifold mesh (see "
                             "pandas_nb.mesh.validate_mesh)")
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


class ContextCache:
    """Mesh contexts by content key, kept in memory: :meth:`put` evicts the least recently used
    ones beyond ``limit``, :meth:`get` marks a hit as the most recently used."""

    def __init__(self) -> None:
        self._items: OrderedDict[str, MeshContext] = OrderedDict()

    def get(self, key: str) -> MeshContext | None:
        ctx = self._items.get(key)
        if ctx is not None:
            self._items.move_to_end(key)
        return ctx

    def put(self, key: str, ctx: MeshContext, limit: int) -> MeshContext:
        self._items[key] = ctx
        while len(self._items) > limit:
            self._items.popitem(last=False)
        return ctx

    def clear(self) -> None:
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)


class PaNDaS(nn.Module):
    """The PaNDaS model (see the module docstring). ``PaNDaS(config: PaNDaSConfig)``."""

    def __init__(self, config: PaNDaSConfig | None = None, max_cached_contexts: int = 4096):
        super().__init__()
        self.config = PaNDaSConfig() if config is None else config
        c = self.config
        self.g = LocalFeatureNet(3, c.local_dim, c.width, c.n_blocks, c.dropout)
        self.f = GlobalEncoder(3, c.encoder_channels, c.code_dim, c.width, c.n_blocks, c.aggregator,
                               c.n_spectral, c.degenerate_rtol, c.dropout, c.spectral_descriptor,
                               n_bands=c.spectral_bands, band_max=c.spectral_band_max, scaling=c.spectral_scaling)
        self.h = JacobianGenerator(c.local_dim, c.code_dim, c.gen_width, c.gen_layers, c.gen_groups)
        self.max_cached_contexts = int(max_cached_contexts)
        self._contexts = ContextCache()
        self._coarse = CoarseMeshes()

    # ------------------------------------------------------------------ precomputation

    @property
    def _dtype(self) -> torch.dtype:
        return self.h.out.weight.dtype

    @property
    def _device(self) -> torch.device:
        return self.h.out.weight.device

    def prepare(self, V, F, cache_dir=None) -> MeshContext:
        """Precompute a :class:`MeshContext` for the mesh ``V (n, 3)``, ``F (m, 3)``.

        Cached in memory by content (vertex and face bytes, eigenpair count, dtype, device) and on
        disk by :func:`pandas_nb.operators.diffusion_operators` (``cache_dir``: its folder,
        ``None`` for the default one, ``False`` for none).
        """
        V, F = as_mesh_arrays(V, F, "PaNDaS.prepare")
        k = self.config.n_eigenpairs
        if k > len(V):
            raise ValueError(f"PaNDaS.prepare: the model needs {k} eigenpairs but the mesh has only {len(V)} vertices")
        dtype, device = self._dtype, self._device
        key = content_key("context", V, F, k=k, dtype=str(dtype), device=str(device), coord_scale=self.config.coord_scale)
        hit = self._contexts.get(key)
        if hit is not None:
            return hit
        ops = diffusion_operators(V, F, k, cache_dir=cache_dir)
        dt = diffusion_tensors(ops, F, self.config.k_eig, dtype, device)
        A = face_areas(V, F)
        centroid = (ops.mass[:, None] * V).sum(0) / ops.mass.sum()
        t = lambda a, d=dtype: torch.tensor(np.asarray(a), dtype=d, device=device)  # noqa: E731
        ctx = MeshContext(
            V=V, F=F, key=key,
            verts=t(V, torch.float64),
            x_in=t((V - centroid) / self.config.coord_scale),
            ops=dt,
            face_areas=t(A),
            face_evecs=t(vertex_to_face(F, ops.evecs)),
            evals=t(ops.evals),
            face_normals=t(face_normals(V, F), torch.float64),
            edges=t(np.stack([V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]], axis=1), torch.float64),
            bbox_diagonal=float(bounding_box_diagonal(V)),
        )
        return self._contexts.put(key, ctx, self.max_cached_contexts)

    def prepare_target(self, V, F=None, cache_dir=None, robust: bool | None = None) -> MeshContext:
        """Context of a target, which is only encoded, so it needs only the encoder's operators.

        Args:
            V: (n, 3) vertices or points.
            F: (m, 3) faces, or ``None`` / an empty array for a point cloud.
            cache_dir: operator cache (as in :meth:`prepare`).
            robust: ``None``: a mesh that passes :func:`pandas_nb.mesh.validate_mesh` takes
                :meth:`prepare` (the path sources take), anything else (non-manifold edges,
                zero-area faces, unreferenced vertices, a point cloud) the robust path; ``True``:
                always the robust path; ``False``: always :meth:`prepare`.

        The robust path (:func:`pandas_nb.operators.compute_robust_operators`) welds vertices
        that coincide (closer than ``1e-9`` times the bounding-box diagonal: patches exported
        separately), drops faces that repeat a vertex and vertices no face references (a cloud
        keeps all its points), builds the robust Laplacian of the rest and encodes at the points
        (see :class:`MeshContext`, ``raw``). On a clean mesh both paths give the same code up to discretisation (point
        instead of face quadrature, barycentric instead of Voronoi masses, least-squares instead
        of face-averaged gradients; measured in ``tests/test_nn.py``).
        """
        from ..mesh import validate_mesh
        from ..operators import robust_operators

        V = np.asarray(V, dtype=np.float64)
        cloud = F is None or len(F) == 0
        if robust is False or (robust is None and not cloud):
            if cloud:
                raise ValueError("PaNDaS.prepare_target: a point cloud has no faces; it needs robust=None or True")
            if robust is False:
                return self.prepare(V, F, cache_dir=cache_dir)
            try:
                validate_mesh(V, F, "target")
            except ValueError:
                pass
            else:
                return self.prepare(V, F, cache_dir=cache_dir)
        if cloud:
            if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
                raise ValueError(f"PaNDaS.prepare_target: points must have shape (n, 3), got {V.shape}")
            if not np.isfinite(V).all():
                raise ValueError("PaNDaS.prepare_target: some points have NaN or inf coordinates")
            F_raw = np.zeros((0, 3), dtype=np.int64)
        else:
            V, F_raw = as_mesh_arrays(V, F, "PaNDaS.prepare_target")
            tol = 1e-9 * max(bounding_box_diagonal(V), 1e-300)
            _, first, inverse = np.unique(np.round(V / tol), axis=0, return_index=True, return_inverse=True)
            F_raw = first[inverse.ravel()][F_raw]  # coinciding vertices -> the first of them
            F_raw = F_raw[(F_raw[:, 0] != F_raw[:, 1]) & (F_raw[:, 1] != F_raw[:, 2]) & (F_raw[:, 0] != F_raw[:, 2])]
            if len(F_raw) == 0:
                raise ValueError("PaNDaS.prepare_target: every face repeats a vertex index")
            used = np.unique(F_raw)
            remap = np.full(len(V), -1, dtype=np.int64)
            remap[used] = np.arange(len(used))
            V, F_raw = V[used], remap[F_raw]
        k = self.config.n_eigenpairs
        if k > len(V):
            raise ValueError(f"PaNDaS.prepare_target: the model needs {k} eigenpairs but the target has only {len(V)} points")
        dtype, device = self._dtype, self._device
        key = content_key("raw-context", V, F_raw, k=k, dtype=str(dtype), device=str(device),
                          coord_scale=self.config.coord_scale)
        hit = self._contexts.get(key)
        if hit is not None:
            return hit
        ops = robust_operators(V, F_raw, k, cache_dir=cache_dir)
        n = len(V)
        F_pts = np.repeat(np.arange(n, dtype=np.int64)[:, None], 3, axis=1)
        centroid = (ops.mass[:, None] * V).sum(0) / ops.mass.sum()
        t = lambda a, d=dtype: torch.tensor(np.asarray(a), dtype=d, device=device)  # noqa: E731
        ctx = MeshContext(
            V=V, F=F_pts, key=key,
            verts=t(V, torch.float64),
            x_in=t((V - centroid) / self.config.coord_scale),
            ops=diffusion_tensors(ops, F_pts, self.config.k_eig, dtype, device),
            face_areas=t(ops.mass),
            face_evecs=t(ops.evecs),
            evals=t(ops.evals),
            face_normals=t(ops.frames[:, 2], torch.float64),
            edges=torch.zeros(n, 2, 3, dtype=torch.float64, device=device),
            bbox_diagonal=float(bounding_box_diagonal(V)),
            raw=True,
        )
        return self._contexts.put(key, ctx, self.max_cached_contexts)

    def moved(self, ctx: MeshContext, rotation, translation=None) -> MeshContext:
        """The context of the mesh moved rigidly, ``x -> rotation @ x + translation``, reusing ``ctx``'s operators.

        The Laplacian, the masses, the eigenbasis and the gradients in vertex frames do not change
        under a rigid motion (the frames turn with the mesh), so only the vertices, the network
        input, the normals and the edges are recomputed. Used to try many rotations of one target
        cheaply (:func:`pandas_nb.align.refine_alignment`). The result is not cached.
        """
        R = np.asarray(rotation, dtype=np.float64)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-8) or np.linalg.det(R) < 0:
            raise ValueError(f"PaNDaS.moved: rotation must be a (3, 3) rotation matrix, got {R.shape} {R.tolist()}")
        t = np.zeros(3) if translation is None else np.asarray(translation, dtype=np.float64).reshape(3)
        V = ctx.V @ R.T + t
        mass = ctx.ops.mass.detach().cpu().double().numpy()
        centroid = (mass[:, None] * V).sum(0) / mass.sum()
        dtype, device = self._dtype, self._device
        Rt = torch.as_tensor(R.T, dtype=torch.float64, device=device)
        key = content_key("raw-context" if ctx.raw else "context", V, ctx.F, k=self.config.n_eigenpairs,
                          dtype=str(dtype), device=str(device), coord_scale=self.config.coord_scale)
        return dataclasses.replace(
            ctx, V=V, key=key, verts=torch.as_tensor(V, dtype=torch.float64, device=device),
            x_in=torch.as_tensor((V - centroid) / self.config.coord_scale, dtype=dtype, device=device),
            face_normals=ctx.face_normals @ Rt, edges=ctx.edges @ Rt, _solver=None)

    def clear_cache(self) -> None:
        """Forget the in-memory mesh contexts and coarse meshes."""
        self._contexts.clear()
        self._coarse.clear()

    def coarse_map(self, ctx: MeshContext) -> ResolutionMap | None:
        """The map from ``ctx``'s mesh to the encoder's resolution (``config.encode_faces``), or
        ``None`` when the mesh is encoded as it is (see :class:`pandas_nb.resolution.CoarseMeshes`)."""
        k = self.config.encode_faces
        if k == 0 or ctx.n_faces <= k:
            return None
        return self._coarse.get(ctx.V, ctx.F, k, self.config.decimation)

    def encoding_context(self, ctx: MeshContext) -> MeshContext:
        """The context the global encoder sees for ``ctx``: ``ctx`` itself, or its mesh carried to
        the coarse mesh of its connectivity (:meth:`coarse_map`)."""
        R = self.coarse_map(ctx)
        return ctx if R is None else self.prepare(R.to_coarse(ctx.V), R.F_c)

    def _apply(self, fn, *args, **kwargs):  # .to()/.double() etc.: contexts hold old-device tensors
        self._contexts = ContextCache()
        return super()._apply(fn, *args, **kwargs)

    # ------------------------------------------------------------------ the three parts

    def local_features(self, ctx: MeshContext) -> torch.Tensor:
        """``u = g(S)``: (m, local_dim) per-face features of the source (computed on its coarse
        mesh and carried to its faces when ``config.local_features_at`` is ``"coarse"``)."""
        R = self.coarse_map(ctx)  # a source: its connectivity's coarse mesh is made from it
        if R is None or self.config.local_features_at == "fine":
            return self.g(ctx.x_in, ctx.ops)
        c = self.encoding_context(ctx)
        return self.g(c.x_in, c.ops)[torch.as_tensor(R.face_up, device=self._device)]

    def shape_code(self, ctx: MeshContext) -> torch.Tensor:
        """``z(T)``: (code_dim,) global code of a mesh (before the subtraction of ``z(S)``), computed
        on :meth:`encoding_context`."""
        ctx = self.encoding_context(ctx)
        return self.f(ctx.x_in, ctx.ops, ctx.face_areas, ctx.face_evecs, ctx.evals)

    def shape_codes(self, ctxs: list[MeshContext]) -> torch.Tensor:
        """(B, code_dim) :meth:`shape_code` of B meshes with one connectivity, in one batched pass
        (equal to B single calls up to float round-off)."""
        ctxs = [self.encoding_context(c) for c in ctxs]
        if len(ctxs) == 1:
            return self.shape_code(ctxs[0])[None]
        ops = stack_diffusion_tensors([c.ops for c in ctxs])
        st = lambda name: torch.stack([getattr(c, name) for c in ctxs])  # noqa: E731
        return self.f(st("x_in"), ops, st("face_areas"), st("face_evecs"), st("evals"))

    def code(self, ctx_S: MeshContext, ctx_T: MeshContext) -> torch.Tensor:
        """``z = z(T) - z(S)``: (code_dim,); exactly zero when T is S."""
        if ctx_T.key == ctx_S.key:
            return torch.zeros(self.config.code_dim, dtype=self._dtype, device=self._device)
        z_S = self.shape_code(ctx_S)  # first: the source defines the coarse mesh of its connectivity
        return self.shape_code(ctx_T) - z_S

    def decode(self, ctx_S: MeshContext, z: torch.Tensor, u: torch.Tensor | None = None,
               centroids: torch.Tensor | None = None, anchor=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Deform the source by the code ``z``.

        Args:
            ctx_S: the source's context.
            z: (code_dim,) one code for every face, or (m, code_dim) a per-face code
                (e.g. ``mask[:, None] * z``).
            u: (m, local_dim) precomputed :meth:`local_features` (computed when ``None``).
            centroids: (C, 3) vertex mean of each connected component of the result (default: the
                source's, see :mod:`pandas_nb.poisson`).
            anchor: optional (n,) boolean vertices whose mean keeps its source position (a local
                edit, see :meth:`pandas_nb.poisson.PoissonSolver.solve`).

        Returns:
            X: (n, 3) float64 vertices; J: (m, 3, 3) Jacobians in the model's dtype. Where
            ``z_j = 0``, ``J_j`` is exactly the identity (a per-face code runs the generator only
            on its non-zero faces, :meth:`~pandas_nb.nn.generator.JacobianGenerator.jacobians_at`);
            ``z = 0`` gives the source (up to the float64 solve's round-off).
        """
        if z.dim() == 2 and z.shape[0] != ctx_S.n_faces:
            raise ValueError(f"decode: a per-face code must be ({ctx_S.n_faces}, {self.config.code_dim}), "
                             f"got {tuple(z.shape)} (use decode_batch for a batch of codes)")
        if z.dim() not in (1, 2):
            raise ValueError(f"decode: z must be (r,) or (m, r), got {tuple(z.shape)}")
        u = self.local_features(ctx_S) if u is None else u
        z = z.to(device=self._device, dtype=self._dtype)
        J = self.h.jacobians_at(u, z) if z.dim() == 2 else self.h(u, z)
        X = ctx_S.solver.solve_torch(J.to(torch.float64), centroids, anchor=anchor)
        return X, J

    def decode_batch(self, ctx_S: MeshContext, Z: torch.Tensor, u: torch.Tensor | None = None,
                     centroids: torch.Tensor | None = None, anchor=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Batched :meth:`decode`: ``Z`` (B, r) or (B, m, r); centroids (C, 3) or (B, C, 3);
        anchor (n,) or (B, n).

        Returns X (B, n, 3) float64 and J (B, m, 3, 3); one factorisation, one multi-RHS solve.
        """
        u = self.local_features(ctx_S) if u is None else u
        J = self.h(u, Z.to(device=self._device, dtype=self._dtype), batched=True)
        if not torch.isfinite(J).all():
            return torch.full((Z.shape[0], ctx_S.n_vertices, 3), float("nan"), dtype=torch.float64,
                              device=self._device), J
        X = ctx_S.solver.solve_torch(J.to(torch.float64), centroids, anchor=anchor)
        return X, J

    def reconstruct(self, ctx_S: MeshContext, ctx_Ts: list[MeshContext],
                    centroids: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Holistic reconstruction of several targets of one source: ``X (B, n, 3)``, ``J (B, m, 3, 3)``.

        ``u`` is computed once; the codes ``z(T_b) - z(S)`` come from one batched encoder pass over
        S and the targets (:meth:`shape_codes`; targets must share S's connectivity); one solve.
        """
        u = self.local_features(ctx_S)
        codes = self.shape_codes([ctx_S, *ctx_Ts])
        return self.decode_batch(ctx_S, codes[1:] - codes[:1], u, centroids)

    def forward(self, ctx_S: MeshContext, ctx_T: MeshContext, centroids: torch.Tensor | None = None) -> torch.Tensor:
        """``X (n, 3)``: the source deformed by the code of the target (translation: see :meth:`decode`)."""
        return self.decode(ctx_S, self.code(ctx_S, ctx_T), centroids=centroids)[0]
