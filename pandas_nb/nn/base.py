r"""The interface every model kind has: :class:`JacobianModel`.

A model maps a source S and a code ``z`` to per-face Jacobians ``J (m, 3, 3)`` and solves the
Poisson problem of S for the vertices ``X (n, 3)``. What differs between kinds is how the code
and the Jacobians are computed; what they share lives here:

* the configuration (``config``, a :class:`pandas_nb.config.ComposedConfig` with at least the
  ``arch`` and ``loss`` parts) and the dtype and device of the weights (:attr:`dtype`,
  :attr:`device`);
* the in-memory cache of contexts (:class:`~pandas_nb.nn.context.ContextCache`, emptied by
  :meth:`clear_cache` and when the model moves to another dtype or device);
* the code ``z = z(T) - z(S)`` (:meth:`code`, exactly zero when T is S), the decode with its
  shape checks and its error policy (:meth:`decode`, :meth:`decode_batch`), and ``forward``;
* declared capabilities, class attributes that callers read instead of probing for methods:

  ``has_global_code``
      the code is one vector per shape (``shape_code``, ``shape_codes``), so codes can be
      masked, mixed and encoded from meshes of any connectivity (training's scan-like encodings).
  ``supports_raw_targets``
      :meth:`prepare_target` encodes point clouds and meshes that fail validation (otherwise it
      takes meshes only, through :meth:`prepare`).
  ``supports_alignment``
      the model can move a context rigidly (``moved``), which
      :func:`pandas_nb.interpolate.align_target` needs to align a target of another connectivity.
  ``identity_at_zero_code``
      a face whose code is exactly zero gets exactly the identity Jacobian, and the generator
      ``h`` has ``reference(u)`` and ``jacobians_at(u, Z, h0=...)``, so a masked frame runs ``h``
      on the masked faces only (:class:`pandas_nb.interpolate.Interpolator`'s fast path).

A kind implements :meth:`prepare`, :meth:`local_features`, :meth:`shape_code`,
:meth:`shape_codes`, :meth:`code_jacobians` and :meth:`reconstruct`, and registers in
:data:`pandas_nb.checkpoint.MODEL_KINDS`.

Error policy: :meth:`decode` and :meth:`decode_batch` raise ``ValueError`` when the generator
returns NaN or infinite Jacobians (as the Interpolator does); :meth:`reconstruct`, what training
and its validation call, returns NaN vertices instead, so that a diverging run stops at the
non-finite loss, on every process of a distributed run at the same step.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import numpy as np
import torch
import torch.nn as nn

from ..cache import content_key
from .context import ContextCache, EncodingContext, SourceContext

__all__ = ["JacobianModel", "NONFINITE_POLICIES"]

#: what :meth:`JacobianModel.decode_batch` does with NaN or infinite Jacobians
NONFINITE_POLICIES = ("raise", "nan")


class JacobianModel(nn.Module, metaclass=abc.ABCMeta):
    """Base class of the model kinds (see the module docstring): ``Kind(config, max_cached_contexts=4096)``."""

    has_global_code: ClassVar[bool] = True
    supports_raw_targets: ClassVar[bool] = False
    supports_alignment: ClassVar[bool] = False
    identity_at_zero_code: ClassVar[bool] = False

    def __init__(self, config, max_cached_contexts: int = 4096):
        super().__init__()
        self.config = config
        self.max_cached_contexts = int(max_cached_contexts)
        self._contexts = ContextCache()

    # ------------------------------------------------------------------ weights and contexts

    @property
    def dtype(self) -> torch.dtype:
        """Float dtype of the weights (the networks' dtype)."""
        return next(self.parameters()).dtype

    @property
    def device(self) -> torch.device:
        """Device of the weights."""
        return next(self.parameters()).device

    def _apply(self, fn, *args, **kwargs):  # .to()/.double() etc.: contexts hold old-device tensors
        self._contexts = ContextCache()
        return super()._apply(fn, *args, **kwargs)

    def clear_cache(self) -> None:
        """Forget the in-memory contexts."""
        self._contexts.clear()

    def compile_for_training(self) -> None:
        """Run the Jacobian generator through ``torch.compile`` while gradients are on (training
        steps; inference stays eager): :attr:`pandas_nb.config.TrainConfig.compile`."""
        from .generator import JacobianGenerator

        for module in self.modules():
            if isinstance(module, JacobianGenerator):
                module.compile_for_training()

    def _context_key(self, kind: str, V: np.ndarray, F: np.ndarray, **params) -> str:
        """Content key of a context: the arrays, the model's dtype, device and length unit, ``params``."""
        return content_key(kind, V, F, dtype=str(self.dtype), device=str(self.device),
                           coord_scale=self.config.arch.coord_scale, **params)

    def _cached_context(self, key: str, build) -> EncodingContext:
        """The cached context of ``key``, or ``build()`` stored under it."""
        hit = self._contexts.get(key)
        if hit is not None:
            return hit
        return self._contexts.put(key, build(), self.max_cached_contexts)

    def _tensor(self, a, dtype: torch.dtype | None = None) -> torch.Tensor:
        """``a`` as a new tensor on the model's device, in ``dtype`` (default: the model's)."""
        return torch.tensor(np.asarray(a), dtype=self.dtype if dtype is None else dtype, device=self.device)

    def _network_input(self, V: np.ndarray, centroid: np.ndarray) -> torch.Tensor:
        """(n, 3) ``x_in`` in the model dtype: ``(V - centroid) / coord_scale``."""
        return self._tensor((V - centroid) / self.config.arch.coord_scale)

    @abc.abstractmethod
    def prepare(self, V, F, cache_dir=None) -> SourceContext:
        """The :class:`~pandas_nb.nn.context.SourceContext` of the mesh ``V (n, 3)``, ``F (m, 3)``
        (cached in memory by content)."""

    def prepare_target(self, V, F=None, cache_dir=None) -> EncodingContext:
        """The context of a target, which is only encoded. This default takes meshes only
        (``supports_raw_targets`` is False) and returns :meth:`prepare`'s context."""
        if F is None or len(F) == 0:
            raise ValueError(f"{type(self).__name__} cannot encode a point cloud (supports_raw_targets is False); "
                             "give the target's faces")
        return self.prepare(V, F, cache_dir=cache_dir)

    # ------------------------------------------------------------------ codes

    @abc.abstractmethod
    def local_features(self, ctx: SourceContext) -> torch.Tensor:
        """(m, c) per-face features of the source that the generator reads."""

    @abc.abstractmethod
    def shape_code(self, ctx: EncodingContext) -> torch.Tensor:
        """(code_dim,) code of one shape."""

    @abc.abstractmethod
    def shape_codes(self, ctxs: list) -> torch.Tensor:
        """(B, code_dim) :meth:`shape_code` of B shapes in one batched pass where possible."""

    def code(self, ctx_S: SourceContext, ctx_T: EncodingContext) -> torch.Tensor:
        """``z = z(T) - z(S)``: (code_dim,); exactly zero when T is S."""
        if ctx_T.key == ctx_S.key:
            return torch.zeros(self.config.arch.code_dim, dtype=self.dtype, device=self.device)
        z_S = self.shape_code(ctx_S)  # first: a source defines the coarse mesh of its connectivity
        return self.shape_code(ctx_T) - z_S

    # ------------------------------------------------------------------ decoding

    @abc.abstractmethod
    def code_jacobians(self, ctx_S: SourceContext, u: torch.Tensor, z: torch.Tensor,
                       batched: bool = False) -> torch.Tensor:
        """Jacobians of the codes ``z`` (model dtype and device) on the source, before the solve.

        ``z``: (r,) or per face (m, r), or with ``batched`` (B, r) or (B, m, r); returns (m, 3, 3)
        or (B, m, 3, 3).
        """

    @abc.abstractmethod
    def reconstruct(self, ctx_S: SourceContext, ctx_Ts: list, centroids: torch.Tensor | None = None
                    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Reconstruction of several targets of one source, what training calls:
        ``X (B, n, 3)`` float64 and ``J (B, m, 3, 3)`` (NaN vertices for non-finite Jacobians)."""

    def _source(self, ctx, where: str) -> SourceContext:
        if not isinstance(ctx, SourceContext):
            raise ValueError(f"{where}: this context is a raw target (a point cloud or a non-manifold mesh): it can "
                             "be encoded but not deformed; a source needs a clean manifold mesh (see "
                             "pandas_nb.mesh.validate_mesh)")
        return ctx

    def _solve(self, ctx_S: SourceContext, J: torch.Tensor, centroids=None, anchor=None,
               nonfinite: str = "raise") -> torch.Tensor:
        """The Poisson solve of ``J`` ((m, 3, 3) or (B, m, 3, 3)) on the source, float64, with the
        error policy ``nonfinite`` (:data:`NONFINITE_POLICIES`) for NaN or infinite Jacobians."""
        if nonfinite not in NONFINITE_POLICIES:
            raise ValueError(f"nonfinite must be one of {NONFINITE_POLICIES}, got {nonfinite!r}")
        if not torch.isfinite(J).all():
            if nonfinite == "raise":
                raise ValueError("the generator returned NaN/inf Jacobians (a code far outside the training range?)")
            return torch.full((*J.shape[:-3], ctx_S.n_vertices, 3), float("nan"), dtype=torch.float64,
                              device=J.device)
        return ctx_S.solver.solve_torch(J.to(torch.float64), centroids, anchor=anchor)

    def decode(self, ctx_S: SourceContext, z: torch.Tensor, u: torch.Tensor | None = None,
               centroids: torch.Tensor | None = None, anchor=None) -> tuple[torch.Tensor, torch.Tensor]:
        """Deform the source by the code ``z``.

        Args:
            ctx_S: the source's context.
            z: (code_dim,) one code for every face, or (m, code_dim) a per-face code
                (e.g. ``mask[:, None] * z``).
            u: (m, c) precomputed :meth:`local_features` (computed when ``None``).
            centroids: (C, 3) vertex mean of each connected component of the result (default: the
                source's, see :mod:`pandas_nb.poisson`).
            anchor: optional (n,) boolean vertices whose mean keeps its source position (a local
                edit, see :meth:`pandas_nb.poisson.PoissonSolver.solve`).

        Returns:
            X: (n, 3) float64 vertices; J: (m, 3, 3) Jacobians in the model's dtype.

        Raises:
            ValueError: a code of another shape, a raw target as the source, or NaN/inf Jacobians.
        """
        ctx_S = self._source(ctx_S, "decode")
        r, m = self.config.arch.code_dim, ctx_S.n_faces
        if z.dim() == 2 and z.shape[0] != m:
            raise ValueError(f"decode: a per-face code must be ({m}, {r}), got {tuple(z.shape)} "
                             "(use decode_batch for a batch of codes)")
        if z.dim() not in (1, 2):
            raise ValueError(f"decode: z must be ({r},) or ({m}, {r}), got {tuple(z.shape)}")
        u = self.local_features(ctx_S) if u is None else u
        J = self.code_jacobians(ctx_S, u, z.to(device=self.device, dtype=self.dtype))
        return self._solve(ctx_S, J, centroids, anchor), J

    def decode_batch(self, ctx_S: SourceContext, Z: torch.Tensor, u: torch.Tensor | None = None,
                     centroids: torch.Tensor | None = None, anchor=None,
                     nonfinite: str = "raise") -> tuple[torch.Tensor, torch.Tensor]:
        """Batched :meth:`decode`: ``Z`` (B, r) or (B, m, r); centroids (C, 3) or (B, C, 3);
        anchor (n,) or (B, n).

        Returns X (B, n, 3) float64 and J (B, m, 3, 3); one factorisation, one multi-RHS solve.
        ``nonfinite``: ``"raise"`` (``ValueError`` for NaN/inf Jacobians) or ``"nan"`` (NaN
        vertices, what a training loss wants).
        """
        ctx_S = self._source(ctx_S, "decode_batch")
        u = self.local_features(ctx_S) if u is None else u
        J = self.code_jacobians(ctx_S, u, Z.to(device=self.device, dtype=self.dtype), batched=True)
        return self._solve(ctx_S, J, centroids, anchor, nonfinite), J

    def forward(self, ctx_S: SourceContext, ctx_T: EncodingContext, centroids: torch.Tensor | None = None) -> torch.Tensor:
        """``X (n, 3)``: the source deformed by the code of the target (translation: see :meth:`decode`)."""
        return self.decode(ctx_S, self.code(ctx_S, ctx_T), centroids=centroids)[0]
