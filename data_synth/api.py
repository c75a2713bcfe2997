"""Public generator API: templates, random poses, named motions, partial poses.

>>> import numpy as np, data_synth
>>> T = data_synth.make_template("hand", faces=900)
>>> P = data_synth.sample_poses(T, 4, np.random.default_rng(0))
>>> T.pose(P).shape == (4, len(T.V), 3)
True
"""

from __future__ import annotations

import hashlib
import inspect
import os

import numpy as np

from pandas_nb import cache
from pandas_nb import mesh as pandas_mesh
from pandas_nb.mesh import face_normals, vertex_normals

from . import families, implicit, remesh, tissue
from .implicit import project_to_surface
from .remesh import mesh_implicit, min_angle_stats, topology_report
from .skinning import distance_weights
from .splits import check_int
from .template import Template

FAMILIES = ("hand", "body", "face")
_SPECS = {"hand": families.hand_spec, "body": families.body_spec, "face": families.face_spec}
_CACHE = {}


def family_spec(family, identity=None):
    """The :class:`data_synth.families.FamilySpec` of ``family``; ValueError for an unknown family."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; choose one of {FAMILIES}")
    if family not in _SPECS:
        raise ValueError(f"family {family!r} is not available in this version")
    return _SPECS[family](identity)


def default_faces(family):
    """Default face count of a family (hand 1538 like MANO, body and face about 5000)."""
    return family_spec(family).default_faces


def _mesh_cache_key(family, faces, identity, quality_iterations):
    """Content key of a meshed rest surface: the meshing arguments and the source of the code that
    shapes the mesh (:func:`pandas_nb.cache.content_key`): the modules ``implicit``, ``remesh`` and
    ``families``, and :mod:`pandas_nb.mesh`, whose face normals the edge flips test."""
    code = [inspect.getsource(x) for x in (implicit, remesh, families, pandas_mesh)]
    source = hashlib.sha256("".join(code).encode())
    return cache.content_key("template", family=family, faces=faces, identity=sorted(identity.items()),
                       quality_iterations=quality_iterations, source=source.hexdigest())


def _mesh_rest_surface(spec, faces, quality_iterations, cache_dir):
    if cache_dir is False:
        return mesh_implicit(spec.sdf, spec.lo, spec.hi, faces, spec.feature_size, quality_iterations)
    root = cache.default_cache_dir() if cache_dir is None else cache_dir
    key = _mesh_cache_key(spec.family, faces, spec.identity, quality_iterations)
    path = cache.entry_path(os.path.join(os.fspath(root), "data_synth"), "template", key)
    hit = cache.load(path, key, {"V": (None, 3), "F": (None, 3)})
    if hit is not None:
        V, F = hit["V"], hit["F"]
        rep = topology_report(V, F)
        if V.dtype == np.float64 and F.dtype == np.int64 and rep["edge_manifold"] and rep["euler"] == 2 and rep["n_boundary_edges"] == 0:
            return V, F
    V, F = mesh_implicit(spec.sdf, spec.lo, spec.hi, faces, spec.feature_size, quality_iterations)
    cache.save(path, key, {"V": V, "F": F})
    return V, F


def _soft_tissue(family, V, F, W, spec, rigid):
    """``(tissue, stagger)`` of a template: the family's soft tissue (:mod:`data_synth.tissue`), or
    ``(None, 0.0)`` for a rigid template or a family without it."""
    if rigid or family not in tissue.SOFT_TISSUE:
        return None, 0.0
    inner, outer, stagger = tissue.SOFT_TISSUE[family]
    fields = tissue.soft_tissue_fields(V, vertex_normals(V, F), W, spec.parents, spec.joints, spec.frames,
                                       spec.dofs, inner, outer)
    fields.flags.writeable = False
    return fields, float(stagger)


def make_template(family, faces=None, identity=None, quality_iterations=8, use_cache=True, cache_dir=None,
                  rigid=False):
    """Mesh a family's rest shape and attach its skeleton and skinning weights.

    The result is cached in memory per ``(family, faces, identity, quality_iterations)`` and is
    deterministic (same bytes every run). Its arrays are read-only; copy before editing.

    Args:
        family: "hand", "body" or "face".
        faces: target triangle count (default: the family's, see :func:`default_faces`).
        identity: dict of identity (shape) parameters, see
            ``data_synth.families.IDENTITY_RANGES[family]``; missing keys default to 1.0.
        quality_iterations: rounds of edge flips + tangential relaxation after decimation.
        use_cache: return (and store) the in-memory cached template for these arguments.
        cache_dir: folder of the on-disk cache of meshed rest surfaces (keyed by a sha256 of the
            arguments and of the generator's source; re-checked on load). None: ``$PANDAS_NB_CACHE``
            or ``~/.cache/pandas_nb`` (see :func:`pandas_nb.cache.default_cache_dir`); False: off.
        rigid: no soft tissue and straight motions (the control family on which polar Jacobian
            interpolation is exact; :mod:`data_synth.tissue`). The face family is the same either way.

    Returns:
        :class:`data_synth.template.Template`.

    Raises:
        ValueError: unknown family, faces too small (or not a positive integer), bad identity.
    """
    spec = family_spec(family, identity)
    if faces is None:
        faces = spec.default_faces
    faces = check_int("faces", faces, 4)
    if not isinstance(rigid, (bool, np.bool_)):
        raise ValueError(f"rigid must be True or False, got {rigid!r}")
    key = (family, int(faces), tuple(sorted(spec.identity.items())), int(quality_iterations), bool(rigid))
    if use_cache and key in _CACHE:
        return _CACHE[key]
    V, F = _mesh_rest_surface(spec, int(faces), int(quality_iterations), cache_dir)
    if spec.region_weights is not None:
        W = spec.region_weights(V)
    else:
        D = np.stack([f(V) for f in spec.part_sdfs], 1)
        W = distance_weights(D, spec.blend_width)
    disp = np.stack([fn(V, W) for fn in spec.displacement_fns]) if spec.displacement_fns else np.zeros((0,) + V.shape)
    fields, stagger = _soft_tissue(family, V, F, W, spec, rigid)
    T = Template(
        family=family, V=V, F=F, weights=W, part_names=list(spec.part_names), parents=spec.parents.astype(np.int64),
        joints=spec.joints, frames=spec.frames, dofs=list(spec.dofs), displacements=disp,
        part_groups=dict(spec.part_groups), motions=dict(spec.motions), identity=dict(spec.identity), sdf=spec.sdf,
        tissue=fields, stagger=stagger,
    )
    for a in (T.V, T.F, T.weights, T.parents, T.joints, T.frames, T.displacements):
        a.flags.writeable = False
    if use_cache:
        _CACHE[key] = T
    return T


def self_intersects(V, F, eps=None):
    """Cheap self-intersection test of a closed mesh by generalized winding numbers.

    A point just outside the surface (each vertex pushed by ``eps`` along its normal) has winding
    number 0 on an embedded surface and about 1 where one part has entered another.

    Args:
        V: (n, 3) float64. F: (m, 3) int64 outward oriented. eps: offset (default: 5% of the mean edge length).

    Returns:
        bool.
    """
    import igl

    V = np.ascontiguousarray(V, float)
    F = np.ascontiguousarray(F, np.int64)
    if eps is None:
        E = V[F[:, [1, 2, 0]]] - V[F]
        eps = 0.05 * np.linalg.norm(E, axis=2).mean()
    N = igl.per_vertex_normals(V, F)
    w = igl.fast_winding_number(V, F, V + eps * N)
    return bool((w > 0.5).any())


def sample_poses(template, n, rng, spread=1.0, reject_intersections=True, max_tries=50):
    """Random pose parameters, uniform within ``spread`` times the joint limits.

    Args:
        template: :class:`Template`. n: number of poses (>= 0).
        rng: ``numpy.random.Generator``.
        spread: in (0, 1]; 1 samples the full limits.
        reject_intersections: resample poses that :func:`self_intersects` (up to ``max_tries``
            rounds; remaining ones raise ValueError).

    Returns:
        (n, P) float64 parameters.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator, e.g. np.random.default_rng(seed)")
    if not (0 < spread <= 1):
        raise ValueError(f"spread must be in (0, 1], got {spread}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    lim = template.limits * spread
    out = rng.uniform(lim[:, 0], lim[:, 1], size=(n, template.n_params))
    if not reject_intersections or n == 0:
        return out
    todo = np.arange(n)
    for _ in range(max_tries):
        X = template.pose(out[todo])
        bad = np.array([self_intersects(x, template.F) for x in X], bool)
        todo = todo[bad]
        if len(todo) == 0:
            return out
        out[todo] = rng.uniform(lim[:, 0], lim[:, 1], size=(len(todo), template.n_params))
    raise ValueError(f"could not sample {len(todo)} non-intersecting poses in {max_tries} rounds; lower spread")


def motion_names(template):
    """Names of the template's motions."""
    return sorted(template.motions)


def _keyframes(template, name):
    """The (k, P) keyframes of motion ``name``; ValueError naming the known ones otherwise."""
    if name not in template.motions:
        raise ValueError(f"unknown motion {name!r} for family {template.family!r}; known: {motion_names(template)}")
    return template.motions[name]


def sequence_params(template, name, frames):
    """(frames, P) parameters of motion ``name`` at ``t = linspace(0, 1, frames)``.

    The motion's keyframes ``K (k, P)`` (first = rest) sit at ``t = i / (k - 1)``. Between two
    keyframes every joint angle (and deformer amplitude) goes from one value to the next linearly in
    its own time window (:func:`data_synth.tissue.staggered`): proximal joints first, distal joints
    last, by the template's ``stagger``; a rigid template (``stagger = 0``) moves every dof along the
    straight line. This is the ground truth "natural interpolation" the course compares methods
    against.
    """
    K = _keyframes(template, name)
    if not isinstance(frames, (int, np.integer)) or frames < 2:
        raise ValueError(f"frames must be an integer >= 2, got {frames!r}")
    t = np.linspace(0, 1, frames)
    if template.stagger == 0.0:
        tk = np.linspace(0, 1, len(K))
        return np.stack([np.interp(t, tk, K[:, j]) for j in range(K.shape[1])], 1)
    depths = template.dof_depths
    out = np.empty((frames, K.shape[1]))
    for f, tf in enumerate(t):
        seg = min(int(np.floor(tf * (len(K) - 1))), len(K) - 2)
        u = tf * (len(K) - 1) - seg
        a, b = K[seg], K[seg + 1]
        out[f] = a + tissue.staggered(u, depths, a != b, template.stagger) * (b - a)
    return out


def keyframe_frames(template, name, frames):
    """The smallest frame count ``>= frames`` at which every keyframe of motion ``name`` falls on a
    frame: ``(k - 1) * ceil((frames - 1) / (k - 1)) + 1`` for ``k`` keyframes (9 frames for 2, 3 or 5
    keyframes; 10 for 4)."""
    k = len(_keyframes(template, name)) - 1
    return k * int(np.ceil((int(frames) - 1) / k)) + 1


def motion_keyframes(template, frames):
    """Frame indices of the keyframes of every motion of ``template`` sampled at ``frames`` frames:
    name -> list (first 0, last ``frames - 1``), for the motions whose keyframes fall on frames
    (``frames - 1`` a multiple of their keyframe count minus one; see :func:`keyframe_frames`)."""
    out = {}
    for name, K in template.motions.items():
        step, rem = divmod(int(frames) - 1, len(K) - 1)
        if rem == 0 and step > 0:
            out[name] = [i * step for i in range(len(K))]
    return out


def sequence(template, name, frames):
    """Motion ``name`` sampled at ``frames`` times.

    Returns:
        params (frames, P) float64, V (frames, n, 3) float64 (frame 0 is the rest shape).
    """
    P = sequence_params(template, name, frames)
    return P, template.pose(P)


def partial_pose(template, params, parts):
    """Apply a target pose only to the degrees of freedom of ``parts``.

    The other parameters are reset to rest. Descendants of ``parts`` follow rigidly, so the moved
    region is the support of the weights of ``template.affected_parts(parts)``; every vertex whose
    weight on those parts is 0 stays exactly where it is in the rest shape.

    Args:
        template: :class:`Template`. params: (P,) target pose. parts: part or group names.

    Returns:
        params_partial (P,) float64, V (n, 3) float64, mask (n,) float64 = weight on the affected parts.
    """
    p = template.check_params(params)[0]
    keep = template.dof_mask(parts)
    q = np.where(keep, p, 0.0)
    return q, template.pose(q), template.part_mask(parts)


def template_report(template):
    """Topology summary (see :func:`data_synth.remesh.topology_report`) plus the min-angle statistics."""
    rep = topology_report(template.V, template.F)
    rep.update({f"min_angle_{k}": v for k, v in min_angle_stats(template.V, template.F).items()})
    return rep


def with_identity(template, identity, projection_iterations=4, smoothing=5):
    """The template re-shaped to another identity, keeping its connectivity (registered identities).

    Every vertex is moved by the map between the two families' meshing boxes (global and
    per-axis scale), plus the skinning-weighted displacement of the joints
    (``x += sum_j w_j (p'_j - p_j)``, so phalanges follow their joints when lengths change), and
    then projected onto the new implicit surface by Newton steps (this applies the radius and
    width changes). Weights, labels and displacement fields are recomputed at the new positions.

    Args:
        template: :class:`Template` (any identity). identity: dict, see :func:`make_template`.
        projection_iterations: Newton steps per projection. smoothing: displacement smoothing rounds.

    Returns:
        :class:`Template` with the same ``F`` and vertex count; ValueError when the re-shaped
        mesh would fold (a face normal turning by more than 90 degrees).
    """
    old = family_spec(template.family, template.identity)
    new = family_spec(template.family, identity)
    scale = (new.hi - new.lo) / (old.hi - old.lo)
    X0 = new.lo + (template.V - old.lo) * scale
    X = X0
    if len(old.part_sdfs):
        X = X + template.weights @ (new.joints - (new.lo + (old.joints - old.lo) * scale))
    X = project_to_surface(new.sdf, X, iterations=projection_iterations)
    # smooth the displacement field (uniform Laplacian, Jacobi steps) and project again: removes
    # the kinks that the projection leaves where the joint translations differ between parts
    E = np.concatenate([template.F[:, [0, 1]], template.F[:, [1, 2]], template.F[:, [2, 0]]])
    cnt = np.bincount(E[:, 0], minlength=len(X)).astype(float)[:, None]
    for _ in range(smoothing):
        D = X - X0
        avg = np.zeros_like(D)
        np.add.at(avg, E[:, 0], D[E[:, 1]])
        X = project_to_surface(new.sdf, X0 + 0.5 * D + 0.5 * avg / cnt, iterations=projection_iterations)
    n0 = face_normals(template.V, template.F)
    n1 = face_normals(X, template.F)
    if ((n0 * n1).sum(1) < 0).any():
        raise ValueError(f"identity {identity} folds the {template.family} mesh; choose values closer to 1")
    if new.region_weights is not None:
        W = new.region_weights(X)
    else:
        W = distance_weights(np.stack([f(X) for f in new.part_sdfs], 1), new.blend_width)
    disp = np.stack([fn(X, W) for fn in new.displacement_fns]) if new.displacement_fns else np.zeros((0,) + X.shape)
    fields, _ = _soft_tissue(template.family, X, template.F, W, new, template.tissue is None)
    T = Template(
        family=template.family, V=X, F=template.F, weights=W, part_names=list(new.part_names),
        parents=new.parents.astype(np.int64), joints=new.joints, frames=new.frames, dofs=list(new.dofs),
        displacements=disp, part_groups=dict(new.part_groups), motions=dict(new.motions),
        identity=dict(new.identity), sdf=new.sdf, tissue=fields,
        stagger=template.stagger,  # the template's own timing (it may differ from the family's)
    )
    for a in (T.V, T.weights, T.joints, T.frames, T.displacements):
        a.flags.writeable = False
    return T
