"""Family descriptions: implicit geometry, skeleton, degrees of freedom, limits and motions.

Each ``*_spec(identity)`` returns a :class:`FamilySpec`; :func:`data_synth.make_template` meshes
it. Units: the hand is about 1 long (wrist to middle fingertip), the body about 1.7 tall, the
head about 1 tall. Axes: hand x along the fingers, y toward the thumb, z dorsal; body and face
y up, z forward (the face looks along +z), x to the subject's left.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .implicit import ellipsoid, round_cone, smooth_union
from .skinning import frame_from
from .template import Dof


@dataclass
class FamilySpec:
    """Everything needed to build a template (see :func:`data_synth.make_template`).

    ``part_sdfs[j]`` is the implicit primitive of part j used for skinning distances;
    ``sdf`` is the whole surface; ``displacement_fns`` map rest vertices (n,3) and region weights
    (n,J) to (n,3) fields for the "disp" dofs.
    """

    family: str
    part_names: list
    parents: np.ndarray
    joints: np.ndarray
    frames: np.ndarray
    part_sdfs: list
    sdf: object
    lo: np.ndarray
    hi: np.ndarray
    feature_size: float
    blend_width: float
    dofs: list
    default_faces: int
    part_groups: dict = field(default_factory=dict)
    motions: dict = field(default_factory=dict)
    displacement_fns: list = field(default_factory=list)
    identity: dict = field(default_factory=dict)
    region_weights: object = None


IDENTITY_RANGES = {
    "hand": {"scale": (0.9, 1.1), "finger_length": (0.88, 1.12), "finger_width": (0.88, 1.12), "palm_width": (0.92, 1.08)},
    "body": {"scale": (0.92, 1.08), "limb_length": (0.9, 1.1), "girth": (0.85, 1.15), "shoulder_width": (0.9, 1.1)},
    "face": {"scale": (0.92, 1.08), "width": (0.9, 1.1), "nose": (0.8, 1.2), "jaw_width": (0.9, 1.1)},
}


def check_identity(family, identity):
    """Identity dict with defaults (1.0) filled in; ValueError on unknown keys or out-of-range values."""
    ranges = IDENTITY_RANGES[family]
    out = {k: 1.0 for k in ranges}
    for k, v in dict(identity or {}).items():
        if k not in ranges:
            raise ValueError(f"unknown identity parameter {k!r} for family {family!r}; known: {sorted(ranges)}")
        lo, hi = ranges[k]
        if not (lo <= float(v) <= hi):
            raise ValueError(f"identity[{k!r}] = {v} is outside [{lo}, {hi}]")
        out[k] = float(v)
    return out


def sample_identity(family, rng, spread=1.0):
    """Random identity dict for ``family``: each parameter uniform in ``spread`` times its range around 1."""
    if family not in IDENTITY_RANGES:
        raise ValueError(f"unknown family {family!r}; known: {sorted(IDENTITY_RANGES)}")
    out = {}
    for k, (lo, hi) in IDENTITY_RANGES[family].items():
        out[k] = float(1.0 + spread * (rng.uniform(lo, hi) - 1.0))
    return out


def _union(ds, k):
    d = ds[0]
    for e in ds[1:]:
        d = smooth_union(d, e, k)
    return d


def _chain_keyframes(n_params, pairs):
    """(P,) vector with ``pairs`` {index: value} set."""
    x = np.zeros(n_params)
    for i, v in pairs.items():
        x[i] = v
    return x


# ---------------------------------------------------------------------------------------- hand
def hand_spec(identity=None):
    """Right hand: forearm stub (root), palm (wrist joint), five fingers of three phalanges.

    Parts (16 + forearm): ``forearm, palm, thumb_1..3, index_1..3, middle_1..3, ring_1..3,
    pinky_1..3``. Dofs: wrist flexion/abduction, per finger MCP flexion+abduction, PIP and DIP
    flexion; the thumb CMC has flexion+abduction about its own (oblique) axes, then MCP and IP
    flexion. Limits keep fingers apart (abduction fans outward) and fingertips off the palm.
    """
    idn = check_identity("hand", identity)
    s, fl, fw, pw = idn["scale"], idn["finger_length"], idn["finger_width"], idn["palm_width"]
    names, parents, joints, frames, prims, dofs = [], [], [], [], [], []

    def add(name, parent, pos, frame, prim, palmar_offset=0.0):
        # the pivot sits toward the flexion side: the crease then folds less into the parent
        names.append(name)
        parents.append(names.index(parent) if parent else -1)
        joints.append((np.asarray(pos, float) - palmar_offset * frame[:, 2]) * s)
        frames.append(frame)
        prims.append(prim)
        return len(names) - 1

    X = np.eye(3)
    fore = add("forearm", None, (-0.17, 0, 0), X, ("cone", (-0.17, 0, 0), (0.0, 0, 0), 0.085, 0.08))
    # palm: fused metacarpals
    fingers = {  # y at MCP, x at MCP, rest fan angle, lengths, base radius
        "index": (0.152, 0.41, 0.07, (0.22, 0.13, 0.10), 0.037),
        "middle": (0.050, 0.43, 0.0, (0.25, 0.15, 0.11), 0.038),
        "ring": (-0.052, 0.41, -0.07, (0.23, 0.14, 0.10), 0.036),
        "pinky": (-0.150, 0.37, -0.15, (0.17, 0.11, 0.09), 0.032),
    }
    meta = []
    for nm, (y, x, fan, lens, r) in fingers.items():
        meta.append(((0.03, 0.42 * y * pw, 0.0), (x, y * pw, 0.0), 0.05 * fw, 0.048 * fw))
    palm = add("palm", "forearm", (0.0, 0, 0), frame_from((1, 0, 0), (0, 0, -1)), ("cones", meta))
    dofs += [Dof("wrist_flex", palm, "rot", 1, -0.5, 0.6), Dof("wrist_abd", palm, "rot", 2, -0.3, 0.22)]
    # thumb, own axes
    cmc = np.array([0.05, 0.09 * pw, -0.03])
    dirs = [np.array(v) / np.linalg.norm(v) for v in ((0.55, 0.65, -0.35), (0.72, 0.58, -0.3), (0.82, 0.5, -0.25))]
    lens = np.array([0.19, 0.14, 0.11]) * fl
    rads = np.array([0.048, 0.041, 0.036, 0.029]) * fw
    palmar = (0.1, -0.8, -0.6)
    p = cmc
    parent = "palm"
    for i in range(3):
        q = p + lens[i] * dirs[i]
        j = add(f"thumb_{i + 1}", parent, p, frame_from(dirs[i], palmar), ("cone", p, q, rads[i], rads[i + 1]), 0.5 * rads[i])
        parent = f"thumb_{i + 1}"
        p = q
    t1 = names.index("thumb_1")
    dofs += [
        Dof("thumb_cmc_flex", t1, "rot", 1, -0.2, 0.45),
        Dof("thumb_cmc_abd", t1, "rot", 2, -0.25, 0.35),
        Dof("thumb_mcp_flex", t1 + 1, "rot", 1, 0.0, 0.6),
        Dof("thumb_ip_flex", t1 + 2, "rot", 1, -0.15, 0.8),
    ]
    abd_lim = {"index": (-0.03, 0.25), "middle": (-0.04, 0.04), "ring": (-0.2, 0.03), "pinky": (-0.35, 0.03)}
    for nm, (y, x, fan, flen, r) in fingers.items():
        d = np.array([np.cos(fan), np.sin(fan), 0.0])
        p = np.array([x, y * pw, 0.0])
        rr = np.array([1.0, 0.93, 0.86, 0.78]) * r * fw
        parent = "palm"
        for i in range(3):
            q = p + flen[i] * fl * d
            add(f"{nm}_{i + 1}", parent, p, frame_from(d, (0, 0, -1)), ("cone", p, q, rr[i], rr[i + 1]), 0.5 * rr[i])
            parent = f"{nm}_{i + 1}"
            p = q
        j1 = names.index(f"{nm}_1")
        dofs += [
            Dof(f"{nm}_mcp_flex", j1, "rot", 1, -0.2, 1.3),
            Dof(f"{nm}_mcp_abd", j1, "rot", 2, *abd_lim[nm]),
            Dof(f"{nm}_pip_flex", j1 + 1, "rot", 1, 0.0, 1.5),
            Dof(f"{nm}_dip_flex", j1 + 2, "rot", 1, 0.0, 0.9),
        ]

    part_sdfs = [_prim_fn(pr, s) for pr in prims]

    def sdf(P):
        d_fore = part_sdfs[0](P)
        d = smooth_union(d_fore, part_sdfs[1](P), 0.05 * s)
        for j in range(2, len(part_sdfs)):
            d = smooth_union(d, part_sdfs[j](P), (0.035 if parents[j] == 1 else 0.012) * s)
        return d

    groups = {nm: [f"{nm}_{i}" for i in (1, 2, 3)] for nm in ("thumb", "index", "middle", "ring", "pinky")}
    groups["fingers"] = [n for g in ("index", "middle", "ring", "pinky") for n in groups[g]]
    groups["hand"] = ["palm"] + groups["thumb"] + groups["fingers"]
    P = len(dofs)
    ix = {d.name: k for k, d in enumerate(dofs)}
    fist = {}
    for nm in ("index", "middle", "ring", "pinky"):
        fist.update({ix[f"{nm}_mcp_flex"]: 1.25, ix[f"{nm}_pip_flex"]: 1.4, ix[f"{nm}_dip_flex"]: 0.8})
    fist.update({ix["thumb_cmc_flex"]: 0.2, ix["thumb_mcp_flex"]: 0.3, ix["thumb_ip_flex"]: 0.3})
    point = {k: v for k, v in fist.items() if not dofs[k].name.startswith("index")}
    spread = {ix["index_mcp_abd"]: 0.22, ix["middle_mcp_abd"]: 0.0, ix["ring_mcp_abd"]: -0.18, ix["pinky_mcp_abd"]: -0.32, ix["thumb_cmc_abd"]: 0.3}
    pinch = {ix["thumb_cmc_flex"]: 0.4, ix["thumb_cmc_abd"]: -0.1, ix["thumb_mcp_flex"]: 0.4, ix["thumb_ip_flex"]: 0.4,
             ix["index_mcp_flex"]: 0.9, ix["index_pip_flex"]: 0.9, ix["index_dip_flex"]: 0.5}
    wave_a = {ix["wrist_abd"]: 0.22, ix["wrist_flex"]: -0.2}
    wave_b = {ix["wrist_abd"]: -0.3, ix["wrist_flex"]: -0.2}
    kf = lambda *ds: np.stack([_chain_keyframes(P, d) for d in ({},) + ds])  # noqa: E731
    motions = {
        "fist": kf(fist),
        "point": kf(point),
        "spread": kf(spread),
        "pinch": kf(pinch),
        "wave": kf(wave_a, wave_b, wave_a, wave_b),
    }
    lo = np.array([-0.32, -0.42, -0.32]) * s
    hi = np.array([1.05, 0.5, 0.2]) * s
    return FamilySpec(
        family="hand", part_names=names, parents=np.array(parents), joints=np.array(joints),
        frames=np.array(frames), part_sdfs=part_sdfs, sdf=sdf, lo=lo, hi=hi,
        feature_size=0.026 * s * fw, blend_width=0.02 * s, dofs=dofs, default_faces=1538,
        part_groups=groups, motions=motions, identity=idn,
    )


def _prim_fn(prim, s):
    kind = prim[0]
    if kind == "cone":
        _, a, b, ra, rb = prim
        a, b = np.asarray(a, float) * s, np.asarray(b, float) * s
        return lambda P, a=a, b=b, ra=ra * s, rb=rb * s: round_cone(P, a, b, ra, rb)
    if kind == "cones":
        cs = [(np.asarray(a, float) * s, np.asarray(b, float) * s, ra * s, rb * s) for a, b, ra, rb in prim[1]]

        def f(P, cs=cs):
            return _union([round_cone(P, *c) for c in cs], 0.04 * s)

        return f
    if kind == "ellipsoid":
        _, c, r, R = prim
        return lambda P, c=np.asarray(c, float) * s, r=np.asarray(r, float) * s, R=R: ellipsoid(P, c, r, R)
    raise ValueError(kind)
