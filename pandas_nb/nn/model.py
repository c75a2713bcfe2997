r"""PaNDaS as an ``nn.Module``: local features, spectral code, Jacobian generator, Poisson solve.

For a source S and a target T (see ``docs/design.md``, "The method, in the code's notation"):

* ``u = g(S)`` (m, l): per-face local features of S (:meth:`PaNDaS.local_features`);
* ``z = f(T) - f(S)`` (r,): the code (:meth:`PaNDaS.code`), zero when T = S;
* ``J_j = I + h(u_j, z_j) - h(u_j, 0)`` (m, 3, 3) and ``X = Poisson_S(J)`` (n, 3)
  (:meth:`PaNDaS.decode`). A per-face code ``z_j = M_j z`` localises the deformation; faces with
  ``z_j = 0`` get exactly the identity Jacobian.

Inputs of both feature networks are the vertex positions, centred at the area-weighted centroid
and divided by ``config.arch.coord_scale`` (set by training to the source's bounding-box diagonal), so
the code does not depend on where the mesh sits in space. Jacobians are unitless, so the decoded
shape has the source's units.

Everything mesh-dependent is precomputed once in a context (:mod:`pandas_nb.nn.context`):
:meth:`PaNDaS.prepare` gives a :class:`~pandas_nb.nn.context.SpectralSourceContext` (operators
from :func:`pandas_nb.operators.diffusion_operators`, with its disk cache, plus an in-memory cache
keyed by the mesh's content; the Poisson factorisation is built the first time the context is
used as a source), :meth:`PaNDaS.prepare_target` the
:class:`~pandas_nb.nn.context.SpectralEncodingContext` of a raw target. The shared interface
(codes, decoding, the error policy, the capabilities) is :class:`pandas_nb.nn.base.JacobianModel`;
PaNDaS declares every capability.

A model trained on a decimated mesh (:mod:`pandas_nb.coarse`) has ``config.resolution.encode_faces > 0``: the
global encoder sees a mesh with more faces on the coarse mesh of its connectivity
(:meth:`PaNDaS.encoding_context`; the source's decimation, every pose of it carried by the same
barycentric map, :class:`pandas_nb.resolution.CoarseMeshes`), while ``u`` (unless
``config.resolution.local_features_at == "coarse"``), the Jacobians and the Poisson solve stay on the mesh
itself. Callers use such a model as any other.

>>> import torch
>>> from pandas_nb.config import PaNDaSConfig
>>> from pandas_nb.operators import icosphere
>>> model = PaNDaS(PaNDaSConfig.preset("tiny"))
>>> V, F = icosphere(1)
>>> ctx = model.prepare(V, F, cache_dir=False)
>>> X, J = model.decode(ctx, torch.zeros(model.config.arch.code_dim))
>>> bool(torch.equal(J, torch.eye(3).expand(len(F), 3, 3))), bool((X - torch.as_tensor(V)).abs().max() < 1e-10)
(True, True)
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from ..config import PaNDaSConfig
from ..mesh import as_mesh_arrays, bounding_box_diagonal, clean_mesh, face_areas, face_edges, face_normals, validate_mesh
from ..operators import diffusion_operators, robust_operators, vertex_to_face
from ..resolution import CoarseMeshes, ResolutionMap
from ..spectral import make_aggregator
from .base import JacobianModel
from .context import EncodingContext, SourceContext, SpectralEncodingContext, SpectralSourceContext
from .diffusion_net import diffusion_tensors, stack_diffusion_tensors
from .encoder import GlobalEncoder, LocalFeatureNet
from .generator import JacobianGenerator

__all__ = ["PaNDaS"]

#: vertices of a raw target closer than this times its bounding-box diagonal are welded
#: (patches exported separately, see :meth:`PaNDaS.prepare_target`)
WELD_TOLERANCE = 1e-9


class PaNDaS(JacobianModel):
    """The PaNDaS model (see the module docstring). ``PaNDaS(config: PaNDaSConfig)``."""

    supports_raw_targets = True
    supports_alignment = True
    identity_at_zero_code = True

    def __init__(self, config: PaNDaSConfig | None = None, max_cached_contexts: int = 4096):
        super().__init__(PaNDaSConfig() if config is None else config, max_cached_contexts)
        a = self.config.arch
        self.g = LocalFeatureNet(3, a.local_dim, a.width, a.n_blocks, a.dropout)
        aggregate = make_aggregator(a.aggregator, a.encoder_channels, a.n_spectral, a.spectral_descriptor,
                                    degenerate_rtol=a.degenerate_rtol, n_bands=a.spectral_bands,
                                    band_max=a.spectral_band_max, scaling=a.spectral_scaling)
        self.f = GlobalEncoder(3, a.encoder_channels, a.code_dim, aggregate, a.width, a.n_blocks, a.dropout)
        self.h = JacobianGenerator(a.local_dim, a.code_dim, a.gen_width, a.gen_layers, a.gen_groups)
        self._coarse = CoarseMeshes()

    # ------------------------------------------------------------------ precomputation

    def prepare(self, V, F, cache_dir=None) -> SpectralSourceContext:
        """Precompute the :class:`~pandas_nb.nn.context.SpectralSourceContext` of the mesh ``V (n, 3)``, ``F (m, 3)``.

        Cached in memory by content (vertex and face bytes, eigenpair count, dtype, device) and on
        disk by :func:`pandas_nb.operators.diffusion_operators` (``cache_dir``: its folder,
        ``None`` for the default one, ``False`` for none).
        """
        V, F = as_mesh_arrays(V, F, "PaNDaS.prepare")
        k = self.config.arch.n_eigenpairs
        if k > len(V):
            raise ValueError(f"PaNDaS.prepare: the model needs {k} eigenpairs but the mesh has only {len(V)} vertices")

        def build():
            ops = diffusion_operators(V, F, k, cache_dir=cache_dir)
            return SpectralSourceContext(
                V=V, F=F, key=key,
                verts=self._tensor(V, torch.float64),
                x_in=self._network_input(V, (ops.mass[:, None] * V).sum(0) / ops.mass.sum()),
                ops=diffusion_tensors(ops, F, self.config.arch.k_eig, self.dtype, self.device),
                face_areas=self._tensor(face_areas(V, F)),
                face_evecs=self._tensor(vertex_to_face(F, ops.evecs)),
                evals=self._tensor(ops.evals),
                face_normals=self._tensor(face_normals(V, F), torch.float64),
                edges=self._tensor(face_edges(V, F), torch.float64),
                bbox_diagonal=float(bounding_box_diagonal(V)),
            )

        key = self._context_key("context", V, F, k=k)
        return self._cached_context(key, build)

    def prepare_target(self, V, F=None, cache_dir=None, robust: bool | None = None) -> SpectralEncodingContext:
        """Context of a target, which is only encoded, so it needs only the encoder's operators.

        Args:
            V: (n, 3) vertices or points.
            F: (m, 3) faces, or ``None`` / an empty array for a point cloud.
            cache_dir: operator cache (as in :meth:`prepare`).
            robust: ``None``: a mesh that passes :func:`pandas_nb.mesh.validate_mesh` takes
                :meth:`prepare` (the path sources take, a source context), anything else
                (non-manifold edges, zero-area faces, unreferenced vertices, a point cloud) the
                robust path; ``True``: always the robust path; ``False``: always :meth:`prepare`.

        The robust path (:func:`pandas_nb.operators.compute_robust_operators`) first cleans the
        mesh with :func:`pandas_nb.mesh.clean_mesh`: it welds vertices that coincide (closer than
        :data:`WELD_TOLERANCE` times the bounding-box diagonal: patches exported separately),
        drops faces that repeat a vertex and vertices no face references (a cloud keeps all its
        points); then it builds the robust Laplacian of the rest and encodes at the points (a
        :class:`~pandas_nb.nn.context.SpectralEncodingContext`, which can be encoded but not be a
        source). On a clean mesh both paths give the same code up to discretisation (point instead
        of face quadrature, barycentric instead of Voronoi masses, least-squares instead of
        face-averaged gradients; measured in ``tests/test_nn.py``).
        """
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
            try:
                V, F_raw, _ = clean_mesh(V, F_raw, area_tol=None, weld=WELD_TOLERANCE)
            except ValueError as err:
                raise ValueError(f"PaNDaS.prepare_target: {err}") from err
        k = self.config.arch.n_eigenpairs
        if k > len(V):
            raise ValueError(f"PaNDaS.prepare_target: the model needs {k} eigenpairs but the target has only {len(V)} points")

        def build():
            ops = robust_operators(V, F_raw, k, cache_dir=cache_dir)
            F_pts = np.repeat(np.arange(len(V), dtype=np.int64)[:, None], 3, axis=1)
            return SpectralEncodingContext(
                V=V, F=F_pts, key=key,
                verts=self._tensor(V, torch.float64),
                x_in=self._network_input(V, (ops.mass[:, None] * V).sum(0) / ops.mass.sum()),
                ops=diffusion_tensors(ops, F_pts, self.config.arch.k_eig, self.dtype, self.device),
                face_areas=self._tensor(ops.mass),
                face_evecs=self._tensor(ops.evecs),
                evals=self._tensor(ops.evals),
                face_normals=self._tensor(ops.frames[:, 2], torch.float64),
                bbox_diagonal=float(bounding_box_diagonal(V)),
            )

        key = self._context_key("raw-context", V, F_raw, k=k)
        return self._cached_context(key, build)

    def moved(self, ctx: SpectralEncodingContext, rotation, translation=None) -> SpectralEncodingContext:
        """The context of the mesh moved rigidly, ``x -> rotation @ x + translation``, reusing ``ctx``'s operators.

        The Laplacian, the masses, the eigenbasis and the gradients in vertex frames do not change
        under a rigid motion (the frames turn with the mesh), so only the vertices, the network
        input, the normals and (for a source context) the edges are recomputed. Used to try many
        rotations of one target cheaply (:func:`pandas_nb.align.refine_alignment`). The result has
        the type of ``ctx`` and is not cached.
        """
        R = np.asarray(rotation, dtype=np.float64)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-8) or np.linalg.det(R) < 0:
            raise ValueError(f"PaNDaS.moved: rotation must be a (3, 3) rotation matrix, got {R.shape} {R.tolist()}")
        t = np.zeros(3) if translation is None else np.asarray(translation, dtype=np.float64).reshape(3)
        V = ctx.V @ R.T + t
        mass = ctx.ops.mass.detach().cpu().double().numpy()
        Rt = torch.as_tensor(R.T, dtype=torch.float64, device=self.device)
        source = isinstance(ctx, SourceContext)
        changes = dict(V=V, key=self._context_key("context" if source else "raw-context", V, ctx.F,
                                                  k=self.config.arch.n_eigenpairs),
                       verts=self._tensor(V, torch.float64),
                       x_in=self._network_input(V, (mass[:, None] * V).sum(0) / mass.sum()),
                       face_normals=ctx.face_normals @ Rt)
        if source:
            changes.update(edges=ctx.edges @ Rt, _solver=None)
        return dataclasses.replace(ctx, **changes)

    def clear_cache(self) -> None:
        """Forget the in-memory mesh contexts and coarse meshes."""
        super().clear_cache()
        self._coarse.clear()

    def coarse_map(self, ctx: EncodingContext) -> ResolutionMap | None:
        """The map from ``ctx``'s mesh to the encoder's resolution (``config.resolution.encode_faces``),
        or ``None`` when the mesh is encoded as it is (see :class:`pandas_nb.resolution.CoarseMeshes`)."""
        res = self.config.resolution
        if res.encode_faces == 0 or ctx.n_faces <= res.encode_faces:
            return None
        return self._coarse.get(ctx.V, ctx.F, res.encode_faces, res.decimation)

    def encoding_context(self, ctx: SpectralEncodingContext) -> SpectralEncodingContext:
        """The context the global encoder sees for ``ctx``: ``ctx`` itself, or its mesh carried to
        the coarse mesh of its connectivity (:meth:`coarse_map`)."""
        R = self.coarse_map(ctx)
        return ctx if R is None else self.prepare(R.to_coarse(ctx.V), R.F_c)

    # ------------------------------------------------------------------ the three parts

    def local_features(self, ctx: SpectralSourceContext) -> torch.Tensor:
        """``u = g(S)``: (m, local_dim) per-face features of the source (computed on its coarse
        mesh and carried to its faces when ``config.resolution.local_features_at`` is ``"coarse"``)."""
        R = self.coarse_map(ctx)  # a source: its connectivity's coarse mesh is made from it
        if R is None or self.config.resolution.local_features_at == "fine":
            return self.g(ctx.x_in, ctx.ops)
        c = self.encoding_context(ctx)
        return self.g(c.x_in, c.ops)[torch.as_tensor(R.face_up, device=self.device)]

    def shape_code(self, ctx: SpectralEncodingContext) -> torch.Tensor:
        """``z(T)``: (code_dim,) global code of a mesh (before the subtraction of ``z(S)``), computed
        on :meth:`encoding_context`."""
        ctx = self.encoding_context(ctx)
        return self.f(ctx.x_in, ctx.ops, ctx.face_areas, ctx.face_evecs, ctx.evals)

    def shape_codes(self, ctxs: list[SpectralEncodingContext]) -> torch.Tensor:
        """(B, code_dim) :meth:`shape_code` of B meshes with one connectivity, in one batched pass
        (equal to B single calls up to float round-off)."""
        ctxs = [self.encoding_context(c) for c in ctxs]
        if len(ctxs) == 1:
            return self.shape_code(ctxs[0])[None]
        ops = stack_diffusion_tensors([c.ops for c in ctxs])
        st = lambda name: torch.stack([getattr(c, name) for c in ctxs])  # noqa: E731
        return self.f(st("x_in"), ops, st("face_areas"), st("face_evecs"), st("evals"))

    def code_jacobians(self, ctx_S: SpectralSourceContext, u: torch.Tensor, z: torch.Tensor,
                       batched: bool = False) -> torch.Tensor:
        """``J = I + h(u, z) - h(u, 0)`` (:class:`~pandas_nb.nn.generator.JacobianGenerator`): exactly
        ``I`` where ``z_j = 0``; a single per-face code runs ``h`` only on its non-zero faces
        (:meth:`~pandas_nb.nn.generator.JacobianGenerator.jacobians_at`)."""
        if batched:
            return self.h(u, z, batched=True)
        return self.h.jacobians_at(u, z) if z.dim() == 2 else self.h(u, z)

    def reconstruct(self, ctx_S: SpectralSourceContext, ctx_Ts: list[SpectralEncodingContext],
                    centroids: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Holistic reconstruction of several targets of one source: ``X (B, n, 3)``, ``J (B, m, 3, 3)``.

        ``u`` is computed once; the codes ``z(T_b) - z(S)`` come from one batched encoder pass over
        S and the targets (:meth:`shape_codes`; targets must share S's connectivity); one solve.
        Non-finite Jacobians give NaN vertices (the training loss's policy, see
        :mod:`pandas_nb.nn.base`).
        """
        u = self.local_features(ctx_S)
        codes = self.shape_codes([ctx_S, *ctx_Ts])
        return self.decode_batch(ctx_S, codes[1:] - codes[:1], u, centroids, nonfinite="nan")
