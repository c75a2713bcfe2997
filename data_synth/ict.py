"""The ICT FaceKit face as a dataset with ground truth (``python -m data_synth make --family ict_face``).

The shipped face (:func:`pandas_nb.data.load_ict_face`: neutral ``(9409, 3)``, 18460 triangles,
57 blendshapes as vertex offsets) is posed linearly: ``X = neutral + sum_k w_k delta_k``. The
dataset has

- random sparse poses (:func:`sample_blendshape_weights`): 2 to 6 active blendshapes, weights in
  ``[0.1, 1]`` (``mouthClose``: that times the weight of ``jawOpen``); a left/right pair is active
  on both sides with the same weight half of the time;
- the symmetric targets ``delta_L + delta_R`` of every left/right pair at weight 1 (test split);
- the true partial poses ``neutral + delta_L`` and ``neutral + delta_R`` of each symmetric target
  with their masks (:func:`side_masks`), in the partial-pose format of data_synth.

A blendshape pose is linear in the weights, so the straight line between two poses in vertex
space is the path of linearly interpolated weights: linear interpolation is exact along it, and
no sequences are stored.

>>> import numpy as np
>>> from pandas_nb.data import load_ict_face
>>> face = load_ict_face()
>>> W = sample_blendshape_weights(face, 3, np.random.default_rng(0))
>>> W.shape, bool(((W > 0).sum(1) >= 2).all()), bool((W <= 1).all())
((3, 57), True, True)
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from importlib import resources

import numpy as np
from tqdm.auto import tqdm

from pandas_nb.dataset import save_dataset, save_npz
from pandas_nb.mesh import bounding_box_diagonal

from .splits import check_int, split_indices

ICT_FAMILY = "ict_face"
LICENSE_FILE = "LICENSE-ICT-FaceKit-MIT.txt"

#: blendshape groups (names without the side suffix) of opposite motions: at most one per pose
EXCLUSIVE = (("jawLeft", "jawRight"), ("mouthLeft", "mouthRight"), ("eyeLookUp", "eyeLookDown"),
             ("eyeLookIn", "eyeLookOut"), ("eyeBlink", "eyeWide"), ("browDown", "browInnerUp", "browOuterUp"),
             ("mouthSmile", "mouthFrown"))
#: blendshapes made to correct another: active only with it, with at most its weight. ``mouthClose``
#: closes the lips of an open jaw; alone it pushes the lips through each other.
DEPENDENT = {"mouthClose": "jawOpen"}


@dataclass(frozen=True)
class Control:
    """One thing a pose can activate: a single blendshape, or a left/right pair (``shapes`` = (L, R))."""

    name: str
    shapes: tuple


def blendshape_controls(face, min_offset=1e-3):
    """The controls of ``face`` and the blendshapes left out.

    Names ``X_L`` with a matching ``X_R`` form the pair ``X``; every other name is a single control.
    A blendshape whose largest vertex offset is below ``min_offset`` times the bounding-box
    diagonal of the neutral face is left out (in the shipped face: ``PupilDilate_L`` and ``_R``, at
    most 0.005 on a diagonal of 37.9: the pupils are not part of the skin mesh); a pair with one
    side left out is left out.

    Returns:
        (list of :class:`Control`, sorted list of excluded names).
    """
    names = [str(x) for x in face.names]
    big = np.linalg.norm(face.deltas, axis=2).max(1) >= min_offset * bounding_box_diagonal(face.neutral)
    index = {nm: i for i, nm in enumerate(names)}
    controls, excluded, seen = [], [], set()
    for i, nm in enumerate(names):
        if nm in seen:
            continue
        stem, side = (nm[:-2], nm[-1]) if nm[-2:] in ("_L", "_R") else (nm, None)
        if side is not None and f"{stem}_L" in index and f"{stem}_R" in index:
            pair = (index[f"{stem}_L"], index[f"{stem}_R"])
            seen.update(names[j] for j in pair)
            if big[list(pair)].all():
                controls.append(Control(stem, pair))
            else:
                excluded += [names[j] for j in pair]
        elif big[i]:
            controls.append(Control(nm, (i,)))
        else:
            excluded.append(nm)
    return controls, sorted(excluded)


def sample_blendshape_weights(face, n, rng, active=(2, 6), weight_range=(0.1, 1.0), p_together=0.5, controls=None):
    """Random sparse blendshape weights.

    Per pose, the number of active blendshapes ``k`` is uniform in ``active``. Controls
    (:func:`blendshape_controls`) are drawn one at a time, uniformly among those that fit: not yet
    drawn, not in an :data:`EXCLUSIVE` group with a drawn one, :data:`DEPENDENT` ones only after
    what they depend on. A single control gets a weight uniform in ``weight_range`` (a dependent
    one: that times its parent's weight). A pair is active on both sides with one weight with
    probability ``p_together`` (when two more shapes fit), else on one side drawn at random.
    Drawing stops at ``k`` active shapes (or when nothing fits).

    Args:
        face: :class:`pandas_nb.data.ICTFace`. n: number of poses. rng: ``numpy.random.Generator``.
        active: (lo, hi) inclusive range of the number of active blendshapes, 1 <= lo <= hi.
        weight_range: (lo, hi) with 0 < lo <= hi <= 1. p_together: in [0, 1].
        controls: list of :class:`Control` (default: :func:`blendshape_controls` of ``face``).

    Returns:
        (n, B) float64 weights (B = number of blendshapes).
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError("rng must be a numpy.random.Generator, e.g. np.random.default_rng(seed)")
    lo, hi = (int(a) for a in active)
    if not 1 <= lo <= hi:
        raise ValueError(f"active must be (lo, hi) with 1 <= lo <= hi, got {active!r}")
    wlo, whi = (float(a) for a in weight_range)
    if not 0 < wlo <= whi <= 1:
        raise ValueError(f"weight_range must be (lo, hi) with 0 < lo <= hi <= 1, got {weight_range!r}")
    if not 0 <= p_together <= 1:
        raise ValueError(f"p_together must be in [0, 1], got {p_together!r}")
    if controls is None:
        controls = blendshape_controls(face)[0]
    group = {name: g for g in EXCLUSIVE for name in g}
    by_name = {c.name: c for c in controls}
    W = np.zeros((int(n), len(face.names)))
    for b in range(int(n)):
        slots = int(rng.integers(lo, hi + 1))
        drawn = set()
        while slots > 0:
            blocked = {x for d in drawn for x in group.get(d, ())}
            fits = [c for c in controls if c.name not in drawn and c.name not in blocked
                    and (c.name not in DEPENDENT or DEPENDENT[c.name] in drawn)]
            if not fits:
                break
            c = fits[int(rng.integers(len(fits)))]
            drawn.add(c.name)
            if len(c.shapes) == 2 and slots >= 2 and rng.random() < p_together:
                W[b, list(c.shapes)] = rng.uniform(wlo, whi)
                slots -= 2
                continue
            k = c.shapes[int(rng.integers(2))] if len(c.shapes) == 2 else c.shapes[0]
            w = rng.uniform(wlo, whi)
            if c.name in DEPENDENT:
                w *= W[b, by_name[DEPENDENT[c.name]].shapes[0]]
            W[b, k] = w
            slots -= 1
    return W


def blendshape_pose(face, weights):
    """(n, 3) float64 ``neutral + sum_k w_k delta_k`` over the nonzero weights, in blendshape order.

    The sum is taken in a fixed order without BLAS, so the same weights give the same bits.
    """
    w = np.asarray(weights, float)
    if w.shape != (len(face.names),):
        raise ValueError(f"weights must have shape ({len(face.names)},), got {w.shape}")
    X = np.array(face.neutral, float)
    for k in np.flatnonzero(w):
        X += w[k] * face.deltas[k]
    return X


def side_masks(delta_L, delta_R, tol=1e-3):
    """Masks of the two halves of a left/right pair.

    With ``a = |delta_L|`` and ``b = |delta_R|`` per vertex, the region the pair moves is
    ``a + b > tol * max(a + b)``; there the left mask is ``a / (a + b)`` and the right one
    ``b / (a + b)``, and both are 0 outside. In the shipped face the two halves of a pair are
    nearly parallel at each vertex, so ``mask_L * (delta_L + delta_R)`` gives back ``delta_L``: to
    0.15% of its largest offset for 16 of the 21 pairs (the tolerance sets that floor), 0.8% to 5%
    for the others (docs/data_synth.md). The masks fall from 1 to 0 across a band about 4 wide
    around the midline ``x = 0``.

    Args:
        delta_L, delta_R: (n, 3) offsets. tol: relative threshold of the region.

    Returns:
        (mask_L (n,), mask_R (n,)) float64 in [0, 1].
    """
    a = np.linalg.norm(delta_L, axis=1)
    b = np.linalg.norm(delta_R, axis=1)
    t = a + b
    region = t > tol * t.max()
    safe = np.where(region, t, 1.0)
    return np.where(region, a / safe, 0.0), np.where(region, b / safe, 0.0)


def make_ict_dataset(n, seed, out, active=(2, 6), weight_range=(0.1, 1.0), p_together=0.5, mask_tol=1e-3,
                     progress=True):
    """Write the ICT face dataset folder (format: :mod:`pandas_nb.dataset`).

    Shapes ``0..n-1``: the neutral face (shape 0, the source) and ``n - 1`` random poses
    (:func:`sample_blendshape_weights`), split about 80/10/10 with the neutral in train. Shapes
    ``n..n+P-1``: the symmetric target (both sides at weight 1) of each of the P left/right pairs,
    all in test. ``partials/partials.npz`` holds, for each pair, ``neutral + delta_L`` and
    ``neutral + delta_R`` with :func:`side_masks`, each item pointing at its symmetric target
    (``pose_index``). ``params (N, 57)`` are the blendshape weights (``dof_names``). No sequences
    (blendshape paths are linear in vertex space) and no scans. The ICT FaceKit license is copied
    beside the data. Same arguments, same bytes.

    Args:
        n: number of shapes before the symmetric targets (>= 3). seed: int >= 0. out: folder.
        active, weight_range, p_together: see :func:`sample_blendshape_weights`.
        mask_tol: see :func:`side_masks`.

    Returns:
        str, the output folder.
    """
    from pandas_nb.data import load_ict_face

    n = check_int("n", n, 0)
    seed = check_int("seed", seed, 0)
    face = load_ict_face()
    names = [str(x) for x in face.names]
    controls, excluded = blendshape_controls(face)
    rng = np.random.default_rng(seed)
    splits = split_indices(n, rng)
    W = np.zeros((n, len(names)))
    W[1:] = sample_blendshape_weights(face, n - 1, rng, active, weight_range, p_together, controls)
    pairs = [c for c in controls if len(c.shapes) == 2]
    S = np.zeros((len(pairs), len(names)))
    for p, c in enumerate(pairs):
        S[p, list(c.shapes)] = 1.0
    W = np.concatenate([W, S]).astype(np.float32).astype(np.float64)  # the stored weights are the truth
    splits["test"] = sorted(splits["test"] + list(range(n, n + len(pairs))))
    V = np.empty((len(W),) + face.neutral.shape, np.float32)
    for b in tqdm(range(len(W)), desc="ict_face poses", disable=not progress):
        V[b] = blendshape_pose(face, W[b])
    items, PV, PP, PM = [], [], [], []
    for p, c in enumerate(pairs):
        masks = side_masks(face.deltas[c.shapes[0]], face.deltas[c.shapes[1]], mask_tol)
        for side, k, m in zip("LR", c.shapes, masks):
            w = np.zeros(len(names))
            w[k] = 1.0
            items.append({"name": names[k], "parts": [names[k]], "affected_parts": [names[k]], "pair": c.name,
                          "side": side, "pose_index": int(n + p), "row": len(items)})
            PV.append(blendshape_pose(face, w))
            PP.append(w)
            PM.append(m)
    os.makedirs(os.path.join(out, "partials"), exist_ok=True)
    partials = {"file": "partials/partials.npz", "items": items}
    save_npz(os.path.join(out, partials["file"]), {"V": np.array(PV, np.float32), "params": np.array(PP, np.float32),
                                                  "mask": np.array(PM, np.float32)})
    src = resources.files("pandas_nb.data") / "ict_face" / LICENSE_FILE
    with resources.as_file(src) as f:
        shutil.copyfile(f, os.path.join(out, LICENSE_FILE))
    meta = {
        "seed": int(seed), "dof_names": names,
        "generator": {"name": "data_synth", "model": "ICT FaceKit (USC Institute for Creative Technologies), MIT license",
                      "license_file": LICENSE_FILE, "n": int(n), "faces": int(len(face.faces)),
                      "vertices": int(len(face.neutral)), "active": [int(a) for a in active],
                      "weight_range": [float(a) for a in weight_range], "p_together": float(p_together),
                      "excluded": excluded, "exclusive": [list(g) for g in EXCLUSIVE], "dependent": dict(DEPENDENT),
                      "mask_tolerance": float(mask_tol),
                      "symmetric_targets": {c.name: int(n + p) for p, c in enumerate(pairs)}},
        "sequences": {}, "partials": partials, "scans": [],
    }
    save_dataset(out, V, face.faces, splits, source_index=0, family=ICT_FAMILY, params=W, meta_extra=meta)
    return out
