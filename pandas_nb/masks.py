"""Per-face masks: where a PaNDaS code is applied.

At test time PaNDaS multiplies the shape code by a per-face mask, ``omega_j = (u_j, M_j z)``
(``docs/design.md``, "The method, in the code's notation", step 6). A mask is a plain ``(m,)
float64`` array with values in ``[0, 1]``, one value per face of the *source* mesh S.

* **Binary masks** (values 0 or 1) are what the paper uses: a face either follows the target or
  keeps the source's shape (identity Jacobian).
* **Soft masks** (values strictly between 0 and 1, e.g. a geodesic ball with a falloff) are the
  paper's stated *future work*; they are offered here so that the transition between the
  deformed and the still part can be made gradual. A face with mask ``a`` receives the code
  ``a z``: exactly what the whole shape receives at interpolation time ``t = a``.

Masks are usually designed on vertices (a part label, a set of picked vertices, a geodesic
distance) and then carried to faces. :func:`vertex_to_face_mask` does that with a ``rule``:
``"mean"`` (the mean of the three vertex values, the default; a binary vertex mask then gives
1/3 and 2/3 on the faces that straddle its border), ``"min"`` (a face is in only if all three
vertices are in) or ``"max"`` (a face is in if any vertex is in). ``"min"`` and ``"max"`` keep
a binary vertex mask binary.

Example:

>>> import numpy as np
>>> F = np.array([[0, 1, 2], [0, 2, 3]])
>>> vertex_to_face_mask(F, np.array([1.0, 1.0, 1.0, 0.0]))
array([1.        , 0.66666667])
>>> mask_from_vertices(F, 4, [0, 1, 2], rule="min")
array([1., 0.])
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import igl
import numpy as np

from .mesh import as_face_array, as_mesh_arrays
from .operators import vertex_to_face

__all__ = [
    "validate_mask",
    "validate_masks",
    "vertex_to_face_mask",
    "mask_from_vertices",
    "vertex_mask_from_parts",
    "mask_from_parts",
    "GeodesicDistance",
    "geodesic_distance",
    "falloff_weights",
    "geodesic_ball_mask",
    "mask_from_array",
    "load_mask",
]

_RULES = ("mean", "min", "max")
_PROFILES = ("smoothstep", "linear", "cosine")
_GEODESIC_METHODS = ("heat", "exact")


# --------------------------------------------------------------------------- validation


def validate_mask(mask, n_faces: int, name: str = "mask") -> np.ndarray:
    """Check a per-face mask and return it as ``(m,) float64``.

    Args:
        mask: ``(m,)`` array-like (numpy or torch) of values in ``[0, 1]``, one per face.
        n_faces: m, the number of faces of the source mesh.
        name: how the error messages call the mask.

    Returns:
        ``(m,) float64`` copy of the mask.

    Raises:
        ValueError: wrong shape or length, non-numeric, NaN/inf, or values outside ``[0, 1]``.

    >>> validate_mask([0, 0.5, 1], 3)
    array([0. , 0.5, 1. ])
    """
    if hasattr(mask, "detach"):  # torch tensor
        mask = mask.detach().cpu().numpy()
    arr = np.asarray(mask)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a 1-D array with one value per face, got shape {arr.shape}")
    if arr.shape[0] != n_faces:
        raise ValueError(
            f"{name} has {arr.shape[0]} values but the source mesh has {n_faces} faces "
            "(a mask gives one value per face of the source)"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} holds NaN or infinite values")
    if arr.size and (arr.min() < 0.0 or arr.max() > 1.0):
        raise ValueError(
            f"{name} values must lie in [0, 1], got range [{arr.min():.4g}, {arr.max():.4g}]"
        )
    return arr.copy()


def validate_masks(masks, n_faces: int, n_masks: int | None = None) -> np.ndarray:
    """Check a stack of per-face masks and return it as ``(k, m) float64``.

    Args:
        masks: ``(k, m)`` array-like or a sequence of k ``(m,)`` masks.
        n_faces: m.
        n_masks: if given, the number k of masks expected (e.g. the number of targets).

    Raises:
        ValueError: see :func:`validate_mask`; also a wrong number of masks.
    """
    if hasattr(masks, "detach"):
        masks = masks.detach().cpu().numpy()
    if isinstance(masks, np.ndarray) and masks.ndim == 2:
        rows = list(masks)
    elif isinstance(masks, np.ndarray):
        raise ValueError(f"masks must have shape (k, m), got shape {masks.shape}")
    else:
        rows = list(masks)
    if len(rows) == 0:
        raise ValueError("masks is empty: give at least one mask")
    if n_masks is not None and len(rows) != n_masks:
        raise ValueError(f"got {len(rows)} masks for {n_masks} targets: give one mask per target")
    return np.stack([validate_mask(r, n_faces, name=f"masks[{i}]") for i, r in enumerate(rows)])


# --------------------------------------------------------------------------- vertex -> face


def vertex_to_face_mask(F, w, rule: str = "mean") -> np.ndarray:
    """Carry a per-vertex mask to faces.

    Args:
        F: ``(m, 3) int`` faces.
        w: ``(n,)`` per-vertex values in ``[0, 1]``.
        rule: ``"mean"`` (mean of the three vertices), ``"min"`` (all three must be in) or
            ``"max"`` (any vertex in).

    Returns:
        ``(m,) float64`` face mask.
    """
    if rule not in _RULES:
        raise ValueError(f"rule must be one of {_RULES}, got {rule!r}")
    w = np.asarray(w.detach().cpu().numpy() if hasattr(w, "detach") else w)
    if w.ndim != 1:
        raise ValueError(f"vertex mask must be 1-D (one value per vertex), got shape {w.shape}")
    F = as_face_array(F, w.shape[0], "vertex_to_face_mask")
    w = validate_mask(w, w.shape[0], name="vertex mask")
    if rule == "mean":
        return vertex_to_face(F, w)
    corner = w[F]  # (m, 3)
    if rule == "min":
        return corner.min(axis=1)
    return corner.max(axis=1)


def mask_from_vertices(F, n_vertices: int, vertex_ids, rule: str = "mean") -> np.ndarray:
    """Face mask from a set of vertices (value 1 on the set, 0 elsewhere).

    Args:
        F: ``(m, 3) int`` faces.
        n_vertices: n.
        vertex_ids: indices of the selected vertices (any iterable of ints, or an ``(n,) bool``
            array).
        rule: see :func:`vertex_to_face_mask`.

    Returns:
        ``(m,) float64``.
    """
    ids = np.asarray(vertex_ids)
    if ids.dtype == bool:
        if ids.shape != (n_vertices,):
            raise ValueError(f"boolean vertex selection must have shape ({n_vertices},), got {ids.shape}")
        ids = np.flatnonzero(ids)
    ids = ids.reshape(-1)
    if ids.size and not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"vertex_ids must be integer indices, got dtype {ids.dtype}")
    ids = ids.astype(np.int64)
    if ids.size == 0:
        raise ValueError("vertex_ids is empty: select at least one vertex")
    if ids.min() < 0 or ids.max() >= n_vertices:
        raise ValueError(f"vertex_ids must lie in [0, {n_vertices - 1}], got range [{ids.min()}, {ids.max()}]")
    w = np.zeros(n_vertices)
    w[ids] = 1.0
    return vertex_to_face_mask(F, w, rule=rule)


def vertex_mask_from_parts(labels, parts, part_names: Sequence[str] | None = None) -> np.ndarray:
    """Per-vertex mask of parts: 1 on the vertices labelled with any of ``parts``, 0 elsewhere.

    The one definition of a part mask in the package: :func:`mask_from_parts` carries it to faces,
    the :class:`~pandas_nb.viz.MaskEditor` unites it with a geodesic ball, and a dataset's parts are
    ``vertex_mask_from_parts(ds.labels, parts, ds.part_names)``.

    Args:
        labels: ``(n,) int`` part index per vertex (e.g. ``Dataset.labels``).
        parts: a part (int index or name) or a sequence of them; the mask is 1 on their union.
        part_names: names of the parts in label order (e.g. ``Dataset.part_names``); needed when
            ``parts`` holds names.

    Returns:
        ``(n,) float64`` with values 0 and 1.

    Raises:
        ValueError: no labels (``None``), labels that are not an (n,) integer array, no part, an
            unknown part name, or an index that no vertex carries.

    >>> vertex_mask_from_parts(np.array([0, 2, 1, 2]), [2]).tolist()
    [0.0, 1.0, 0.0, 1.0]
    """
    if labels is None:
        raise ValueError("labels is None: this mesh has no part labels")
    labels = np.asarray(labels)
    if labels.ndim != 1 or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"labels must be an (n,) integer array, got shape {labels.shape} dtype {labels.dtype}")
    if isinstance(parts, (str, int, np.integer)):
        parts = [parts]
    parts = list(parts)
    if not parts:
        raise ValueError("parts is empty: name at least one part")
    present = set(np.unique(labels).tolist())
    ids = []
    for p in parts:
        if isinstance(p, str):
            if part_names is None:
                raise ValueError(f"part {p!r} is a name but no part_names were given")
            names = list(part_names)
            if p not in names:
                raise ValueError(f"unknown part {p!r}; known parts: {names}")
            ids.append(names.index(p))
        elif isinstance(p, (int, np.integer)):
            if int(p) not in present:
                raise ValueError(f"part index {int(p)} does not occur in labels (present: {sorted(present)})")
            ids.append(int(p))
        else:
            raise ValueError(f"parts must be names or integer indices, got {p!r}")
    return np.isin(labels, ids).astype(np.float64)


def mask_from_parts(F, labels, parts, part_names: Sequence[str] | None = None, rule: str = "mean") -> np.ndarray:
    """Face mask from per-vertex part labels: :func:`vertex_mask_from_parts` carried to faces.

    Args:
        F: ``(m, 3) int`` faces.
        labels, parts, part_names: see :func:`vertex_mask_from_parts`.
        rule: see :func:`vertex_to_face_mask`.

    Returns:
        ``(m,) float64``.

    >>> F = np.array([[0, 1, 2], [1, 3, 2]])
    >>> mask_from_parts(F, np.array([0, 0, 0, 1]), "palm", part_names=["palm", "thumb"])
    array([1.        , 0.66666667])
    """
    return vertex_to_face_mask(F, vertex_mask_from_parts(labels, parts, part_names), rule=rule)


# --------------------------------------------------------------------------- geodesics


class GeodesicDistance:
    """Geodesic distances on one mesh: precompute once, then one cheap solve per source vertex.

    The *precompute, then solve* split a slider needs (a picked vertex changes, the mesh does not):
    ``method="heat"`` (heat method, Crane et al. 2013) factors libigl's
    ``heat_geodesics_precompute`` once, then each source costs one ``heat_geodesics_solve``;
    ``"exact"`` runs ``igl.exact_geodesic`` (MMP algorithm, slower, exact on the polyhedral
    surface) per source. The field of every source vertex is cached.

    Heat-method accuracy: on a regular mesh within about 2 % of the exact distance beyond a few
    edge lengths from the sources, and off by less than one edge length near them.

    Args:
        V: ``(n, 3) float`` vertices. F: ``(m, 3) int`` faces.
        method: ``"heat"`` or ``"exact"``.
        heat_t: heat method time step; ``None`` uses libigl's default (squared mean edge length).

    Calling it with vertex indices gives ``(n,) float64`` distances to the nearest of them; 0 at
    the sources, ``inf`` on connected components that hold no source.
    """

    def __init__(self, V, F, method: str = "heat", heat_t: float | None = None):
        if method not in _GEODESIC_METHODS:
            raise ValueError(f"method must be one of {_GEODESIC_METHODS}, got {method!r}")
        V, F = as_mesh_arrays(V, F, "geodesic distance")
        self.V, self.F, self.method = V.copy(), F.copy(), method
        n = len(V)
        self._referenced = np.zeros(n, dtype=bool)
        self._referenced[F.reshape(-1)] = True
        comp = np.asarray(igl.vertex_components(F))
        if comp.shape[0] < n:  # trailing unreferenced vertices
            comp = np.concatenate([comp, -1 - np.arange(n - comp.shape[0])])
        self._components = comp
        self._fields: dict[int, np.ndarray] = {}
        if method == "heat":
            self._data = igl.HeatGeodesicsData()
            if heat_t is None:
                igl.heat_geodesics_precompute(self.V, self.F, self._data)
            else:
                if not heat_t > 0:
                    raise ValueError(f"heat_t must be positive, got {heat_t}")
                igl.heat_geodesics_precompute(self.V, self.F, float(heat_t), self._data)

    def _field(self, s: int) -> np.ndarray:
        """(n,) distances from the one vertex ``s`` (cached)."""
        if s not in self._fields:
            src = np.array([s], dtype=np.int64)
            if self.method == "heat":
                d = igl.heat_geodesics_solve(self._data, src)
            else:
                empty = np.zeros(0, dtype=np.int64)
                d = igl.exact_geodesic(self.V, self.F, src, empty, np.arange(len(self.V), dtype=np.int64), empty)
            self._fields[s] = np.maximum(np.asarray(d, dtype=np.float64), 0.0)
        return self._fields[s]

    def __call__(self, sources) -> np.ndarray:
        """``(n,) float64`` distance from the vertex or vertices ``sources`` to every vertex."""
        n = len(self.V)
        src = np.unique(np.asarray(sources).reshape(-1))
        if src.size == 0:
            raise ValueError("sources is empty: give at least one vertex")
        if not np.issubdtype(src.dtype, np.integer):
            raise ValueError(f"sources must be integer vertex indices, got dtype {src.dtype}")
        src = src.astype(np.int64)
        if src.min() < 0 or src.max() >= n:
            raise ValueError(f"sources must lie in [0, {n - 1}], got range [{src.min()}, {src.max()}]")
        if not self._referenced[src].all():
            raise ValueError(f"source vertices {src[~self._referenced[src]].tolist()} belong to no face")
        # one solve per source, then the minimum: libigl's multi-source heat solve shifts the whole
        # field by the mean over the sources, which is off by up to ~30 % near them
        d = np.min([self._field(int(s)) for s in src], axis=0)
        reached = np.isin(self._components, self._components[src]) & self._referenced
        d[~reached] = np.inf
        d[src] = 0.0
        if not np.all(np.isfinite(d[reached])):
            raise ValueError("geodesic distance solve returned NaN/inf on the source's component (degenerate mesh?)")
        return d


def geodesic_distance(V, F, sources, method: str = "heat", heat_t: float | None = None) -> np.ndarray:
    """Geodesic distance from a set of source vertices to every vertex: the one-shot
    :class:`GeodesicDistance` (build the class to ask for many sources on one mesh).

    Args:
        V: ``(n, 3) float`` vertices.
        F: ``(m, 3) int`` faces.
        sources: vertex index or indices.
        method: ``"heat"`` (fast, approximate) or ``"exact"`` (MMP), see :class:`GeodesicDistance`.
        heat_t: heat method time step; ``None`` uses libigl's default (squared mean edge length).

    Returns:
        ``(n,) float64`` distances; 0 at the sources, ``inf`` on connected components that hold
        no source.
    """
    return GeodesicDistance(V, F, method=method, heat_t=heat_t)(sources)


def falloff_weights(d, radius: float, falloff: float = 0.0, profile: str = "smoothstep") -> np.ndarray:
    """Weights of a ball with a soft border, from distances.

    ``w(d) = 1`` for ``d <= radius``, ``w(d) = 0`` for ``d >= radius + falloff``, and in
    between, with ``s = (d - radius) / falloff``:

    * ``"smoothstep"``: ``w = 1 - (3 s^2 - 2 s^3)`` (C1 at both ends),
    * ``"linear"``: ``w = 1 - s``,
    * ``"cosine"``: ``w = (1 + cos(pi s)) / 2``.

    Every profile is non-increasing in ``d``. ``falloff = 0`` gives the binary ball.

    Args:
        d: ``(n,)`` distances (``inf`` allowed).
        radius: ball radius, > 0.
        falloff: width of the soft border, >= 0.
        profile: one of the names above.

    Returns:
        ``(n,) float64`` weights in ``[0, 1]``.

    >>> falloff_weights(np.array([0.0, 1.0, 1.5, 2.0, 3.0]), 1.0, 1.0, "linear")
    array([1. , 1. , 0.5, 0. , 0. ])
    """
    if not np.isfinite(radius) or radius <= 0:
        raise ValueError(f"radius must be a positive finite number, got {radius}")
    if not np.isfinite(falloff) or falloff < 0:
        raise ValueError(f"falloff must be a finite number >= 0, got {falloff}")
    if profile not in _PROFILES:
        raise ValueError(f"profile must be one of {_PROFILES}, got {profile!r}")
    d = np.asarray(d, dtype=np.float64)
    if np.any(np.isnan(d)) or np.any(d < 0):
        raise ValueError("distances must be >= 0 and not NaN")
    w = (d <= radius).astype(np.float64)
    if falloff > 0:
        band = (d > radius) & (d < radius + falloff)
        s = (d[band] - radius) / falloff
        if profile == "smoothstep":
            w[band] = 1.0 - s * s * (3.0 - 2.0 * s)
        elif profile == "linear":
            w[band] = 1.0 - s
        else:
            w[band] = 0.5 * (1.0 + np.cos(np.pi * s))
    return w


def geodesic_ball_mask(
    V,
    F,
    center,
    radius: float,
    falloff: float = 0.0,
    profile: str = "smoothstep",
    method: str | GeodesicDistance = "heat",
    rule: str = "mean",
) -> np.ndarray:
    """Face mask of a geodesic ball around one or several vertices, with an optional soft border.

    The vertex weights are :func:`falloff_weights` of the geodesic distance; they are carried
    to faces with ``rule`` (:func:`vertex_to_face_mask`). With ``falloff > 0`` this is a *soft*
    mask (the paper's future work); with ``falloff = 0`` and ``rule="min"`` or ``"max"`` it is
    binary.

    Args:
        V: ``(n, 3) float`` source vertices.
        F: ``(m, 3) int`` source faces.
        center: vertex index or indices at the centre of the ball.
        radius: geodesic radius (same units as V), > 0.
        falloff: width of the soft border, >= 0.
        profile: ``"smoothstep"``, ``"linear"`` or ``"cosine"``.
        method: ``"heat"`` or ``"exact"`` geodesics, or a :class:`GeodesicDistance` built on
            ``(V, F)`` (another heat time step, or a factorisation to reuse for many balls).
        rule: vertex -> face rule.

    Returns:
        ``(m,) float64`` mask in ``[0, 1]``.
    """
    if not np.isfinite(radius) or radius <= 0:
        raise ValueError(f"radius must be a positive finite number, got {radius}")
    if not np.isfinite(falloff) or falloff < 0:
        raise ValueError(f"falloff must be a finite number >= 0, got {falloff}")
    if isinstance(method, GeodesicDistance):
        V, F = as_mesh_arrays(V, F, "geodesic ball")
        if method.V.shape != V.shape or not np.array_equal(method.F, F) or not np.array_equal(method.V, V):
            raise ValueError("method is a GeodesicDistance of another mesh: build it on this (V, F)")
        distance = method
    else:
        distance = GeodesicDistance(V, F, method=method)
    d = distance(center)
    return vertex_to_face_mask(F, falloff_weights(d, radius, falloff, profile), rule=rule)


# --------------------------------------------------------------------------- arrays and files


def mask_from_array(mask, F, n_vertices: int, rule: str = "mean") -> np.ndarray:
    """Interpret a 1-D array as a face mask (length m) or a vertex mask (length n).

    A length-n array is carried to faces with ``rule``. When n == m the array is read as a
    per-face mask.

    Args:
        mask: ``(m,)`` or ``(n,)`` values in ``[0, 1]``.
        F: ``(m, 3) int`` source faces.
        n_vertices: n.

    Returns:
        ``(m,) float64``.
    """
    F = as_face_array(F, n_vertices, "mask_from_array")
    arr = np.asarray(mask.detach().cpu().numpy() if hasattr(mask, "detach") else mask)
    m = F.shape[0]
    if arr.ndim != 1:
        raise ValueError(f"mask must be 1-D, got shape {arr.shape}")
    if arr.shape[0] == m:
        return validate_mask(arr, m)
    if arr.shape[0] == n_vertices:
        return vertex_to_face_mask(F, arr, rule=rule)
    raise ValueError(
        f"mask has {arr.shape[0]} values; the source mesh has {m} faces and {n_vertices} vertices "
        "(give one value per face, or one per vertex)"
    )


def load_mask(path, F, n_vertices: int, rule: str = "mean") -> np.ndarray:
    """Load a mask saved with ``numpy.save`` (per face or per vertex, see :func:`mask_from_array`).

    Returns:
        ``(m,) float64``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a ``.npy`` array, or a wrong length / range.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mask file {path} does not exist")
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as err:  # pickled object arrays, .npz archives read as npy, garbage
        raise ValueError(f"mask file {path} is not a plain .npy array: {err}") from err
    if not isinstance(arr, np.ndarray):
        raise ValueError(f"mask file {path} holds an archive, not one array (use numpy.save)")
    try:
        return mask_from_array(arr, F, n_vertices, rule=rule)
    except ValueError as err:
        raise ValueError(f"mask file {path}: {err}") from err
