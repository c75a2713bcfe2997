r"""The PaNDaS training loss and the reconstruction metric.

.. math:: \mathcal L = \frac{1}{3n}\sum_i \Big\|\frac{X_i - T_i}{s}\Big\|^2
          + \lambda_n \frac1m \sum_j \big(1 - n_j(T)\cdot n_j(J)\big),
          \qquad n_j(J) = \frac{(J_j e^1_j) \times (J_j e^2_j)}{\|(J_j e^1_j) \times (J_j e^2_j)\|}

with ``e^1_j = v_1 - v_0`` and ``e^2_j = v_2 - v_0`` the edges of face ``j`` of the **source**
(tangent to it) and ``s`` the length unit (``config.arch.coord_scale``; 1 gives the paper's loss
on raw coordinates). ``n_j(J)`` is the normal of face ``j`` after the deformation the Jacobian
describes; it does not depend on the Poisson solve, so the normal term reaches the generator
directly.

**lambda_n in the paper's units.** The paper's loss is written on raw coordinates,
``MSE(X, T) + lambda * mean_j (1 - n_j(T) . n_j(J))``. Here the vertex term is divided by
``s^2`` (``s = coord_scale``, which training sets to the source's bounding-box diagonal) and
averaged over vertices *and* coordinates (``1/(3n)``). Multiplying the loss by ``s^2`` gives
``(1/(3n)) sum_i |X_i - T_i|^2 + (lambda_n s^2) * normal``, so

.. math:: \lambda_{\text{paper}} = \lambda_n\, s^2 \quad \text{(MSE as the mean over coordinates, torch's ``mse_loss``)},
          \qquad \lambda_{\text{paper}} = 3\, \lambda_n\, s^2 \quad \text{(MSE as the mean squared distance)}.

The normal term is unitless, so only the vertex term's normalisation moves the weight. For the
data_synth hand (``s = 1.389``, ``s^2 = 1.93``) the ``cpu-fast`` setting ``lambda_n = 1e-4``
is ``1.9e-4`` in the paper's units (``5.8e-4`` with the distance convention), about 19 (58)
times the authors' ``1e-5``; the authors' ``1e-5`` on this hand would be ``lambda_n = 5.2e-6``
(``1.7e-6``). In general the authors' weighting is ``lambda_n = 1e-5 / s^2`` (or
``1e-5 / (3 s^2)``), which depends on the size of their meshes: the same ``1e-5`` means a 4 times
stronger normal term on a mesh half as large.

Optional Jacobian term (not in the paper; NJF uses one): ``lambda_j * mean_j ||(J_j - J_j(T)) P_j||_F^2 / 9``
with ``J(T)`` the exact Jacobians of the map S -> T and ``P_j = I - n_j n_j^T`` the projector on
the tangent plane of source face j (only the tangent action of J changes the Poisson solution; the
identity at zero code and ``J(T)`` agree there). It is a per-face, well-conditioned signal that
speeds up training a lot; ``lambda_j = 0`` gives the paper's loss.

Translation: the Poisson solve fixes each connected component's vertex mean; training passes the
target's component means (:meth:`pandas_nb.nn.context.SourceContext.component_centroids`), so the loss
and :func:`rms_over_diag` measure the shape, not a global offset.
"""

from __future__ import annotations

import torch

__all__ = ["vertex_mse", "motion_weights", "jacobian_normals", "normal_cosine_loss", "tangent_jacobian_mse",
           "pandas_loss", "rms_over_diag"]


def vertex_mse(X: torch.Tensor, T: torch.Tensor, scale: float = 1.0, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over vertices, coordinates (and batch) of ``w_i ((X - T) / scale) ** 2``; X, T (..., n, 3);
    ``weights`` (n,) with mean 1 (default: all 1, the plain mean)."""
    if X.shape != T.shape:
        raise ValueError(f"vertex_mse: X and T must have the same shape, got {tuple(X.shape)} and {tuple(T.shape)}")
    sq = ((X - T) / scale) ** 2
    if weights is None:
        return sq.mean()
    if weights.shape != (X.shape[-2],):
        raise ValueError(f"vertex_mse: weights must be ({X.shape[-2]},), got {tuple(weights.shape)}")
    return (sq * weights.to(sq.dtype)[:, None]).mean()


def motion_weights(source: torch.Tensor, targets: torch.Tensor, floor: float = 0.1) -> torch.Tensor:
    """(n,) vertex weights of ``vertex_weighting="motion"``: the inverse of each vertex's RMS motion
    ``sigma_i`` over ``targets (K, n, 3)`` from ``source (n, 3)`` (both centred on their vertex
    means), with ``sigma_i`` at least ``floor`` times the mean motion, normalised to mean 1.

    >>> S = torch.zeros(3, 3, dtype=torch.float64)
    >>> T = torch.tensor([[[1.0, 0, 0], [-1.0, 0, 0], [0, 0, 0]]], dtype=torch.float64)
    >>> [round(w, 6) for w in motion_weights(S, T, floor=0.5).tolist()]  # sigma 1, 1, 0; the floor: 1/3
    [0.6, 0.6, 1.8]
    """
    d = (targets - targets.mean(-2, keepdim=True)) - (source - source.mean(-2, keepdim=True))
    sigma = (d ** 2).sum(-1).mean(0).sqrt()
    w = 1.0 / sigma.clamp_min(floor * float(sigma.mean()))
    return w / w.mean()


def jacobian_normals(J: torch.Tensor, edges: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """(..., m, 3) unit normals of the faces mapped by ``J (..., m, 3, 3)``; ``edges (m, 2, 3)`` source edges."""
    if edges.dim() != 3 or edges.shape[1:] != (2, 3) or J.shape[-3] != edges.shape[0]:
        raise ValueError(f"jacobian_normals: J (..., m, 3, 3) and edges (m, 2, 3) must agree, "
                         f"got {tuple(J.shape)} and {tuple(edges.shape)}")
    e = edges.to(J.dtype)
    a = torch.einsum("...jik,jk->...ji", J, e[:, 0])
    b = torch.einsum("...jik,jk->...ji", J, e[:, 1])
    n = torch.cross(a, b, dim=-1)
    return n / n.norm(dim=-1, keepdim=True).clamp_min(eps)


def normal_cosine_loss(J: torch.Tensor, edges: torch.Tensor, target_normals: torch.Tensor) -> torch.Tensor:
    """``mean_j (1 - n_j(T) . n_j(J))``; target_normals (..., m, 3) unit normals of the target."""
    n = jacobian_normals(J, edges)
    return (1.0 - (n * target_normals.to(n.dtype)).sum(-1)).mean()


def tangent_jacobian_mse(J: torch.Tensor, J_target: torch.Tensor, source_normals: torch.Tensor) -> torch.Tensor:
    """``mean ||(J - J_target) P||_F^2 / 9`` with ``P = I - n n^T`` per source face.

    J, J_target: (..., m, 3, 3); source_normals: (m, 3) unit normals of the source faces.
    """
    if J.shape != J_target.shape:
        raise ValueError(f"tangent_jacobian_mse: shapes differ: {tuple(J.shape)} vs {tuple(J_target.shape)}")
    n = source_normals.to(J.dtype)
    D = J - J_target.to(J.dtype)
    DP = D - (D @ n[:, :, None]) * n[:, None, :]  # D (I - n n^T)
    return (DP**2).mean()


def pandas_loss(X, T, J, edges, target_normals, lambda_n: float, scale: float = 1.0,
                lambda_j: float = 0.0, J_target=None, source_normals=None, vertex_weights=None):
    """Total loss and its parts: ``(loss, {"mse", "normal", "jacobian"})`` (see the module docstring).

    Args:
        X, T: (B, n, 3) predicted and target vertices. J: (B, m, 3, 3) predicted Jacobians.
        edges: (m, 2, 3) source edges. target_normals: (B, m, 3). lambda_n: normal weight.
        scale: length unit of the vertex term.
        lambda_j: weight of the optional Jacobian term; it needs ``J_target (B, m, 3, 3)`` and
            ``source_normals (m, 3)``.
        vertex_weights: optional (n,) weights of the vertex term (:func:`motion_weights`).
    """
    mse = vertex_mse(X, T.to(X.dtype), scale, vertex_weights)
    normal = normal_cosine_loss(J, edges, target_normals)
    total = mse + lambda_n * normal.to(mse.dtype)
    jac = torch.zeros((), dtype=mse.dtype, device=mse.device)
    if lambda_j > 0:
        if J_target is None or source_normals is None:
            raise ValueError("pandas_loss: lambda_j > 0 needs J_target and source_normals")
        jac = tangent_jacobian_mse(J, J_target, source_normals)
        total = total + lambda_j * jac.to(mse.dtype)
    return total, {"mse": mse.detach(), "normal": normal.detach(), "jacobian": jac.detach()}


def rms_over_diag(X: torch.Tensor, T: torch.Tensor, diag: float) -> torch.Tensor:
    """Per-shape RMS vertex error over the bounding-box diagonal: ``sqrt(mean_i |X_i - T_i|^2) / diag``.

    X, T: (n, 3) or (B, n, 3) -> scalar or (B,). Translation is whatever the caller's X has (the
    training code decodes with the target's component means).
    """
    if X.shape != T.shape:
        raise ValueError(f"rms_over_diag: shapes differ: {tuple(X.shape)} vs {tuple(T.shape)}")
    return ((X - T.to(X.dtype)) ** 2).sum(-1).mean(-1).sqrt() / diag
