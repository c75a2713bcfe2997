r"""The PaNDaS training loss and the reconstruction metric.

.. math:: \mathcal L = \frac{1}{3n}\sum_i \Big\|\frac{X_i - T_i}{s}\Big\|^2
          + \lambda_n \frac1m \sum_j \big(1 - n_j(T)\cdot n_j(J)\big),
          \qquad n_j(J) = \frac{(J_j e^1_j) \times (J_j e^2_j)}{\|(J_j e^1_j) \times (J_j e^2_j)\|}

with ``e^1_j = v_1 - v_0`` and ``e^2_j = v_2 - v_0`` the edges of face ``j`` of the **source**
(tangent to it) and ``s`` the length unit (``PaNDaSConfig.coord_scale``; 1 gives the paper's loss
on raw coordinates). ``n_j(J)`` is the normal of face ``j`` after the deformation the Jacobian
describes; it does not depend on the Poisson solve, so the normal term reaches the generator
directly.

Translation: the Poisson solve fixes each connected component's vertex mean; training passes the
target's component means (:meth:`pandas_nb.nn.model.MeshContext.component_centroids`), so the loss
and :func:`rms_over_diag` measure the shape, not a global offset.
"""

from __future__ import annotations

import torch

__all__ = ["vertex_mse", "jacobian_normals", "normal_cosine_loss", "pandas_loss", "rms_over_diag"]


def vertex_mse(X: torch.Tensor, T: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """Mean over vertices, coordinates (and batch) of ``((X - T) / scale) ** 2``; X, T (..., n, 3)."""
    if X.shape != T.shape:
        raise ValueError(f"vertex_mse: X and T must have the same shape, got {tuple(X.shape)} and {tuple(T.shape)}")
    return (((X - T) / scale) ** 2).mean()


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


def pandas_loss(X, T, J, edges, target_normals, lambda_n: float, scale: float = 1.0):
    """Total loss and its parts: ``(loss, {"mse": ..., "normal": ...})`` (see the module docstring).

    Args:
        X, T: (B, n, 3) predicted and target vertices. J: (B, m, 3, 3) predicted Jacobians.
        edges: (m, 2, 3) source edges. target_normals: (B, m, 3). lambda_n: normal weight.
        scale: length unit of the vertex term.
    """
    mse = vertex_mse(X, T.to(X.dtype), scale)
    normal = normal_cosine_loss(J, edges, target_normals)
    return mse + lambda_n * normal.to(mse.dtype), {"mse": mse.detach(), "normal": normal.detach()}


def rms_over_diag(X: torch.Tensor, T: torch.Tensor, diag: float) -> torch.Tensor:
    """Per-shape RMS vertex error over the bounding-box diagonal: ``sqrt(mean_i |X_i - T_i|^2) / diag``.

    X, T: (n, 3) or (B, n, 3) -> scalar or (B,). Translation is whatever the caller's X has (the
    training code decodes with the target's component means).
    """
    if X.shape != T.shape:
        raise ValueError(f"rms_over_diag: shapes differ: {tuple(X.shape)} vs {tuple(T.shape)}")
    return ((X - T.to(X.dtype)) ** 2).sum(-1).mean(-1).sqrt() / diag
