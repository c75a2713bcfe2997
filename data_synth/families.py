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
from .skinning import frame_from, wendland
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


class _Parts:
    """The parts of an articulated family in the order they are declared (parents first)."""

    def __init__(self, scale):
        self.scale = scale
        self.names, self.parents, self.joints, self.frames, self.prims = [], [], [], [], []

    def add(self, name, parent, pos, frame, prim, offset=0.0):
        """Declare part ``name`` under ``parent`` (a declared name, or None for the root) with its
        frame (columns: local axes) and primitive. Its pivot is ``pos`` moved by ``offset`` against
        the frame's z axis, toward the flexion side (the crease then folds less into the parent),
        and scaled by the identity's scale. Returns the part's index."""
        self.names.append(name)
        self.parents.append(self.names.index(parent) if parent else -1)
        self.joints.append((np.asarray(pos, float) - offset * frame[:, 2]) * self.scale)
        self.frames.append(frame)
        self.prims.append(prim)
        return len(self.names) - 1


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
    parts = _Parts(s)
    add, dofs = parts.add, []
    names, parents, joints, frames, prims = parts.names, parts.parents, parts.joints, parts.frames, parts.prims

    X = np.eye(3)
    add("forearm", None, (-0.17, 0, 0), X, ("cone", (-0.17, 0, 0), (0.0, 0, 0), 0.085, 0.08))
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
        add(f"thumb_{i + 1}", parent, p, frame_from(dirs[i], palmar), ("cone", p, q, rads[i], rads[i + 1]), 0.5 * rads[i])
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


# ---------------------------------------------------------------------------------------- body
def body_spec(identity=None):
    """Humanoid in an A-pose: 17 parts (pelvis root, spine, chest, neck, head; left/right upper arm,
    forearm, hand, thigh, shin, foot), joints at the spine, neck, head, shoulders, elbows, wrists,
    hips, knees, ankles. y up, z forward, x to the subject's left (``_l``)."""
    idn = check_identity("body", identity)
    s, ll, g, sw = idn["scale"], idn["limb_length"], idn["girth"], idn["shoulder_width"]
    parts = _Parts(s)
    add, dofs = parts.add, []
    names, parents, joints, frames, prims = parts.names, parts.parents, parts.joints, parts.frames, parts.prims

    up, fwd = (0, 1, 0), (0, 0, 1)
    add("pelvis", None, (0, 0.95, 0), frame_from(up, fwd), ("ellipsoid", (0, 0.94, -0.01), (0.165 * g, 0.12, 0.115 * g), None))
    sp_ = add("spine", "pelvis", (0, 1.02, 0), frame_from(up, fwd), ("cone", (0, 1.0, -0.01), (0, 1.2, -0.01), 0.125 * g, 0.135 * g))
    ch = add("chest", "spine", (0, 1.2, 0), frame_from(up, fwd), ("ellipsoid", (0, 1.33, 0), (0.175 * g * sw, 0.17, 0.115 * g), None))
    nk = add("neck", "chest", (0, 1.47, -0.01), frame_from(up, fwd), ("cone", (0, 1.44, -0.01), (0, 1.57, 0.0), 0.055 * g, 0.05 * g))
    hd = add("head", "neck", (0, 1.57, 0.0), frame_from(up, fwd), ("ellipsoid", (0, 1.66, 0.015), (0.085, 0.11, 0.1), None))
    for k, d in [(sp_, (-0.2, 0.45, 0.2, 0.3)), (ch, (-0.1, 0.25, 0.15, 0.2)), (nk, (-0.3, 0.4, 0.3, 0.6)), (hd, (-0.25, 0.3, 0.2, 0.0))]:
        fl_lo, fl_hi, lat, tw = d
        dofs += [Dof(f"{names[k]}_flex", k, "rot", 1, fl_lo, fl_hi), Dof(f"{names[k]}_bend", k, "rot", 2, -lat, lat)]
        if tw > 0:
            dofs.append(Dof(f"{names[k]}_twist", k, "rot", 0, -tw, tw))
    for side, sx in (("l", 1.0), ("r", -1.0)):
        sh = np.array([0.2 * sx * sw, 1.42, -0.01])
        da = np.array([0.72 * sx, -0.69, 0.0])
        el = sh + 0.28 * ll * da
        wr = el + 0.25 * ll * da
        # the shoulder pivot sits above the arm's axis: raising the arm then folds less into the chest
        ua = add(f"upperarm_{side}", "chest", sh, frame_from(da, fwd), ("cone", sh, el, 0.055 * g, 0.042 * g))
        joints[ua] = joints[ua] + np.array([0.025 * sx, 0.05, 0.0]) * s
        fa = add(f"forearm_{side}", f"upperarm_{side}", el, frame_from(da, fwd), ("cone", el, wr, 0.042 * g, 0.033 * g), 0.3 * 0.042)
        Rh = frame_from(da, fwd)
        hc = wr + 0.085 * ll * da
        hn = add(f"hand_{side}", f"forearm_{side}", wr, frame_from(da, fwd), ("ellipsoid", hc, (0.09 * ll, 0.05, 0.026), Rh))
        # abduction (about frame z = -forward): + moves the arm toward frame y = x cross forward
        ab = (-1.0, 0.3) if sx > 0 else (-0.3, 1.0)
        dofs += [Dof(f"shoulder_{side}_flex", ua, "rot", 1, -0.5, 1.3), Dof(f"shoulder_{side}_abd", ua, "rot", 2, *ab),
                 Dof(f"shoulder_{side}_twist", ua, "rot", 0, -0.6, 0.6), Dof(f"elbow_{side}_flex", fa, "rot", 1, 0.0, 2.0),
                 Dof(f"wrist_{side}_flex", hn, "rot", 1, -0.7, 0.7), Dof(f"wrist_{side}_abd", hn, "rot", 2, -0.3, 0.3)]
        hp = np.array([0.09 * sx, 0.9, 0.0])
        kn = np.array([0.115 * sx, 0.9 - 0.42 * ll, 0.0])
        an = np.array([0.125 * sx, 0.9 - 0.82 * ll, -0.01])
        dl = (kn - hp) / np.linalg.norm(kn - hp)
        ds_ = (an - kn) / np.linalg.norm(an - kn)
        th = add(f"thigh_{side}", "pelvis", hp, frame_from(dl, fwd), ("cone", hp, kn, 0.085 * g, 0.055 * g), 0.5 * 0.085)
        sh_ = add(f"shin_{side}", f"thigh_{side}", kn, frame_from(ds_, (0, 0, -1)), ("cone", kn, an, 0.052 * g, 0.038 * g), 0.3 * 0.052)
        fc = an + np.array([0, -0.045, 0.06])
        ft = add(f"foot_{side}", f"shin_{side}", an, frame_from((0, 0, 1), (0, -1, 0)), ("ellipsoid", fc, (0.045, 0.035, 0.125 * ll), None))
        ab = (-0.5, 0.08) if sx > 0 else (-0.08, 0.5)
        dofs += [Dof(f"hip_{side}_flex", th, "rot", 1, -0.35, 1.3), Dof(f"hip_{side}_abd", th, "rot", 2, *ab),
                 Dof(f"hip_{side}_twist", th, "rot", 0, -0.35, 0.35), Dof(f"knee_{side}_flex", sh_, "rot", 1, 0.0, 1.9),
                 Dof(f"ankle_{side}_flex", ft, "rot", 1, -0.35, 0.5)]
    part_sdfs = [_prim_fn(pr, s) for pr in prims]
    k_blend = [0.0, 0.06, 0.06, 0.04, 0.03] + [0.03, 0.02, 0.015, 0.03, 0.02, 0.015] * 2
    order = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16]

    def sdf(P):
        d = part_sdfs[0](P)
        for j in order[1:]:
            d = smooth_union(d, part_sdfs[j](P), k_blend[j] * s)
        return d

    groups = {}
    for side in ("l", "r"):
        nm = "left" if side == "l" else "right"
        groups[f"{nm}_arm"] = [f"upperarm_{side}", f"forearm_{side}", f"hand_{side}"]
        groups[f"{nm}_leg"] = [f"thigh_{side}", f"shin_{side}", f"foot_{side}"]
    groups["upper_body"] = ["spine", "chest", "neck", "head"] + groups["left_arm"] + groups["right_arm"]
    groups["legs"] = groups["left_leg"] + groups["right_leg"]
    P = len(dofs)
    ix = {d.name: k for k, d in enumerate(dofs)}

    def pose(**kw):
        return {ix[k]: v for k, v in kw.items()}

    stepA = pose(hip_l_flex=0.45, knee_l_flex=0.25, hip_r_flex=-0.3, knee_r_flex=0.5, ankle_r_flex=0.25,
                 shoulder_l_flex=-0.35, shoulder_r_flex=0.45, elbow_r_flex=0.35, elbow_l_flex=0.15, spine_twist=0.08)
    stepB = pose(hip_r_flex=0.45, knee_r_flex=0.25, hip_l_flex=-0.3, knee_l_flex=0.5, ankle_l_flex=0.25,
                 shoulder_r_flex=-0.35, shoulder_l_flex=0.45, elbow_l_flex=0.35, elbow_r_flex=0.15, spine_twist=-0.08)
    crouch = pose(hip_l_flex=1.1, hip_r_flex=1.1, knee_l_flex=1.7, knee_r_flex=1.7, ankle_l_flex=-0.3, ankle_r_flex=-0.3,
                  spine_flex=0.35, shoulder_l_flex=-0.45, shoulder_r_flex=-0.45)
    air = pose(shoulder_l_flex=1.2, shoulder_r_flex=1.2, ankle_l_flex=0.45, ankle_r_flex=0.45, knee_l_flex=0.3, knee_r_flex=0.3,
               spine_flex=-0.15, neck_flex=-0.2)
    wave_up = pose(shoulder_r_abd=0.95, elbow_r_flex=1.2, shoulder_r_twist=-0.3, wrist_r_abd=0.25)
    wave_dn = pose(shoulder_r_abd=0.95, elbow_r_flex=0.8, shoulder_r_twist=-0.3, wrist_r_abd=-0.25)
    kf = lambda *ds: np.stack([_chain_keyframes(P, d) for d in ({},) + ds])  # noqa: E731
    motions = {
        "walk": kf(stepA, {}, stepB, {}),
        "jump": kf(crouch, air, crouch),
        "wave": kf(wave_up, wave_dn, wave_up, wave_dn),
        "squat": kf(crouch),
        "raise_arms": kf(pose(shoulder_l_abd=-0.95, shoulder_r_abd=0.95)),
        "bow": kf(pose(spine_flex=0.45, chest_flex=0.25, neck_flex=0.3)),
    }
    lo = np.array([-0.8, -0.08, -0.3]) * s
    hi = np.array([0.8, 1.85, 0.35]) * s
    return FamilySpec(
        family="body", part_names=names, parents=np.array(parents), joints=np.array(joints), frames=np.array(frames),
        part_sdfs=part_sdfs, sdf=sdf, lo=lo, hi=hi, feature_size=0.024 * s, blend_width=0.07 * s, dofs=dofs,
        default_faces=5000, part_groups=groups, motions=motions, identity=idn,
    )


# ---------------------------------------------------------------------------------------- face
def _region_kernel(P, center, radii, core=0.55):
    """Smooth compact region weight: 1 inside ``core`` of the ellipsoid, Wendland falloff to 0 at its boundary."""
    q = np.linalg.norm((P - np.asarray(center, float)) / np.asarray(radii, float), axis=1)
    return wendland(np.clip((q - core) / (1 - core), 0, 1))


def face_spec(identity=None):
    """Head with neck and local deformers, left and right separate.

    Parts (regions): ``head`` (static root), ``jaw`` (rotation about a hinge near the ears:
    ``jaw_open`` flexion and ``jaw_side``), and displacement regions ``mouth_left/right``
    (corner up/down and out), ``brow_left/right`` (raise/lower), ``cheek_left/right`` (puff along
    the normal), ``eyelid_left/right`` (close). Region weights are Wendland kernels of ellipsoids,
    normalised to a partition of unity with ``head`` taking the rest; every deformer's field is its
    region weight times a direction, so it vanishes exactly outside the region.
    y up, z forward (the face looks along +z), x to the subject's left.
    """
    idn = check_identity("face", identity)
    s, wd, nz, jw = idn["scale"], idn["width"], idn["nose"], idn["jaw_width"]
    W = np.array([wd, 1.0, 1.0])

    def E(c, r, R=None):
        return ("ellipsoid", np.asarray(c, float) * W, np.asarray(r, float) * W, R)

    geo = [
        E((0, 0.1, -0.02), (0.36, 0.45, 0.42)),  # cranium
        E((0, -0.16, 0.08), (0.3 * jw, 0.3, 0.32)),  # lower face
        E((0, -0.37, 0.2), (0.13 * jw, 0.1, 0.11)),  # chin
        ("cone", (0, -0.3, -0.08), (0, -0.62, -0.1), 0.2, 0.21),  # neck
        ("cone", (0, 0.06, 0.38), (0, -0.09, 0.47 + 0.05 * (nz - 1)), 0.035 * nz, 0.05 * nz),  # nose bridge
        E((0, -0.1, 0.44 + 0.05 * (nz - 1)), (0.06 * nz, 0.045 * nz, 0.05 * nz)),  # nose tip
        ("cone", np.array((-0.2, 0.17, 0.33)) * W, np.array((0.2, 0.17, 0.33)) * W, 0.045, 0.045),  # brow ridge
        E((0, -0.205, 0.345), (0.12, 0.04, 0.06)),  # upper lip
        E((0, -0.27, 0.335), (0.11, 0.04, 0.06)),  # lower lip
    ]
    for sx in (1, -1):
        geo += [
            E((0.17 * sx, -0.06, 0.27), (0.1, 0.09, 0.09)),  # cheek
            E((0.14 * sx, 0.08, 0.28), (0.065, 0.06, 0.06)),  # eye bulge
            E((0.37 * sx, 0.02, -0.02), (0.045, 0.1, 0.065)),  # ear
        ]
    prim_fns = [_prim_fn(g, s) for g in geo]
    blend = [0.0, 0.1, 0.06, 0.08, 0.03, 0.03, 0.04, 0.03, 0.03] + [0.05, 0.04, 0.03] * 2

    def sdf(P):
        d = prim_fns[0](P)
        for j in range(1, len(prim_fns)):
            d = smooth_union(d, prim_fns[j](P), blend[j] * s)
        return d

    regions = {  # name -> (centre, radii) of the influence ellipsoid
        "jaw": ((0, -0.42, 0.14), (0.34 * jw, 0.2, 0.36)),
        "mouth_left": ((0.11, -0.24, 0.33), (0.1, 0.095, 0.1)),
        "mouth_right": ((-0.11, -0.24, 0.33), (0.1, 0.095, 0.1)),
        "brow_left": ((0.14, 0.18, 0.34), (0.13, 0.085, 0.13)),
        "brow_right": ((-0.14, 0.18, 0.34), (0.13, 0.085, 0.13)),
        "cheek_left": ((0.2, -0.07, 0.28), (0.12, 0.11, 0.13)),
        "cheek_right": ((-0.2, -0.07, 0.28), (0.12, 0.11, 0.13)),
        "eyelid_left": ((0.14, 0.11, 0.32), (0.085, 0.06, 0.09)),
        "eyelid_right": ((-0.14, 0.11, 0.32), (0.085, 0.06, 0.09)),
    }
    names = ["head"] + list(regions)

    def region_weights(V):
        R = np.stack([_region_kernel(V, np.asarray(c) * W * s, np.asarray(r) * W * s) for c, r in regions.values()], 1)
        R = R / np.maximum(1.0, R.sum(1, keepdims=True))
        Wt = np.concatenate([np.maximum(0.0, 1.0 - R.sum(1, keepdims=True)), R], 1)
        return Wt / Wt.sum(1, keepdims=True)

    hinge = np.array([0.0, -0.05, -0.06]) * s
    joints = np.zeros((len(names), 3))
    joints[names.index("jaw")] = hinge
    frames = np.repeat(np.eye(3)[None], len(names), 0)
    # jaw frame: x forward-down (the jaw), flexion opens the mouth (x toward -y)
    frames[names.index("jaw")] = frame_from((0, 0, 1), (0, -1, 0))
    parents = np.array([-1] + [0] * len(regions))
    dofs = [Dof("jaw_open", 1, "rot", 1, 0.0, 0.28), Dof("jaw_side", 1, "rot", 2, -0.06, 0.06)]
    fns = []

    def field(region, direction=None, normal=False, amp=1.0):
        k = names.index(region)

        def f(V, Wt, k=k, direction=direction, normal=normal, amp=amp):
            if normal:  # outward normal from the gradient of the implicit function
                from .implicit import numerical_gradient

                D = numerical_gradient(sdf, V)
                D /= np.linalg.norm(D, axis=1, keepdims=True)
            else:
                D = np.broadcast_to(np.asarray(direction, float) / np.linalg.norm(direction), V.shape)
            return amp * s * Wt[:, k : k + 1] * D

        fns.append(f)
        return len(fns) - 1

    for side, sx in (("left", 1), ("right", -1)):
        dofs += [
            Dof(f"mouth_{side}_up", names.index(f"mouth_{side}"), "disp", field(f"mouth_{side}", (0, 1, 0.2), amp=0.05), -0.8, 1.0),
            Dof(f"mouth_{side}_out", names.index(f"mouth_{side}"), "disp", field(f"mouth_{side}", (sx, 0, -0.4), amp=0.035), -0.6, 1.0),
            Dof(f"brow_{side}_raise", names.index(f"brow_{side}"), "disp", field(f"brow_{side}", (0, 1, 0.15), amp=0.045), -0.7, 1.0),
            Dof(f"cheek_{side}_puff", names.index(f"cheek_{side}"), "disp", field(f"cheek_{side}", normal=True, amp=0.035), 0.0, 1.0),
            Dof(f"eyelid_{side}_close", names.index(f"eyelid_{side}"), "disp", field(f"eyelid_{side}", (0, -1, 0.25), amp=0.035), 0.0, 1.0),
        ]
    groups = {
        "mouth": ["mouth_left", "mouth_right"], "brows": ["brow_left", "brow_right"],
        "cheeks": ["cheek_left", "cheek_right"], "eyelids": ["eyelid_left", "eyelid_right"],
        "left": ["mouth_left", "brow_left", "cheek_left", "eyelid_left"],
        "right": ["mouth_right", "brow_right", "cheek_right", "eyelid_right"],
    }
    P = len(dofs)
    ix = {d.name: k for k, d in enumerate(dofs)}

    def pose(**kw):
        return {ix[k]: v for k, v in kw.items()}

    kf = lambda *ds: np.stack([_chain_keyframes(P, d) for d in ({},) + ds])  # noqa: E731
    motions = {
        "smile": kf(pose(mouth_left_up=0.9, mouth_right_up=0.9, mouth_left_out=0.8, mouth_right_out=0.8,
                         cheek_left_puff=0.5, cheek_right_puff=0.5, jaw_open=0.05)),
        "open_mouth": kf(pose(jaw_open=0.26)),
        "surprise": kf(pose(jaw_open=0.22, brow_left_raise=1.0, brow_right_raise=1.0, mouth_left_out=-0.4, mouth_right_out=-0.4)),
        "wink_left": kf(pose(eyelid_left_close=1.0, mouth_left_up=0.5, cheek_left_puff=0.4), {}),
        "frown": kf(pose(brow_left_raise=-0.7, brow_right_raise=-0.7, mouth_left_up=-0.7, mouth_right_up=-0.7)),
        "chew": kf(pose(jaw_open=0.15, jaw_side=0.05), pose(jaw_open=0.02, jaw_side=-0.05), pose(jaw_open=0.15, jaw_side=0.05), {}),
    }
    lo = np.array([-0.5 * wd, -0.9, -0.55]) * s
    hi = np.array([0.5 * wd, 0.62, 0.6]) * s
    return FamilySpec(
        family="face", part_names=names, parents=parents, joints=joints, frames=frames, part_sdfs=[], sdf=sdf,
        lo=lo, hi=hi, feature_size=0.03 * s, blend_width=0.0, dofs=dofs, default_faces=5000, part_groups=groups,
        motions=motions, displacement_fns=fns, identity=idn, region_weights=region_weights,
    )
