r"""Spectral aggregation of per-face features into one shape descriptor, and pooling alternatives.

The PaNDaS global encoder turns per-face features ``b (m, C)`` of a target mesh T into a vector.
The spectral aggregator projects them on the first ``s`` Laplace-Beltrami eigenfunctions of T:

.. math:: p_k = \frac{1}{A(T)} \sum_j A_j \, b_j \, \hat e^k_j, \qquad
          \hat e^k = \sqrt{A(T)}\, e^k,\quad e^k_j = \tfrac13 \textstyle\sum_{i \in t_j} e^k_i

(``e^k`` M-orthonormal, carried to faces by :func:`pandas_nb.operators.vertex_to_face`, so
``\hat e^k`` has unit area-weighted RMS and ``p_k`` does not depend on the mesh's total area). The projection is an area-weighted integral, so it is approximately
invariant to remeshing (a finer or different triangulation of the same surface gives the same
integral up to discretisation error).

Invariance to the eigenvectors' ambiguities (:func:`spectral_descriptor`):

* *sign*: ``e^k -> -e^k`` flips ``p_k``; the descriptor uses ``p_k ** 2``-based magnitudes, so it
  is exactly invariant (the canonical sign of :func:`pandas_nb.operators.eigenbasis` is not relied
  on, since it is undecided for odd modes of symmetric shapes);
* *rotation inside a repeated eigenvalue* (symmetric shapes: an icosphere's ``l = 1`` triple,
  a surface of revolution's pairs): per-coefficient magnitudes ``|p_k|`` are **not** invariant
  to that, so eigenvalues closer than ``degenerate_rtol`` (relative) are grouped and each member
  of a group gets the group's RMS ``sqrt(mean_{k in g} p_k^2)`` per channel, which is invariant to
  any orthogonal mix inside the group. The price: the descriptor jumps when two eigenvalues cross
  the tolerance (there the individual eigenvectors are unstable anyway).

The magnitudes lose the relative sign between channels of one coefficient. The ``"gram"``
descriptor (:func:`spectral_gram_descriptor`) keeps it: per eigenspace group, the channel Gram
matrix ``mean_k p_k p_k^T`` is invariant to signs and to rotations inside the group, and its
diagonal is the magnitude descriptor; it costs ``C (C + 1) / 2`` numbers per coefficient instead of
``C``. The ``cpu-fast`` preset uses it.

**Spectral bands** (``"bands"``, :func:`spectral_band_descriptor`). Hard eigenvalue groups
compare different modes once two near-degenerate eigenvalues swap between two triangulations of
one surface (the high modes of an elongated shape), and a group then jumps. The band descriptor
replaces them by smooth windows over the eigenvalue. Eigenvalues are first expressed as the
*sphere-equivalent degree*

.. math:: f_k = \sqrt{\lambda_k A / (4\pi) + 1/4} - 1/2

(``lambda A / (4 pi) = l (l + 1)`` on a sphere of any radius, so ``f = l`` there; Weyl's law makes
``f_k ~ sqrt(k) - 1`` on any surface). Band ``b`` has a Gaussian window
``w_b(f) = exp(-(f - c_b)^2 / (2 sigma^2))`` with centres ``c_b`` evenly spaced on
``[0, band_max]`` and ``sigma`` their spacing, times a taper ``tau(f)`` that goes smoothly from 1 to
0 over the last ``sigma`` below ``f_s``, the highest eigenvalue computed (so the eigenvector that
enters or leaves the computed set never counts). Per band, the channel matrix

.. math:: G_b = \frac{1}{n_b} \sum_k \tau(f_k)\, w_b(f_k)\, p_k p_k^\top, \qquad
          n_b = \sum_{l \ge 0} (2l + 1)\, w_b(l)

(``n_b``: how many modes the band holds on a sphere, a constant) is invariant to signs and to
rotations inside exactly repeated eigenvalues, and it is a continuous function of the operator:
when two eigenvalues cross, their outer products enter with nearly equal weights, so mixing
the two eigenvectors changes ``G_b`` only in proportion to the eigenvalue gap. Band 0 is centred on
the constant eigenvector, which carries the (area-weighted) mean of the features. Its size is
``n_bands * C (C + 1) / 2``. ``band_max`` must leave room below ``f_s`` (checked against the Weyl
estimate ``sqrt(s) - 1`` of ``f_s``), so more bands or a higher range need more eigenvectors.

Scaling of the Gram entries (``"gram"`` and ``"bands"``): ``"sqrt"``, the signed square root
``sign(x) (sqrt(|x| + eps) - sqrt(eps))`` (scales like ``p``, slope ``1 / (2 sqrt(eps)) = 500``
at 0), or ``"rms"``, ``G_ij / sqrt((G_ii + G_jj) / 2 + delta^2)``, which also scales like ``p``
but is Lipschitz in the coefficients (slope at most about 2 everywhere) and whose diagonal is
``~sqrt(G_ii)``, the band's RMS coefficient.

How robust each descriptor is to remeshing, and what it costs in training, is measured by
``benchmarks/bench_spectral_remesh.py`` (numbers in ``docs/measured.md``): smooth bands are the
most robust code, hard eigenvalue groups the least, because the high eigenvalues of an elongated
shape shift and swap order between triangulations and a group then compares different modes.

``"signed"`` is the paper's plain projection: the coefficients ``p_k`` as they are, with the
canonical signs of :func:`pandas_nb.operators.eigenbasis`; it is invariant to neither the
undecided signs nor eigenspace rotations and is there for ablations.

**Classes.** Each descriptor is one small module (:class:`MagnitudeDescriptor`,
:class:`GramDescriptor`, :class:`BandDescriptor`, :class:`SignedDescriptor`, registered in
:data:`DESCRIPTORS` under the names above): ``forward(p (..., s, C), evals (..., s), area (...))``
gives ``(..., out_dim)``. :class:`SpectralAggregator` computes the coefficients and hands them to
its descriptor.

The alternatives used in the ablations are :class:`MeanPool` (area-weighted mean of ``b``) and
:class:`MaxPool` (channel-wise max over faces); both are invariant to everything above but
cannot tell *where* on the surface a feature is. :func:`make_aggregator` builds any of them
from one set of settings (a configuration's).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn

__all__ = [
    "eigenvalue_groups",
    "spectral_coefficients",
    "spectral_descriptor",
    "spectral_gram_descriptor",
    "sphere_degrees",
    "band_weights",
    "band_sizes",
    "default_band_max",
    "gram_scaling",
    "spectral_band_descriptor",
    "DESCRIPTORS",
    "SCALINGS",
    "MagnitudeDescriptor",
    "GramDescriptor",
    "BandDescriptor",
    "SignedDescriptor",
    "make_descriptor",
    "SpectralAggregator",
    "MeanPool",
    "MaxPool",
    "AGGREGATORS",
    "make_aggregator",
    "moment_features",
    "DESCRIPTOR_NAMES",
    "global_descriptors",
    "remesh_ratio",
]


def eigenvalue_groups(evals, rtol: float) -> np.ndarray:
    """(s,) int64 group id per eigenvalue: consecutive ascending eigenvalues whose gap is smaller than
    ``rtol * max(|lambda_k|, |lambda_{k+1}|)`` share a group. ``rtol = 0`` gives singletons, even
    where two computed eigenvalues are bitwise equal.

    >>> eigenvalue_groups([0.0, 2.0, 2.0 + 1e-9, 2.0 + 2e-9, 6.0], 1e-6).tolist()
    [0, 1, 1, 1, 2]
    """
    if torch.is_tensor(evals):
        evals = evals.detach().cpu().numpy()
    lam = np.asarray(evals, dtype=np.float64).ravel()
    if rtol < 0:
        raise ValueError(f"eigenvalue_groups: rtol must be >= 0, got {rtol}")
    if lam.size and np.any(np.diff(lam) < -1e-9 * np.abs(lam).max()):
        raise ValueError("eigenvalue_groups: eigenvalues must be sorted ascending")
    ids = np.zeros(lam.size, dtype=np.int64)
    for k in range(1, lam.size):
        scale = max(abs(lam[k]), abs(lam[k - 1]))
        same = (lam[k] - lam[k - 1]) < rtol * scale
        ids[k] = ids[k - 1] + (0 if same else 1)
    return ids


def spectral_coefficients(b: torch.Tensor, face_areas: torch.Tensor, face_evecs: torch.Tensor) -> torch.Tensor:
    r"""(s, C) coefficients ``p_k = (1/A) sum_j A_j b_j e^k_j sqrt(A)`` (see the module docstring).

    Args:
        b: (m, C) per-face features.
        face_areas: (m,) face areas ``A_j``.
        face_evecs: (m, s) face values of the first ``s`` M-orthonormal eigenvectors.
        (A batch of meshes adds a leading B to all three and to the result.)
    """
    lead, m = b.shape[:-2], b.shape[-2]
    if tuple(face_areas.shape) != (*lead, m) or tuple(face_evecs.shape[:-1]) != (*lead, m):
        raise ValueError(
            f"spectral_coefficients: expected b ([B,] m, C), face_areas ([B,] m), face_evecs ([B,] m, s) "
            f"with one m; got {tuple(b.shape)}, {tuple(face_areas.shape)}, {tuple(face_evecs.shape)}")
    w = face_areas / face_areas.sum(-1, keepdim=True).sqrt()  # A_j * sqrt(A) / A
    return face_evecs.transpose(-1, -2) @ (w[..., None] * b)


def spectral_descriptor(p: torch.Tensor, groups: np.ndarray | torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """(s, C) sign- and eigenspace-rotation-invariant magnitudes of coefficients ``p (s, C)``.

    Entry ``(k, c)`` is ``sqrt(mean_{k' in group(k)} p_{k'c}^2 + eps) - sqrt(eps)`` (``~|p_kc|`` for a
    singleton group); ``eps`` keeps the gradient finite at ``p = 0``. ``groups (s,)`` are ids from
    :func:`eigenvalue_groups`; a batch has p (B, s, C) and groups (B, s).
    """
    C = p.shape[-1]
    flat, n_groups, count = _group_ids(p, groups)
    p2 = p.reshape(-1, C)
    sq = torch.zeros(n_groups, C, dtype=p.dtype, device=p.device).index_add(0, flat, p2 * p2)
    mean_sq = (sq / count[:, None])[flat].reshape(p.shape)
    return torch.sqrt(mean_sq + eps) - eps**0.5


def _group_ids(p: torch.Tensor, groups) -> tuple[torch.Tensor, int, torch.Tensor]:
    """Flattened group ids, disjoint across batch rows; their count; members per group."""
    g = torch.as_tensor(np.asarray(groups), dtype=torch.long, device=p.device)
    if tuple(g.shape) != tuple(p.shape[:-1]):
        raise ValueError(f"spectral descriptor: need one group id per coefficient {tuple(p.shape[:-1])}, got {tuple(g.shape)}")
    g2 = g.reshape(-1, g.shape[-1])
    span = (g2.max(dim=-1).values + 1) if g2.numel() else g2.new_zeros(g2.shape[0])
    offsets = torch.cumsum(span, 0) - span  # batch rows get disjoint group ids
    flat = (g2 + offsets[:, None]).reshape(-1)
    n_groups = int(span.sum().item())
    count = torch.zeros(n_groups, dtype=p.dtype, device=p.device).index_add(0, flat, torch.ones_like(flat, dtype=p.dtype))
    return flat, n_groups, count


def gram_scaling(G: torch.Tensor, scaling: str = "sqrt", eps: float = 1e-6, delta: float = 1e-6) -> torch.Tensor:
    r"""Entries of channel Gram matrices ``G (..., C, C)`` rescaled to scale like the coefficients.

    ``"sqrt"``: ``sign(G_ij) (sqrt(|G_ij| + eps) - sqrt(eps))``. ``"rms"``:
    ``G_ij / sqrt((G_ii + G_jj) / 2 + delta^2)``, Lipschitz in the coefficients (see the module
    docstring); for ``G = q q^T`` its diagonal is ``q_i^2 / sqrt(q_i^2 + delta^2) ~ |q_i|``.

    >>> G = torch.tensor([[4.0, -2.0], [-2.0, 1.0]])
    >>> gram_scaling(G, "rms", delta=0.0)
    tensor([[ 2.0000, -1.2649],
            [-1.2649,  1.0000]])
    """
    if scaling == "sqrt":
        return torch.sign(G) * (torch.sqrt(G.abs() + eps) - eps**0.5)
    if scaling == "rms":
        d = torch.diagonal(G, dim1=-2, dim2=-1)
        return G / torch.sqrt(0.5 * (d[..., :, None] + d[..., None, :]) + delta**2)
    raise ValueError(f"gram_scaling: scaling must be one of {SCALINGS}, got {scaling!r}")


def _upper(G: torch.Tensor) -> torch.Tensor:
    """(..., C (C + 1) / 2) upper triangle (row by row) of ``G (..., C, C)``."""
    C = G.shape[-1]
    iu = torch.triu_indices(C, C, device=G.device)
    return G[..., iu[0], iu[1]]


def spectral_gram_descriptor(p: torch.Tensor, groups, eps: float = 1e-6, scaling: str = "sqrt") -> torch.Tensor:
    r"""(s, C (C + 1) / 2) invariant descriptor keeping the relative signs of channels.

    For the eigenspace group ``g`` of coefficient ``k``: the channel Gram matrix
    :math:`G_g = \frac{1}{|g|} \sum_{k' \in g} p_{k'} p_{k'}^\top` (C x C), invariant to signs and
    to any rotation inside the group, upper triangle, rescaled by :func:`gram_scaling` (default
    the signed square root ``sign(x) (sqrt(|x| + eps) - sqrt(eps))``) so that it scales like ``p``.
    Its diagonal is :func:`spectral_descriptor` (up to eps). ``p (..., s, C)``, ``groups (..., s)``.
    """
    C = p.shape[-1]
    flat, n_groups, count = _group_ids(p, groups)
    p2 = p.reshape(-1, C)
    outer = (p2[:, :, None] * p2[:, None, :]).reshape(-1, C * C)
    G = torch.zeros(n_groups, C * C, dtype=p.dtype, device=p.device).index_add(0, flat, outer) / count[:, None]
    G = G[flat].reshape(*p.shape[:-1], C, C)
    return _upper(gram_scaling(G, scaling, eps=eps))


def sphere_degrees(evals: torch.Tensor, area: torch.Tensor) -> torch.Tensor:
    r"""(..., s) sphere-equivalent degrees ``f_k = sqrt(lambda_k A / (4 pi) + 1/4) - 1/2`` of
    eigenvalues ``evals (..., s)`` of a surface of area ``area (...)`` (``f = l`` on any sphere).

    >>> lam = torch.tensor([0.0, 2.0, 6.0, 12.0])   # l (l + 1) on the unit sphere
    >>> sphere_degrees(lam, torch.tensor(4 * np.pi))
    tensor([0., 1., 2., 3.])
    """
    lam = evals.clamp_min(0.0) * (area[..., None] / (4.0 * np.pi))
    return torch.sqrt(lam + 0.25) - 0.5


def default_band_max(n_coeffs: int, n_bands: int) -> float:
    """The widest band range that fits ``n_coeffs`` eigenvectors: the last centre plus one band width
    at the Weyl estimate ``sqrt(n_coeffs) - 1`` of the highest sphere-equivalent degree, i.e.
    ``(sqrt(n_coeffs) - 1) (n_bands - 1) / n_bands``.

    >>> round(default_band_max(16, 6), 3), round(default_band_max(32, 6), 3)
    (2.5, 3.881)
    """
    if n_bands < 2:
        raise ValueError(f"default_band_max: needs n_bands >= 2, got {n_bands}")
    return float((np.sqrt(n_coeffs) - 1.0) * (n_bands - 1) / n_bands)


def _band_layout(n_bands: int, band_max: float) -> tuple[np.ndarray, float]:
    if n_bands < 2 or not band_max > 0:
        raise ValueError(f"spectral bands need n_bands >= 2 and band_max > 0, got {n_bands} and {band_max}")
    centres = np.linspace(0.0, band_max, n_bands)
    return centres, band_max / (n_bands - 1)


def band_weights(f: torch.Tensor, n_bands: int, band_max: float) -> torch.Tensor:
    r"""(..., s, n_bands) weights ``tau(f_k) w_b(f_k)`` of the coefficients in each band.

    ``f (..., s)`` ascending sphere-equivalent degrees (:func:`sphere_degrees`); Gaussian windows
    centred on ``linspace(0, band_max, n_bands)`` with ``sigma`` their spacing, times the taper
    ``tau(f) = S((f_s - f) / sigma)`` (``S`` the smoothstep ``3x^2 - 2x^3`` on ``[0, 1]``, ``f_s``
    the last degree), which is 0 at the highest computed eigenvalue (see the module docstring).
    """
    centres, sigma = _band_layout(n_bands, band_max)
    c = torch.as_tensor(centres, dtype=f.dtype, device=f.device)
    w = torch.exp(-0.5 * ((f[..., :, None] - c) / sigma) ** 2)
    x = ((f[..., -1:] - f) / sigma).clamp(0.0, 1.0)
    return w * (x * x * (3.0 - 2.0 * x))[..., None]


def band_sizes(n_bands: int, band_max: float) -> np.ndarray:
    """(n_bands,) ``n_b = sum_l (2l + 1) w_b(l)``: the number of sphere modes each band holds
    (the constant that normalises :func:`spectral_band_descriptor`)."""
    centres, sigma = _band_layout(n_bands, band_max)
    ls = np.arange(int(np.ceil(band_max + 12 * sigma)) + 1, dtype=np.float64)
    return ((2 * ls + 1)[:, None] * np.exp(-0.5 * ((ls[:, None] - centres) / sigma) ** 2)).sum(0)


def spectral_band_descriptor(p: torch.Tensor, weights: torch.Tensor, sizes, scaling: str = "sqrt") -> torch.Tensor:
    r"""(..., n_bands, C (C + 1) / 2) band Gram descriptor (see the module docstring).

    ``G_b = sum_k weights[k, b] p_k p_k^T / sizes[b]``, upper triangle, rescaled by
    :func:`gram_scaling`. ``p (..., s, C)`` coefficients, ``weights (..., s, n_bands)`` from
    :func:`band_weights`, ``sizes (n_bands,)`` from :func:`band_sizes`.
    """
    if weights.shape[:-1] != p.shape[:-1]:
        raise ValueError(f"spectral_band_descriptor: weights {tuple(weights.shape)} must be (..., s, n_bands) "
                         f"for coefficients {tuple(p.shape)}")
    n = torch.as_tensor(np.asarray(sizes), dtype=p.dtype, device=p.device)
    G = torch.einsum("...kb,...ki,...kj->...bij", weights.to(p.dtype), p, p) / n[:, None, None]
    return _upper(gram_scaling(G, scaling))


SCALINGS = ("sqrt", "rms")


def _check_scaling(scaling: str, where: str) -> str:
    if scaling not in SCALINGS:
        raise ValueError(f"{where}: scaling must be one of {SCALINGS}, got {scaling!r}")
    return scaling


def _eigenvalue_group_ids(evals: torch.Tensor, rtol: float) -> np.ndarray:
    """(..., s) :func:`eigenvalue_groups` of each row of ``evals (..., s)``."""
    lam = evals.detach().cpu().numpy()
    s = lam.shape[-1]
    return np.stack([eigenvalue_groups(row, rtol) for row in lam.reshape(-1, s)]).reshape(lam.shape)


class MagnitudeDescriptor(nn.Module):
    """``"magnitude"``: :func:`spectral_descriptor` on groups of relative width ``degenerate_rtol``
    (``out_dim = n_coeffs * channels``). ``forward(p (..., s, C), evals (..., s), area=None)``."""

    OPTIONS = ("degenerate_rtol",)

    def __init__(self, channels: int, n_coeffs: int, degenerate_rtol: float = 1e-3):
        super().__init__()
        self.degenerate_rtol = float(degenerate_rtol)
        self.out_dim = int(n_coeffs) * int(channels)

    def forward(self, p, evals, area=None):
        return spectral_descriptor(p, _eigenvalue_group_ids(evals, self.degenerate_rtol)).flatten(-2)


class GramDescriptor(nn.Module):
    """``"gram"``: :func:`spectral_gram_descriptor` on the same groups, entries rescaled by
    ``scaling`` (``out_dim = n_coeffs * C (C + 1) / 2``). ``forward(p, evals, area=None)``."""

    OPTIONS = ("degenerate_rtol", "scaling")

    def __init__(self, channels: int, n_coeffs: int, degenerate_rtol: float = 1e-3, scaling: str = "sqrt"):
        super().__init__()
        self.degenerate_rtol = float(degenerate_rtol)
        self.scaling = _check_scaling(scaling, "GramDescriptor")
        C = int(channels)
        self.out_dim = int(n_coeffs) * C * (C + 1) // 2

    def forward(self, p, evals, area=None):
        groups = _eigenvalue_group_ids(evals, self.degenerate_rtol)
        return spectral_gram_descriptor(p, groups, scaling=self.scaling).flatten(-2)


class BandDescriptor(nn.Module):
    """``"bands"``: :func:`spectral_band_descriptor` over ``n_bands`` windows centred on
    ``[0, band_max]`` in sphere-equivalent degree (``band_max=None``: :func:`default_band_max`),
    ``out_dim = n_bands * C (C + 1) / 2``. ``forward(p (..., s, C), evals (..., s), area (...))``:
    ``area`` is the surface's total area (the degrees need it).

    Raises ``ValueError`` when the bands (plus one band width) do not fit below the highest
    sphere-equivalent degree that ``n_coeffs`` eigenvectors reach (Weyl: ``sqrt(n_coeffs) - 1``).
    """

    OPTIONS = ("n_bands", "band_max", "scaling")

    def __init__(self, channels: int, n_coeffs: int, n_bands: int = 6, band_max: float | None = None,
                 scaling: str = "sqrt"):
        super().__init__()
        self.n_bands = int(n_bands)
        self.scaling = _check_scaling(scaling, "BandDescriptor")
        self.band_max = default_band_max(n_coeffs, self.n_bands) if band_max is None else float(band_max)
        _band_layout(self.n_bands, self.band_max)
        top = np.sqrt(n_coeffs) - 1.0
        if self.band_max * self.n_bands / (self.n_bands - 1) > top + 1e-9:
            raise ValueError(
                f"BandDescriptor: bands up to degree {self.band_max:g} (plus one band width) do not fit "
                f"in {n_coeffs} eigenvectors, whose highest sphere-equivalent degree is about {top:.3g}; "
                f"use band_max <= {default_band_max(n_coeffs, self.n_bands):.3g}, fewer bands or more "
                "eigenvectors (n_spectral)")
        self.register_buffer("band_sizes", torch.as_tensor(band_sizes(self.n_bands, self.band_max)), persistent=False)
        C = int(channels)
        self.out_dim = self.n_bands * C * (C + 1) // 2

    def forward(self, p, evals, area):
        f = sphere_degrees(evals.detach().to(p.dtype), area.detach().to(p.dtype))
        W = band_weights(f, self.n_bands, self.band_max)
        return spectral_band_descriptor(p, W, self.band_sizes, self.scaling).flatten(-2)


class SignedDescriptor(nn.Module):
    """``"signed"``: the coefficients as they are, with the eigenbasis's canonical signs (not
    invariant; ablations). ``out_dim = n_coeffs * channels``. ``forward(p, evals=None, area=None)``."""

    OPTIONS = ()

    def __init__(self, channels: int, n_coeffs: int):
        super().__init__()
        self.out_dim = int(n_coeffs) * int(channels)

    def forward(self, p, evals=None, area=None):
        return p.flatten(-2)


#: the spectral descriptors by their configuration name (``PaNDaSArchitecture.spectral_descriptor``)
DESCRIPTORS: dict[str, type[nn.Module]] = {
    "magnitude": MagnitudeDescriptor,
    "gram": GramDescriptor,
    "bands": BandDescriptor,
    "signed": SignedDescriptor,
}


def make_descriptor(name: str, channels: int, n_coeffs: int, **options) -> nn.Module:
    """The descriptor registered as ``name`` in :data:`DESCRIPTORS`, for ``channels`` features on
    ``n_coeffs`` eigenvectors; ``options`` are its own settings (an option it does not take raises
    ``ValueError``)."""
    if name not in DESCRIPTORS:
        raise ValueError(f"unknown spectral descriptor {name!r}; choose one of {tuple(DESCRIPTORS)}")
    cls = DESCRIPTORS[name]
    extra = sorted(set(options) - set(cls.OPTIONS))
    if extra:
        raise ValueError(f"the {name!r} descriptor takes no option {extra} (its options: {cls.OPTIONS})")
    return cls(channels, n_coeffs, **options)


class SpectralAggregator(nn.Module):
    """``forward(b (m, C), face_areas (m,), face_evecs (m, >=s), evals (>=s,)) -> (out_dim,)``
    (a batch: a leading B on every argument and the result).

    Coefficients on the first ``n_coeffs`` eigenvectors (:func:`spectral_coefficients`) made
    invariant by ``descriptor``: a name of :data:`DESCRIPTORS` (built by :func:`make_descriptor`
    with ``options``, e.g. ``degenerate_rtol``, ``n_bands``, ``band_max``, ``scaling``) or a
    descriptor module. No parameters. Each descriptor class lists the options it takes in
    ``OPTIONS``.

    Attributes:
        n_coeffs: ``s``; descriptor: the descriptor module; out_dim: its output size.
    """

    def __init__(self, channels: int, n_coeffs: int, descriptor: str | nn.Module = "magnitude", **options):
        super().__init__()
        if n_coeffs < 1:
            raise ValueError(f"SpectralAggregator: n_coeffs must be >= 1, got {n_coeffs}")
        self.n_coeffs = int(n_coeffs)
        if isinstance(descriptor, nn.Module):
            if options:
                raise ValueError(f"SpectralAggregator: options {sorted(options)} go with a descriptor name, "
                                 "not a descriptor module")
            self.descriptor = descriptor
        else:
            self.descriptor = make_descriptor(descriptor, channels, self.n_coeffs, **options)
        self.out_dim = self.descriptor.out_dim

    def forward(self, b, face_areas, face_evecs, evals):
        s = self.n_coeffs
        if face_evecs.shape[-1] < s or evals.shape[-1] < s:
            raise ValueError(f"SpectralAggregator: needs {s} eigenvectors, the mesh context has {face_evecs.shape[-1]}")
        p = spectral_coefficients(b, face_areas, face_evecs[..., :s])
        return self.descriptor(p, evals[..., :s], face_areas.sum(-1))


class MeanPool(nn.Module):
    """Ablation: ``(C,)`` area-weighted mean of ``b (m, C)``; ``forward(b, face_areas, face_evecs=None,
    evals=None)`` (the aggregators' signature; batches too)."""

    def __init__(self, channels: int):
        super().__init__()
        self.channels = self.out_dim = int(channels)

    def forward(self, b, face_areas, face_evecs=None, evals=None):
        return (face_areas[..., None] * b).sum(-2) / face_areas.sum(-1)[..., None]


class MaxPool(nn.Module):
    """Ablation: ``(C,)`` channel-wise maximum of ``b (m, C)`` over faces; ``forward(b, face_areas=None,
    face_evecs=None, evals=None)`` (the aggregators' signature; batches too)."""

    def __init__(self, channels: int):
        super().__init__()
        self.channels = self.out_dim = int(channels)

    def forward(self, b, face_areas=None, face_evecs=None, evals=None):
        return b.max(dim=-2).values


AGGREGATORS = {"spectral": SpectralAggregator, "mean": MeanPool, "max": MaxPool}


def make_aggregator(name: str, channels: int, n_coeffs: int, descriptor: str = "magnitude", **settings) -> nn.Module:
    """The aggregator called ``name`` (one of :data:`AGGREGATORS`) from one set of settings.

    ``"spectral"`` gets ``n_coeffs``, ``descriptor`` and those of ``settings`` (``degenerate_rtol``,
    ``n_bands``, ``band_max``, ``scaling``) that its descriptor takes; ``"mean"`` and ``"max"``
    get ``channels`` only. So one configuration builds any of them.
    """
    if name not in AGGREGATORS:
        raise ValueError(f"unknown aggregator {name!r}; choose one of {sorted(AGGREGATORS)}")
    if name != "spectral":
        return AGGREGATORS[name](channels)
    if descriptor not in DESCRIPTORS:
        raise ValueError(f"unknown spectral descriptor {descriptor!r}; choose one of {tuple(DESCRIPTORS)}")
    own = {k: v for k, v in settings.items() if k in DESCRIPTORS[descriptor].OPTIONS}
    return SpectralAggregator(channels, n_coeffs, descriptor, **own)


# ------------------------------------------------------------- hand-made features, measurements


def moment_features(V, F) -> np.ndarray:
    r"""(m, 9) float64 per-face features that need no training: positions and their products.

    With :math:`c_j` the centroid of face ``j``, :math:`\bar c` the area-weighted mean of the
    centroids and ``D`` the bounding-box diagonal, :math:`x_j = (c_j - \bar c) / D` and the
    features are :math:`(x, y, z, x^2, y^2, z^2, xy, yz, zx)_j`. Their area-weighted mean (mean
    pooling) is ``(0, 0, 0)`` followed by the second moments of the surface; their projections on
    the eigenfunctions (spectral aggregation) say how position varies along each mode.
    """
    from .mesh import as_mesh_arrays, bounding_box_diagonal, face_areas

    V, F = as_mesh_arrays(V, F, "moment_features")
    A = face_areas(V, F)
    c = V[F].mean(axis=1)
    x = (c - (A[:, None] * c).sum(0) / A.sum()) / bounding_box_diagonal(V)
    prods = x[:, [0, 1, 2, 0, 1, 2]] * x[:, [0, 1, 2, 1, 2, 0]]
    return np.hstack([x, prods])


#: names of the descriptors :func:`global_descriptors` returns, in order
DESCRIPTOR_NAMES = ("spectral, magnitude", "spectral, Gram", "mean pool", "max pool")


def global_descriptors(V, F, b, n_coeffs: int = 16, degenerate_rtol: float = 1e-3,
                       cache_dir=None) -> dict[str, np.ndarray]:
    """One global descriptor of per-face features ``b (m, C)`` on the mesh ``(V, F)`` per aggregator.

    Returns a dict (keys :data:`DESCRIPTOR_NAMES`) of float64 vectors: the spectral aggregation on
    the first ``n_coeffs`` eigenvectors of the mesh (:func:`pandas_nb.operators.eigenbasis`,
    cached by content) with the magnitude descriptor (``n_coeffs * C`` numbers) and with the Gram
    descriptor (``n_coeffs * C (C + 1) / 2``), the area-weighted mean (``C``) and the channel-wise
    maximum (``C``): what :class:`SpectralAggregator`, :class:`MeanPool` and :class:`MaxPool` give
    before the encoder's linear layer.
    """
    from .mesh import as_mesh_arrays, face_areas
    from .operators import eigenbasis, vertex_to_face

    V, F = as_mesh_arrays(V, F, "global_descriptors")
    b = np.asarray(b, dtype=np.float64)
    if b.ndim != 2 or b.shape[0] != len(F):
        raise ValueError(f"global_descriptors: b must be per-face features ({len(F)}, C), got {b.shape}")
    eb = eigenbasis(V, F, n_coeffs, cache_dir=cache_dir)
    bt = torch.as_tensor(b)
    A = torch.as_tensor(face_areas(V, F))
    p = spectral_coefficients(bt, A, torch.as_tensor(vertex_to_face(F, eb.evecs)))
    groups = eigenvalue_groups(eb.evals, degenerate_rtol)
    out = {
        "spectral, magnitude": spectral_descriptor(p, groups),
        "spectral, Gram": spectral_gram_descriptor(p, groups),
        "mean pool": MeanPool(b.shape[1])(bt, A),
        "max pool": MaxPool(b.shape[1])(bt),
    }
    return {k: v.numpy().ravel() for k, v in out.items()}


def remesh_ratio(reference, remeshed, others) -> np.ndarray | float:
    """How far a descriptor moves under remeshing, in units of how far it moves between poses.

    ``ratio_k = ||remeshed_k - reference|| / mean_p ||others_p - reference||``: ``reference``
    (d,) is the descriptor of a pose on one mesh, ``remeshed`` (K, d) (or (d,)) the same pose on
    other triangulations of the surface, ``others`` (P, d) (or (d,)) other poses on the reference
    mesh. 0 is perfect robustness; 1 means remeshing moves the descriptor as much as changing
    the pose does. Returns (K,) float64 (a float for a single ``remeshed``).

    >>> remesh_ratio([0.0, 0.0], [[0.1, 0.0], [0.0, 0.2]], [[1.0, 0.0], [0.0, 1.0]]).tolist()
    [0.1, 0.2]
    """
    ref = np.asarray(reference, dtype=np.float64)
    rem = np.asarray(remeshed, dtype=np.float64)
    oth = np.atleast_2d(np.asarray(others, dtype=np.float64))
    if ref.ndim != 1 or rem.shape[-1:] != ref.shape or rem.ndim > 2 or oth.shape[1:] != ref.shape:
        raise ValueError(f"remesh_ratio: need reference (d,), remeshed ([K,] d), others ([P,] d) with one d; "
                         f"got {ref.shape}, {rem.shape}, {oth.shape}")
    scale = np.linalg.norm(oth - ref, axis=1).mean()
    if not scale > 0:
        raise ValueError("remesh_ratio: the other poses have the reference's descriptor; the ratio is undefined")
    r = np.linalg.norm(np.atleast_2d(rem) - ref, axis=1) / scale
    return r if rem.ndim == 2 else float(r[0])
