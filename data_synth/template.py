"""Templates: a meshed rest shape with its skeleton, skinning weights, pose parameters and limits.

A :class:`Template` is what every generator function works on. Its pose parameters are a flat
vector ``params (P,)`` with one entry per degree of freedom (``dof_names``): a joint angle in
radians (rotation of a part about one of its joint axes) or the amplitude of a displacement
deformer (face family). ``params = 0`` is the rest shape ``V``. Each degree of freedom belongs to
one part; parts form a tree (``parents``), and a part's rigid map composes its ancestors'.

By default the hand and the body also carry pose-dependent soft tissue (``tissue``: corrective
displacements, non-linear in the joint angles, added to the rest shape before skinning, as SMPL's
pose blend shapes are) and staggered motions (``stagger``: within a motion, proximal joints start
first and distal joints finish last, so the path between two keyframes is not a straight line in
joint-angle space). A template made with ``rigid=True`` has neither: its parts are rigidly skinned
and its motions are straight lines, the control family on which polar Jacobian interpolation is exact
(see ``docs/data_synth.md``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .skinning import descendants, dual_quaternion_skinning, forward_kinematics


@dataclass(frozen=True)
class Dof:
    """One pose parameter: ``kind`` "rot" (angle about joint axis ``axis``: 0 twist, 1 flexion,
    2 abduction) or "disp" (amplitude of displacement field ``axis`` of ``Template.displacements``),
    acting on part ``part``, limited to ``[lo, hi]`` (``lo <= 0 <= hi``)."""

    name: str
    part: int
    kind: str
    axis: int
    lo: float
    hi: float


@dataclass
class Template:
    """A registered rest shape and its articulation.

    Attributes:
        family: "hand", "body" or "face".
        V: (n, 3) float64 rest vertices. F: (m, 3) int64 triangles (closed, manifold, one component).
        weights: (n, J) float64 skinning/region weights, rows sum to 1, compact support.
        labels: (n,) int64 part of every vertex (argmax of ``weights``).
        part_names: J names. parents: (J,) int64 parent part or -1.
        joints: (J, 3) float64 rest joint (pivot) positions. frames: (J, 3, 3) rest joint frames.
        dofs: the P pose parameters (:class:`Dof`).
        displacements: (D, n, 3) float64 displacement fields used by "disp" dofs (D may be 0).
        part_groups: name -> list of part names (e.g. "index" -> its three phalanges).
        motions: name -> (K, P) keyframes of a named motion (first keyframe is rest).
        identity: the identity parameters the template was built with.
        sdf: the implicit function of the rest surface, callable (k,3) -> (k,), or None.
        tissue: (2, P, n, 3) float64 soft-tissue correctives, or None (rigid): a rotation ``a`` of
            dof ``k`` adds ``(1 - cos a) * tissue[0, k]`` to the rest shape before skinning when
            ``a > 0``, and ``(1 - cos a) * tissue[1, k]`` when ``a < 0``.
        stagger: in [0, 1): the share of a motion segment by which the most distal moving joint
            starts after the most proximal one (0: straight lines in joint-angle space).
    """

    family: str
    V: np.ndarray
    F: np.ndarray
    weights: np.ndarray
    part_names: list
    parents: np.ndarray
    joints: np.ndarray
    frames: np.ndarray
    dofs: list
    displacements: np.ndarray
    part_groups: dict = field(default_factory=dict)
    motions: dict = field(default_factory=dict)
    identity: dict = field(default_factory=dict)
    sdf: object = None
    tissue: np.ndarray | None = None
    stagger: float = 0.0

    def __post_init__(self):
        if not 0.0 <= float(self.stagger) < 1.0:
            raise ValueError(f"stagger must be in [0, 1), got {self.stagger}")
        if self.tissue is not None and np.shape(self.tissue) != (2, len(self.dofs)) + np.shape(self.V):
            raise ValueError(f"tissue must have shape (2, {len(self.dofs)}, {len(self.V)}, 3), got {np.shape(self.tissue)}")

    @property
    def rigid(self):
        """True when the template has no soft tissue and straight motions (the control family)."""
        return self.tissue is None and self.stagger == 0.0

    @property
    def dof_depths(self):
        """(P,) int64 depth in the part tree of each dof's part (the root part has depth 0)."""
        depth = np.zeros(len(self.parents), np.int64)
        for j, pa in enumerate(self.parents):  # parents precede children
            if pa >= 0:
                depth[j] = depth[pa] + 1
        return np.array([depth[d.part] for d in self.dofs], np.int64)

    def ancestor_parts(self, parts):
        """Indices of the strict ancestors of ``parts`` (the parts whose motion they inherit)."""
        sel = set(self.part_indices(parts))
        out = set()
        for j in sel:
            pa = int(self.parents[j])
            while pa >= 0:
                out.add(pa)
                pa = int(self.parents[pa])
        return sorted(out - sel)

    @property
    def labels(self):
        return self.weights.argmax(1).astype(np.int64)

    @property
    def n_params(self):
        return len(self.dofs)

    @property
    def dof_names(self):
        return [d.name for d in self.dofs]

    @property
    def limits(self):
        """(P, 2) float64 lower and upper limits of the pose parameters."""
        return np.array([[d.lo, d.hi] for d in self.dofs], float).reshape(-1, 2)

    # ------------------------------------------------------------------ parts
    def part_indices(self, parts):
        """Part indices for names of parts or part groups (or indices); ValueError on unknown names."""
        if isinstance(parts, (str, int, np.integer)):
            parts = [parts]
        out = []
        for p in parts:
            if isinstance(p, (int, np.integer)):
                if not 0 <= p < len(self.part_names):
                    raise ValueError(f"part index {p} out of range [0, {len(self.part_names)})")
                out.append(int(p))
            elif p in self.part_groups:
                out.extend(self.part_names.index(q) for q in self.part_groups[p])
            elif p in self.part_names:
                out.append(self.part_names.index(p))
            else:
                raise ValueError(
                    f"unknown part {p!r} for family {self.family!r}; parts: {self.part_names}, "
                    f"groups: {sorted(self.part_groups)}"
                )
        if not out:
            raise ValueError("no parts given")
        return sorted(set(out))

    def affected_parts(self, parts):
        """Indices of ``parts`` and all their descendants: the parts that move when only the
        degrees of freedom of ``parts`` change (children follow their parents rigidly)."""
        return descendants(self.parents, self.part_indices(parts))

    def part_mask(self, parts, threshold=None):
        """(n,) float64 sum of the weights on the affected parts of ``parts`` (in [0, 1]); with a
        ``threshold``, a (n,) bool mask ``weight > threshold`` instead."""
        w = np.minimum(self.weights[:, self.affected_parts(parts)].sum(1), 1.0)   # the sum may round above 1
        return w if threshold is None else w > threshold

    # ------------------------------------------------------------------ posing
    def check_params(self, params, check_limits=True):
        """Return ``params`` as (B, P) float64; ValueError on a wrong shape, NaN or a limit violation."""
        P = np.asarray(params, float)
        if P.ndim == 1:
            P = P[None]
        if P.ndim != 2 or P.shape[1] != self.n_params:
            raise ValueError(f"params must have shape ({self.n_params},) or (B, {self.n_params}), got {np.shape(params)}")
        if not np.isfinite(P).all():
            raise ValueError("params contain NaN or inf")
        if check_limits:
            lim = self.limits
            bad = (P < lim[:, 0] - 1e-9) | (P > lim[:, 1] + 1e-9)
            if bad.any():
                b, k = np.argwhere(bad)[0]
                d = self.dofs[k]
                raise ValueError(f"params[{b}, {k}] = {P[b, k]:.4g} ({d.name}) is outside its limits [{d.lo}, {d.hi}]")
        return P

    def angles(self, params):
        """(B, J, 3) local joint angles (twist, flexion, abduction) from (B, P) params."""
        B = len(params)
        A = np.zeros((B, len(self.part_names), 3))
        for k, d in enumerate(self.dofs):
            if d.kind == "rot":
                A[:, d.part, d.axis] += params[:, k]
        return A

    def pose(self, params, check_limits=True):
        """Posed vertices.

        Args:
            params: (P,) or (B, P) pose parameters (see ``dof_names``, ``limits``).
            check_limits: raise ValueError when a parameter is outside its limits.

        Returns:
            (n, 3) or (B, n, 3) float64 vertices, same connectivity ``F`` as the template.
        """
        single = np.ndim(params) == 1
        P = self.check_params(params, check_limits)
        X = np.broadcast_to(self.V, (len(P),) + self.V.shape).copy()
        for k, d in enumerate(self.dofs):
            if d.kind == "disp":
                X += P[:, k, None, None] * self.displacements[d.axis][None]
        if self.tissue is not None:
            bend = 1.0 - np.cos(P)  # exactly 0 at rest; only rotation dofs have non-zero fields
            X += np.einsum("bk,knd->bnd", np.where(P > 0, bend, 0.0), self.tissue[0])
            X += np.einsum("bk,knd->bnd", np.where(P < 0, bend, 0.0), self.tissue[1])
        R, t = forward_kinematics(self.parents, self.joints, self.frames, self.angles(P))
        Xs = np.empty_like(X)
        for b in range(len(P)):  # DQS per pose keeps memory at (n, J, 4)
            Xs[b] = dual_quaternion_skinning(X[b], self.weights, R[b : b + 1], t[b : b + 1])[0]
        return Xs[0] if single else Xs

    def dof_mask(self, parts):
        """(P,) bool: the degrees of freedom that belong to ``parts`` (not their descendants)."""
        idx = set(self.part_indices(parts))
        return np.array([d.part in idx for d in self.dofs], bool)
