r"""Inference with a trained PaNDaS: reconstruction, (masked) interpolation, pose mixing, code statistics.

Notation (``docs/design.md``, "The method, in the code's notation", step 6). For a source S with
``n`` vertices and ``m`` faces, a target T and a per-face mask :math:`M \in [0, 1]^m`
(:mod:`pandas_nb.masks`):

.. math::

    u = g(S) \in \mathbb{R}^{m \times l}, \qquad z = z(T) - z(S) \in \mathbb{R}^r, \qquad
    \gamma(t) = \mathrm{decode}_S(u,\; t\, M z), \quad t \in [0, 1],

where face ``j`` receives the code :math:`t M_j z`, so ``gamma(0) = S``, and ``gamma(1)`` with
the full mask is the reconstruction of T. Faces with :math:`M_j = 0` keep the identity Jacobian
(binary masks, the paper); a face with :math:`0 < M_j < 1` gets exactly the Jacobian the whole
shape gets at time :math:`t M_j` (soft masks: the paper's stated future work).

**Precompute, then solve.** ``u``, ``z`` and the generator's reference output ``h(u, 0)`` do
not depend on ``t`` or on the mask: an :class:`Interpolator` computes them once (and the source's
Poisson factorisation is built once, inside the source's
:class:`~pandas_nb.nn.context.SourceContext`), so one frame costs one generator pass and one Poisson
solve, which is what a slider calls. Since the generator is ``J_j = I + h(u_j, z_j) - h(u_j, 0)``
face by face, with ``J_j = I`` exactly where the code is zero, a frame runs ``h`` only on the faces
whose code is non-zero (the masked region) and solves with the factorisation in float64 (numpy, no
autograd). That needs a model whose zero code gives exactly the identity
(``model.identity_at_zero_code``, :mod:`pandas_nb.nn.base`); ``fast=False``, and any other model,
decodes with ``model.decode_batch`` instead (the reference; both agree to float32 round-off, see
the tests).

**Pose to pose.** With a start pose A (``start=``), the frames go from A to the target B, all
decoded on the source's mesh: :math:`\gamma(t) = \mathrm{decode}_S(u,\; z_A + t\, M (z_B - z_A))`
with :math:`z_X = z(X) - z(S)`, i.e. ``(1 - t) z_A + t z_B`` without a mask. A mask acts relative
to A: face ``j`` gets :math:`z_A + t M_j (z_B - z_A)`, so outside the mask the shape stays at A's
decoded pose (not at the source). Decoding on the source rather than on A's mesh keeps the
generator on the source it was trained with.

**Alignment and raw targets.** A target (or start) given as ``(V, F)`` with another connectivity
than the source, or as a point cloud (``F = None``), is prepared with
:meth:`~pandas_nb.nn.model.PaNDaS.prepare_target` (the robust Laplacian for point clouds and
meshes that fail validation) and, with ``align=True`` (the default), moved rigidly into the
frame the model expects before it is encoded (:func:`align_target`), when the model declares
those capabilities (``supports_raw_targets``, ``supports_alignment``). Registered targets (the
source's faces) and ready-made contexts are encoded as given.

**Pose mixing** with targets :math:`T_1..T_k` and masks :math:`M_1..M_k`:
:math:`z^{new}_j = \sum_i M_{i,j} z_i` (optionally divided by ``k``, the paper's normalisation).
:class:`CodeMix` encodes named targets once and mixes them by named regions: the ``mix``
callable of :class:`pandas_nb.viz.PoseMixer`.

**Scans.** A target may have any connectivity: its code is computed by the encoder on its own
mesh (``model.prepare(V_scan, F_scan)``); only the source's connectivity is used for the output.

**Translation.** Where a mask leaves part of the shape untouched (vertices none of whose faces
gets a non-zero code), those vertices keep their source mean, so a local edit does not shift the
rest of the shape; a connected component that the code touches everywhere keeps its source vertex
mean (the ``anchor`` and default conventions of :mod:`pandas_nb.poisson`).

Arrays: inputs may be numpy or torch; outputs are numpy ``float64`` (vertex positions ``(n, 3)``
or ``(K, n, 3)``, Jacobians ``(m, 3, 3)``), codes numpy ``float64`` ``(r,)`` / ``(N, r)``.
Everything runs under ``torch.no_grad()``.

>>> import numpy as np
>>> from pandas_nb.config import PaNDaSConfig
>>> from pandas_nb.nn.model import PaNDaS
>>> from pandas_nb.operators import icosphere
>>> model = PaNDaS(PaNDaSConfig.preset("tiny")).eval()
>>> V, F = icosphere(2)
>>> ip = Interpolator(model, (V, F), (V * [1.2, 1.0, 0.8], F))
>>> frames = ip.frames(np.linspace(0, 1, 5))
>>> frames.shape, bool(np.abs(frames[0] - V).max() < 1e-9)
((5, 162, 3), True)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from .masks import validate_mask, validate_masks
from .mesh import same_connectivity
from .nn.context import EncodingContext, SourceContext
from .poisson import untouched_vertices

__all__ = [
    "as_context",
    "target_context",
    "align_target",
    "reconstruct",
    "Interpolator",
    "interpolate",
    "encode",
    "mix_codes",
    "mix_poses",
    "CodeMix",
    "CodeStats",
]


# --------------------------------------------------------------------------- helpers


def as_context(model, mesh):
    """A mesh as the model's context.

    Args:
        model: a model (:class:`pandas_nb.nn.base.JacobianModel`).
        mesh: a context from the model (returned as is) or a pair ``(V (n, 3), F (m, 3))``.

    Returns:
        ``model.prepare(V, F)`` (cached by the model).
    """
    if isinstance(mesh, EncodingContext):
        return mesh
    if isinstance(mesh, (tuple, list)) and len(mesh) == 2:
        V, F = mesh
        return model.prepare(np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64))
    raise ValueError(
        f"expected a context (SourceContext or EncodingContext, from model.prepare) or a pair (V, F), "
        f"got {type(mesh).__name__}"
    )


def _registered(ctx_S, V, F) -> bool:
    return same_connectivity(F, ctx_S.F, len(V), ctx_S.n_vertices)


def target_context(model, ctx_S, target, align: bool = True, u=None):
    """A target as a context ready to be encoded against the source ``ctx_S``, and its alignment.

    Args:
        model: a model (:class:`pandas_nb.nn.base.JacobianModel`).
        ctx_S: the source's context.
        target: a context (used as given), a pair ``(V, F)`` with the source's faces (a
            registered pose: ``model.prepare``, no alignment), a pair with other faces (a scan,
            possibly non-manifold) or ``(P, None)`` (a point cloud): ``model.prepare_target``
            (point clouds and non-manifold meshes only for a model that ``supports_raw_targets``),
            then :func:`align_target` when ``align``.
        align: align targets of another connectivity rigidly to the source (for a model that
            ``supports_alignment``; other model kinds encode targets as given).
        u: the source's local features, if already computed (used by the alignment).

    Returns:
        ``(ctx_T, alignment)``: the context and the :class:`pandas_nb.align.RigidAlignment` applied
        to it (``None`` when none was).
    """
    if isinstance(target, EncodingContext):
        return target, None
    if not (isinstance(target, (tuple, list)) and len(target) == 2):
        raise ValueError(f"expected a context (from model.prepare), a pair (V, F) or (points, None), "
                         f"got {type(target).__name__}")
    V, F = target
    V = _to_numpy(V)
    F = None if F is None else np.asarray(F, dtype=np.int64)
    if _registered(ctx_S, V, F):
        return model.prepare(V, F), None
    ctx_T = model.prepare_target(V, F)
    if not align or not model.supports_alignment:
        return ctx_T, None
    return align_target(model, ctx_S, ctx_T, u=u)


def align_target(model, ctx_S, ctx_T, u=None, starts: str = "axes", prefer_identity: float = 0.95,
                 max_evaluations: int = 80):
    """Move a target rigidly into the frame in which the model reconstructs it best.

    Two stages (:mod:`pandas_nb.align`): a geometric alignment to the source surface
    (:func:`~pandas_nb.align.rigid_align`: trimmed point-to-plane ICP from the identity and, with
    ``starts="axes"``, from the principal axes), which only gets the frame roughly right when the
    target is in another pose; then :func:`~pandas_nb.align.refine_alignment`, which searches the
    rotation in which the model's own reconstruction of the target fits the target best. The
    refinement starts from the caller's frame (the identity) and, when the geometric alignment
    turned the target by more than 10 degrees and ended more than 10 degrees away from that first
    result, also from the geometric result; the second start wins only with an energy below
    ``prefer_identity`` times the first's.

    Accuracy: a learned model partly follows a rotation of its input (its reconstruction of a
    turned target is itself turned, by part of the angle), so the energy is flat within a few
    degrees and the frame is found only to a few degrees (``benchmarks/bench_generalization.py``,
    numbers in ``docs/measured.md``). The alignment is equivariant, so a target that is already in
    the model's frame lands at the same place (its error goes up by as much); pass ``align=False``
    for such targets.

    Args:
        model, ctx_S: the model and the source's context.
        ctx_T: the target's context (from ``prepare`` or ``prepare_target``).
        u: the source's local features (computed when ``None``).

    Returns:
        ``(ctx_moved, alignment)``: ``model.moved(ctx_T, R, t)`` and the
        :class:`~pandas_nb.align.RigidAlignment` ``x -> R x + t`` (its ``residual`` is the
        refinement's energy, in coordinate units).
    """
    from .align import RotationSearch, refine_alignment, rigid_align

    F_T = ctx_T.F if isinstance(ctx_T, SourceContext) else None  # a raw target: its points only
    with torch.no_grad():
        u = model.local_features(ctx_S) if u is None else u
        zS = model.shape_code(ctx_S)

        def reconstruct(rotations):
            Z = model.shape_codes([model.moved(ctx_T, R) for R in rotations]) - zS
            return _to_numpy(model.decode_batch(ctx_S, Z, u=u)[0])

        search = RotationSearch(max_evaluations=max_evaluations)
        fits = [refine_alignment(ctx_T.V, F_T, reconstruct, ctx_S.F, search=search)]
        if starts == "axes":
            geo = rigid_align(ctx_T.V, F_T, ctx_S.V, ctx_S.F, trim=0.5)
            apart = np.degrees(np.arccos(np.clip((np.trace(geo.rotation @ fits[0].rotation.T) - 1) / 2, -1, 1)))
            if geo.angle_degrees > 10.0 and apart > 10.0:
                fits.append(refine_alignment(ctx_T.V, F_T, reconstruct, ctx_S.F, rotation=geo.rotation, search=search))
        elif starts != "identity":
            raise ValueError(f"align_target: starts must be 'identity' or 'axes', got {starts!r}")
    best = fits[0]
    if len(fits) > 1 and fits[1].residual < prefer_identity * fits[0].residual:
        best = fits[1]
    return model.moved(ctx_T, best.rotation, best.translation), best


def _to_numpy(x) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _check_ts(ts, allow_extrapolation: bool) -> np.ndarray:
    ts = np.asarray(ts, dtype=np.float64)
    if ts.ndim == 0:
        ts = ts[None]
    if ts.ndim != 1 or ts.size == 0:
        raise ValueError(f"ts must be a non-empty 1-D sequence of times, got shape {ts.shape}")
    if not np.all(np.isfinite(ts)):
        raise ValueError("ts holds NaN or infinite times")
    if not allow_extrapolation and (ts.min() < 0 or ts.max() > 1):
        raise ValueError(
            f"interpolation times must lie in [0, 1], got range [{ts.min():.4g}, {ts.max():.4g}] "
            "(pass allow_extrapolation=True to go beyond the source and the target)"
        )
    return ts


# --------------------------------------------------------------------------- reconstruction


def reconstruct(model, ctx_S, ctx_T) -> np.ndarray:
    """The source deformed by the full code of the target: ``model.forward(ctx_S, ctx_T)``.

    Args:
        model: PaNDaS model.
        ctx_S: source ``SourceContext`` or ``(V, F)``.
        ctx_T: target context or ``(V, F)`` (any connectivity).

    Returns:
        ``(n, 3) float64`` vertices on the source's connectivity.
    """
    ctx_S, ctx_T = as_context(model, ctx_S), as_context(model, ctx_T)
    with torch.no_grad():
        return _to_numpy(model.forward(ctx_S, ctx_T))


# --------------------------------------------------------------------------- interpolation


class Interpolator:
    """Precomputed interpolation from a source towards a target (or any code).

    ``u = g(S)`` and the code are computed once at construction; :meth:`frame` then costs one
    generator pass and one Poisson solve with the source's cached factorisation.

    Args:
        model: PaNDaS model (put it in ``eval()`` mode).
        source: source ``SourceContext`` or ``(V, F)``.
        target: target context or ``(V, F)``, any connectivity (scans are encoded on their
            own mesh), or ``(points, None)`` (a point cloud); see :func:`target_context`. Give
            either ``target`` or ``code``.
        code: a code instead of a target: ``(r,)`` (e.g. from :class:`CodeStats`) or ``(m, r)`` per
            face (e.g. from :func:`mix_codes`).
        mask: default ``(m,)`` per-face mask in ``[0, 1]`` (``None``: all ones).
        allow_extrapolation: accept times outside ``[0, 1]``.
        fast: cache ``h(u, 0)``, run the generator only on faces with a non-zero code
            (:meth:`~pandas_nb.nn.generator.JacobianGenerator.jacobians_at`) and solve in numpy (see
            the module docstring); ``False`` calls ``model.decode_batch`` (also used for a model
            without ``identity_at_zero_code``, :mod:`pandas_nb.nn.base`).
        start: a start pose A (same kinds as ``target``): the frames then go from A to the target,
            with the code ``z_A + t M (z - z_A)`` (see the module docstring). ``None``: from the
            source (``z_A = 0``).
        align: move a target or start of another connectivity (or a point cloud) rigidly into the
            model's frame before encoding it (:func:`align_target`).

    Attributes:
        ctx_S: the source's context; ctx_T: the target's (``None`` when built from a code);
        ctx_A: the start's (``None`` without one); u: ``(m, l)`` tensor; z: ``(r,)`` or ``(m, r)``
        tensor code of the target; z_start: ``(r,)`` tensor code of the start, or ``None``;
        mask: ``(m,) float64`` default mask or ``None``; alignment, start_alignment: the
        :class:`pandas_nb.align.RigidAlignment` applied to the target and to the start (``None``
        when none was).
    """

    def __init__(self, model, source, target=None, *, code=None, mask=None, allow_extrapolation: bool = False,
                 fast: bool = True, start=None, align: bool = True):
        if (target is None) == (code is None):
            raise ValueError("Interpolator: give exactly one of target and code")
        self.model = model
        self.ctx_S = as_context(model, source)
        self.allow_extrapolation = bool(allow_extrapolation)
        dtype, device = model.dtype, model.device
        m = self.ctx_S.n_faces
        r = model.config.arch.code_dim
        self.alignment = self.start_alignment = None
        self.ctx_A = self.z_start = None
        with torch.no_grad():
            self.u = model.local_features(self.ctx_S)
            if target is not None:
                self.ctx_T, self.alignment = target_context(model, self.ctx_S, target, align, self.u)
                z = model.code(self.ctx_S, self.ctx_T)
            else:
                self.ctx_T = None
                z = torch.as_tensor(_to_numpy(code), dtype=dtype, device=device)
            if start is not None:
                self.ctx_A, self.start_alignment = target_context(model, self.ctx_S, start, align, self.u)
                self.z_start = model.code(self.ctx_S, self.ctx_A).to(dtype=dtype, device=device)
        if not (z.shape == (r,) or z.shape == (m, r)):
            raise ValueError(f"Interpolator: code must have shape ({r},) or ({m}, {r}), got {tuple(z.shape)}")
        if not torch.isfinite(z).all():
            raise ValueError("Interpolator: the code holds NaN or infinite values")
        self.z = z.to(dtype=dtype, device=device)
        self.mask = mask
        self.fast = bool(fast) and model.identity_at_zero_code
        if self.fast:
            with torch.no_grad():
                self._h0 = model.h.reference(self.u)  # (m, 9): h(u_j, 0), subtracted in every frame

    @property
    def mask(self) -> np.ndarray | None:
        """Default ``(m,) float64`` mask of :meth:`frame` and :meth:`frames` (``None``: all ones);
        assigning validates it."""
        return self._mask

    @mask.setter
    def mask(self, mask) -> None:
        self._mask = None if mask is None else validate_mask(mask, self.n_faces)
        self._mask_t = None if mask is None else torch.as_tensor(self._mask, dtype=self.z.dtype, device=self.z.device)

    @property
    def n_vertices(self) -> int:
        return self.ctx_S.n_vertices

    @property
    def n_faces(self) -> int:
        return self.ctx_S.n_faces

    def _mask_tensor(self, mask):
        if mask is None:
            return self._mask_t
        return torch.as_tensor(validate_mask(mask, self.n_faces), dtype=self.z.dtype, device=self.z.device)

    def code_at(self, t: float, mask=None) -> torch.Tensor:
        """The code fed to the generator at time ``t``: ``t * z`` ``(r,)``, or ``t * M[:, None] * z``
        ``(m, r)`` with a mask (``mask=None`` uses the default mask); with a start,
        ``z_A + t * (z - z_A)`` and ``z_A + t * M[:, None] * (z - z_A)``."""
        t = float(_check_ts(t, self.allow_extrapolation)[0])
        M = self._mask_tensor(mask)
        d = self.z if self.z_start is None else self.z - self.z_start
        z = d * t
        if M is not None:
            z = M[:, None] * (z if z.dim() == 2 else z[None, :])
        return z if self.z_start is None else self.z_start + z

    def _decode(self, Z: torch.Tensor):
        """Vertices and Jacobians for codes ``Z`` (B, r) or (B, m, r): numpy (B, n, 3), (B, m, 3, 3).

        Translation: the vertices that no face with a non-zero code touches keep their source
        mean (per connected component; see the module docstring)."""
        if Z.dim() == 3:
            anchor = untouched_vertices(self.ctx_S.F, _to_numpy((Z != 0).any(dim=-1)), self.n_vertices)
        else:
            anchor = None  # one code on every face: every face is touched (or none, when z = 0)
        if not self.fast:
            X, J = self.model.decode_batch(self.ctx_S, Z, u=self.u, anchor=anchor)
            return _to_numpy(X), _to_numpy(J)
        if Z.dim() == 2:
            Z = Z[:, None, :].expand(Z.shape[0], self.n_faces, Z.shape[-1])
        J = _to_numpy(self.model.h.jacobians_at(self.u, Z, h0=self._h0))
        if not np.all(np.isfinite(J)):
            raise ValueError("the generator returned NaN/inf Jacobians (a code far outside the training range?)")
        return self.ctx_S.solver.solve(J, anchor=anchor), J

    def frame(self, t: float, mask=None, return_jacobians: bool = False):
        """One frame ``gamma(t)``.

        Args:
            t: time, in ``[0, 1]`` unless ``allow_extrapolation``.
            mask: ``(m,)`` per-face mask for this frame; ``None`` uses the default one.
            return_jacobians: also return the generator's Jacobians.

        Returns:
            ``X (n, 3) float64`` and, if asked, ``J (m, 3, 3) float64``.
        """
        with torch.no_grad():
            X, J = self._decode(self.code_at(t, mask)[None])
        return (X[0], J[0]) if return_jacobians else X[0]

    def frames(self, ts, mask=None, batch_size: int = 8, progress: bool = False) -> np.ndarray:
        """Frames for several times, decoded in batches (one multi-RHS solve per batch).

        Args:
            ts: ``(K,)`` times.
            mask: ``(m,)`` mask (``None``: the default one).
            batch_size: frames per generator pass and solve.
            progress: show a tqdm bar.

        Returns:
            ``(K, n, 3) float64``.
        """
        ts = _check_ts(ts, self.allow_extrapolation)
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        M = self._mask_tensor(mask)
        out = np.empty((len(ts), self.n_vertices, 3))
        starts = range(0, len(ts), batch_size)
        if progress:
            from tqdm.auto import tqdm

            starts = tqdm(starts, desc="frames", unit="batch")
        d = self.z if self.z_start is None else self.z - self.z_start
        with torch.no_grad():
            for s in starts:
                tb = torch.as_tensor(ts[s:s + batch_size], dtype=self.z.dtype, device=self.z.device)
                z = d if d.dim() == 2 else d[None, :]
                Z = tb[:, None, None] * z[None]  # (B, 1 or m, r)
                if M is not None:
                    Z = Z * M[None, :, None]
                elif d.dim() == 1:
                    Z = Z[:, 0, :]  # (B, r): one code per frame
                if self.z_start is not None:
                    Z = self.z_start + Z
                out[s:s + len(tb)] = self._decode(Z)[0]
        return out

    def decode(self, code, mask=None) -> np.ndarray:
        """Decode another code with this source's precomputed ``u``.

        Args:
            code: ``(r,)`` or ``(m, r)``.
            mask: optional ``(m,)`` mask multiplying the code.

        Returns:
            ``(n, 3) float64``.
        """
        r = self.model.config.arch.code_dim
        z = torch.as_tensor(_to_numpy(code), dtype=self.z.dtype, device=self.z.device)
        if not (z.shape == (r,) or z.shape == (self.n_faces, r)):
            raise ValueError(f"code must have shape ({r},) or ({self.n_faces}, {r}), got {tuple(z.shape)}")
        if mask is not None:
            M = torch.as_tensor(validate_mask(mask, self.n_faces), dtype=z.dtype, device=z.device)
            z = M[:, None] * (z if z.dim() == 2 else z[None])
        with torch.no_grad():
            return self._decode(z[None])[0][0]


def interpolate(model, ctx_S, ctx_T, ts, mask=None, batch_size: int = 8, progress: bool = False, start=None,
                align: bool = True) -> np.ndarray:
    """``gamma(t) = decode(u, t * M * z)`` for each ``t`` in ``ts`` (``z_A + t M (z - z_A)`` with a start).

    Args:
        model: PaNDaS model.
        ctx_S: source ``SourceContext`` or ``(V, F)``.
        ctx_T: target context or ``(V, F)`` (any connectivity) or ``(points, None)``.
        ts: ``(K,)`` times in ``[0, 1]``.
        mask: ``(m,)`` per-face mask in ``[0, 1]`` (binary, or soft); ``None`` for the whole shape.
        start: optional start pose A (see :class:`Interpolator`).
        align: align targets of another connectivity (see :func:`target_context`).

    Returns:
        ``(K, n, 3) float64`` frames on the source's connectivity.
    """
    return Interpolator(model, ctx_S, ctx_T, mask=mask, start=start, align=align).frames(
        ts, batch_size=batch_size, progress=progress)


# --------------------------------------------------------------------------- codes


def encode(model, ctx_S, targets, progress: bool = False, align: bool = False) -> np.ndarray:
    """Codes ``z_i = z(T_i) - z(S)`` of several targets.

    Args:
        model: PaNDaS model.
        ctx_S: source ``SourceContext`` or ``(V, F)``.
        targets: sequence of contexts, ``(V, F)`` (any connectivity) or ``(points, None)``
            (see :func:`target_context`), or an ``(N, n, 3)`` array of poses on the source's faces.
        progress: show a tqdm bar.
        align: align targets of another connectivity to the source first (:func:`align_target`).

    Returns:
        ``(N, r) float64``.
    """
    ctx_S = as_context(model, ctx_S)
    if isinstance(targets, np.ndarray):
        if targets.ndim != 3 or targets.shape[1:] != (ctx_S.n_vertices, 3):
            raise ValueError(
                f"a pose array must have shape (N, {ctx_S.n_vertices}, 3), got {targets.shape}"
            )
        targets = [(X, ctx_S.F) for X in targets]
    targets = list(targets)
    if not targets:
        raise ValueError("targets is empty")
    if progress:
        from tqdm.auto import tqdm

        targets = tqdm(targets, desc="encode", unit="shape")
    with torch.no_grad():
        zS = model.shape_code(ctx_S)
        u = model.local_features(ctx_S) if align else None
        codes = [model.shape_code(target_context(model, ctx_S, T, align, u)[0]) - zS for T in targets]
    return _to_numpy(torch.stack(codes))


def mix_codes(codes, masks, normalize: bool = False) -> np.ndarray:
    """Per-face mixed code ``z_new[j] = sum_i M[i, j] z_i`` (divided by ``k`` if ``normalize``).

    Args:
        codes: ``(k, r)`` codes of the k targets.
        masks: ``(k, m)`` masks (one per target, values in ``[0, 1]``).
        normalize: the paper's ``1/k`` normalisation.

    Returns:
        ``(m, r) float64``.

    >>> mix_codes(np.array([[1.0, 0.0], [0.0, 2.0]]), np.array([[1.0, 0.0], [0.0, 1.0]]))
    array([[1., 0.],
           [0., 2.]])
    """
    codes = _to_numpy(codes)
    if codes.ndim != 2 or codes.shape[0] == 0:
        raise ValueError(f"codes must have shape (k, r), got {codes.shape}")
    if not np.all(np.isfinite(codes)):
        raise ValueError("codes hold NaN or infinite values")
    k = codes.shape[0]
    try:
        M = _to_numpy(masks)
    except ValueError as err:  # ragged lists
        raise ValueError(f"masks must be k masks of the same length m: {err}") from err
    if M.ndim != 2:
        raise ValueError(f"masks must have shape (k, m), got {M.shape}")
    M = validate_masks(M, M.shape[1], n_masks=k)
    out = M.T @ codes
    return out / k if normalize else out


def mix_poses(model, ctx_S, targets, masks, normalize: bool = False, t: float = 1.0) -> np.ndarray:
    """Mix several poses region by region: decode ``t * sum_i M_i z_i`` on the source.

    Args:
        model: PaNDaS model.
        ctx_S: source ``SourceContext`` or ``(V, F)``.
        targets: k targets (contexts or ``(V, F)``, any connectivity).
        masks: ``(k, m)`` masks, ``masks[i]`` says where target i applies.
        normalize: divide the mixed code by ``k`` (the paper's normalisation).
        t: time along the mixed code (1 = the mixed pose).

    Returns:
        ``(n, 3) float64``.
    """
    ctx_S = as_context(model, ctx_S)
    targets = list(targets)
    if not targets:
        raise ValueError("mix_poses: give at least one target")
    masks = validate_masks(masks, ctx_S.n_faces, n_masks=len(targets))
    Z = mix_codes(encode(model, ctx_S, targets), masks, normalize=normalize)
    return Interpolator(model, ctx_S, code=Z).frame(t)


class CodeMix:
    """Callable ``dict region -> target name | None  ->  (n, 3)``: pose mixing with the model's codes.

    Every target is encoded once, ``z_i = z(T_i) - z(S)``. An assignment gives target ``i`` the
    summed mask of the regions assigned to it, ``W_i = sum_{r -> i} M_r``; the per-face code
    ``sum_i W_i z_i`` (:func:`mix_codes`, divided by the number of assigned targets with
    ``normalize``) is decoded on the source with its precomputed ``u``. A region assigned ``None``
    keeps the source (zero code, identity Jacobians on faces no other region covers). This is the
    learned counterpart of :class:`pandas_nb.baselines.JacobianMix` and what
    :class:`pandas_nb.viz.PoseMixer` calls.

    Args:
        model: PaNDaS model (``eval()`` mode).
        source: source ``SourceContext`` or ``(V, F)``.
        targets: dict name -> context, ``(V, F)`` (any connectivity) or ``(n, 3)`` vertices
            on the source's faces.
        regions: dict region name -> ``(m,)`` per-face or ``(n,)`` per-vertex mask in ``[0, 1]``
            (:func:`pandas_nb.masks.mask_from_array`).
        normalize: the paper's ``1/k`` normalisation.

    Attributes:
        codes: dict target name -> ``(r,) float64`` code; regions: dict region -> ``(m,)`` face mask;
        interpolator: the :class:`Interpolator` that decodes (source features and factorisation).
    """

    def __init__(self, model, source, targets, regions, normalize: bool = False):
        from .masks import mask_from_array

        targets, regions = dict(targets), dict(regions)
        if not targets or not regions:
            raise ValueError("CodeMix needs at least one target and one region")
        self.interpolator = Interpolator(model, source, code=np.zeros(model.config.arch.code_dim))
        ctx = self.interpolator.ctx_S
        meshes = []
        for name, T in targets.items():
            if isinstance(T, (np.ndarray, torch.Tensor)):
                X = _to_numpy(T)
                if X.shape != (ctx.n_vertices, 3):
                    raise ValueError(f"target {name!r}: an array target must be ({ctx.n_vertices}, 3) vertices "
                                     f"on the source's faces, got {X.shape}")
                T = (X, ctx.F)
            meshes.append(T)
        self.codes = dict(zip(targets, encode(model, ctx, meshes)))
        self.regions = {}
        for r, mask in regions.items():
            try:
                self.regions[r] = mask_from_array(mask, ctx.F, ctx.n_vertices)
            except ValueError as err:
                raise ValueError(f"region {r!r}: {err}") from err
        self.normalize = bool(normalize)

    @property
    def target_names(self) -> list:
        """Names of the targets."""
        return list(self.codes)

    def weights(self, assignment) -> dict:
        """dict target -> ``(m,)`` summed mask of the regions assigned to it (``None`` skipped)."""
        out = {}
        for r, t in dict(assignment).items():
            if r not in self.regions:
                raise ValueError(f"unknown region {r!r}; regions are {list(self.regions)}")
            if t is None:
                continue
            if t not in self.codes:
                raise ValueError(f"unknown target {t!r}; targets are {self.target_names}")
            out[t] = out.get(t, 0.0) + self.regions[r]
        return out

    def code(self, assignment) -> np.ndarray:
        """``(m, r)`` per-face mixed code of ``assignment`` (zeros when every region keeps the source).

        Overlapping regions assigned to one target add up; the sum is clipped to 1 per face, so a
        mask stays in ``[0, 1]``."""
        w = self.weights(assignment)
        m, r = self.interpolator.n_faces, self.interpolator.model.config.arch.code_dim
        if not w:
            return np.zeros((m, r))
        names = list(w)
        masks = np.clip(np.stack([w[t] for t in names]), 0.0, 1.0)
        return mix_codes(np.stack([self.codes[t] for t in names]), masks, normalize=self.normalize)

    def __call__(self, assignment) -> np.ndarray:
        """``(n, 3) float64`` the source decoded with :meth:`code` of ``assignment``."""
        return self.interpolator.decode(self.code(assignment))


@dataclass(frozen=True)
class CodeStats:
    """Mean and principal directions of a collection of codes.

    Attributes:
        mean: ``(r,)`` mean code.
        directions: ``(k, r)`` orthonormal principal directions (rows), by decreasing variance;
            sign fixed so that each row's largest-magnitude entry is positive.
        stddevs: ``(k,)`` standard deviation of the codes along each direction (``N - 1``
            normalisation).
        explained_variance_ratio: ``(k,)`` share of the total variance along each direction.
    """

    mean: np.ndarray
    directions: np.ndarray
    stddevs: np.ndarray
    explained_variance_ratio: np.ndarray

    @classmethod
    def fit(cls, codes, n_components: int | None = None) -> "CodeStats":
        """PCA of ``codes (N, r)`` (N >= 2); ``n_components`` defaults to ``min(N - 1, r)``."""
        Z = _to_numpy(codes)
        if Z.ndim != 2 or Z.shape[0] < 2:
            raise ValueError(f"codes must have shape (N, r) with N >= 2, got {Z.shape}")
        if not np.all(np.isfinite(Z)):
            raise ValueError("codes hold NaN or infinite values")
        N, r = Z.shape
        kmax = min(N - 1, r)
        k = kmax if n_components is None else int(n_components)
        if not 1 <= k <= kmax:
            raise ValueError(f"n_components must be in [1, {kmax}] for {N} codes of size {r}, got {n_components}")
        mean = Z.mean(axis=0)
        _, s, Vt = np.linalg.svd(Z - mean, full_matrices=False)
        var = s**2 / (N - 1)
        dirs = Vt[:k].copy()
        big = np.argmax(np.abs(dirs), axis=1)
        dirs *= np.sign(dirs[np.arange(k), big])[:, None]
        total = var.sum()
        ratio = var[:k] / total if total > 0 else np.zeros(k)
        return cls(mean=mean, directions=dirs, stddevs=np.sqrt(var[:k]), explained_variance_ratio=ratio)

    @property
    def n_components(self) -> int:
        return self.directions.shape[0]

    def project(self, codes) -> np.ndarray:
        """Coordinates ``(N, k)`` of ``codes (N, r)`` (or ``(r,)`` -> ``(k,)``) on the directions."""
        Z = _to_numpy(codes)
        if Z.shape[-1] != self.mean.shape[0]:
            raise ValueError(f"codes must end with dimension {self.mean.shape[0]}, got {Z.shape}")
        return (Z - self.mean) @ self.directions.T

    def along(self, direction: int, sigmas: Sequence[float]) -> np.ndarray:
        """Codes ``mean + s * stddev[d] * directions[d]`` for each ``s`` in ``sigmas``: ``(len(sigmas), r)``."""
        d = int(direction)
        if not 0 <= d < self.n_components:
            raise ValueError(f"direction must be in [0, {self.n_components - 1}], got {direction}")
        s = np.asarray(sigmas, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(s)):
            raise ValueError("sigmas hold NaN or infinite values")
        return self.mean + (s * self.stddevs[d])[:, None] * self.directions[d]

    def sample(self, n: int, rng, n_components: int | None = None) -> np.ndarray:
        """``n`` codes from the Gaussian of the first ``n_components`` directions: ``(n, r)``.

        Args:
            n: number of codes.
            rng: ``numpy.random.Generator`` or an int seed.
            n_components: directions used (default all).
        """
        if int(n) < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        k = self.n_components if n_components is None else int(n_components)
        if not 1 <= k <= self.n_components:
            raise ValueError(f"n_components must be in [1, {self.n_components}], got {n_components}")
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        eps = rng.standard_normal((int(n), k))
        return self.mean + (eps * self.stddevs[:k]) @ self.directions[:k]
