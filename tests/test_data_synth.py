"""data_synth: templates, skinning, poses, sequences, partial poses, scans, CLI determinism."""


import dataclasses

import igl
import numpy as np
import pytest
from conftest import SMALL_FACES, data_synth_cli, tree_bytes
from scipy.spatial.transform import Rotation

import data_synth
from data_synth.remesh import min_angle_stats, topology_report
from data_synth.skinning import (
    dual_quaternion_skinning,
    forward_kinematics,
    rotation_to_quaternion,
)
from pandas_nb.metrics import chamfer

FAMILIES = data_synth.FAMILIES


@pytest.fixture(scope="module", params=FAMILIES)
def tmpl(request):
    return data_synth.make_template(request.param, faces=SMALL_FACES[request.param])


@pytest.fixture(scope="module", params=FAMILIES)
def rigid_tmpl(request):
    """The rigid control family (no soft tissue, straight motions)."""
    return data_synth.make_template(request.param, faces=SMALL_FACES[request.param], rigid=True)


def _check_surface(T, faces):
    rep = topology_report(T.V, T.F)
    assert rep == {"edge_manifold": True, "n_boundary_edges": 0, "n_components": 1, "euler": 2, "unreferenced_vertices": 0}
    assert len(igl.boundary_facets(T.F)[0]) == 0
    assert abs(len(T.F) - faces) <= 2
    # outward orientation: positive enclosed volume
    vol = np.einsum("ij,ij->i", T.V[T.F[:, 0]], np.cross(T.V[T.F[:, 1]], T.V[T.F[:, 2]])).sum() / 6
    assert vol > 0
    q = min_angle_stats(T.V, T.F)
    assert q["min"] > 15.0 and q["p1"] > 25.0, q


@pytest.mark.slow
def test_template_surface_small(tmpl):
    _check_surface(tmpl, SMALL_FACES[tmpl.family])


@pytest.mark.slow
def test_template_surface_default_faces():
    for fam, faces in (("hand", 1538), ("body", 5000), ("face", 5000)):
        assert data_synth.default_faces(fam) == faces
        _check_surface(data_synth.make_template(fam), faces)


def test_template_deterministic_and_disk_cache(tmp_path):
    a = data_synth.make_template("hand", faces=SMALL_FACES["hand"], use_cache=False, cache_dir=False)
    b = data_synth.make_template("hand", faces=SMALL_FACES["hand"], use_cache=False, cache_dir=tmp_path)
    assert a.V.tobytes() == b.V.tobytes() and a.F.tobytes() == b.F.tobytes()
    assert a.weights.tobytes() == b.weights.tobytes()
    files = list((tmp_path / "data_synth").glob("*.npz"))
    assert len(files) == 1
    c = data_synth.make_template("hand", faces=SMALL_FACES["hand"], use_cache=False, cache_dir=tmp_path)  # from disk
    assert c.V.tobytes() == a.V.tobytes() and c.weights.tobytes() == a.weights.tobytes()
    # a corrupt cache entry is detected and rebuilt
    from pandas_nb.dataset import save_npz

    save_npz(files[0], {"V": a.V, "F": a.F[:-1]})
    d = data_synth.make_template("hand", faces=SMALL_FACES["hand"], use_cache=False, cache_dir=tmp_path)
    assert d.F.tobytes() == a.F.tobytes()


def test_weights_and_labels(tmpl):
    W = tmpl.weights
    assert W.shape == (len(tmpl.V), len(tmpl.part_names)) and (W >= 0).all()
    np.testing.assert_allclose(W.sum(1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(tmpl.labels, W.argmax(1))
    assert len(np.unique(tmpl.labels)) == len(tmpl.part_names), "every part labels some vertex"
    assert (W == 0).mean() > 0.5, "weights have compact support"
    # a part mask sums weights; it stays in [0, 1] (the masks of pandas_nb refuse 1 + 2e-16)
    for group in tmpl.part_groups:
        w = tmpl.part_mask(group)
        assert w.min() >= 0.0 and w.max() <= 1.0, group
        np.testing.assert_allclose(w, W[:, tmpl.affected_parts(group)].sum(1), rtol=0, atol=1e-12)


def test_rest_pose_and_shared_connectivity(tmpl):
    np.testing.assert_array_equal(tmpl.pose(np.zeros(tmpl.n_params)), tmpl.V)
    P = data_synth.sample_poses(tmpl, 3, np.random.default_rng(1))
    X = tmpl.pose(P)
    assert X.shape == (3, len(tmpl.V), 3) and X.dtype == np.float64
    np.testing.assert_allclose(tmpl.pose(P[1]), X[1], atol=1e-12)
    assert (P >= tmpl.limits[:, 0]).all() and (P <= tmpl.limits[:, 1]).all()
    assert not any(data_synth.self_intersects(x, tmpl.F) for x in X)


def test_quaternions_and_dqs_against_scipy():
    R = Rotation.random(20, random_state=0).as_matrix()
    q = rotation_to_quaternion(R)
    ref = Rotation.from_matrix(R).as_quat()[:, [3, 0, 1, 2]]
    ref *= np.sign(ref[:, :1])
    np.testing.assert_allclose(q, ref, atol=1e-12)
    # a vertex fully weighted on one rigid map moves by exactly that map
    V = np.random.default_rng(0).normal(size=(7, 3))
    t = np.random.default_rng(1).normal(size=(20, 1, 3))
    X = dual_quaternion_skinning(V, np.ones((7, 1)), R[:, None], t)
    np.testing.assert_allclose(X, np.einsum("bij,nj->bni", R, V) + t, atol=1e-12)
    # equal blend of two rotations about the same axis is the half-way rotation (no LBS shrinkage)
    Rz = Rotation.from_rotvec([[0, 0, 0], [0, 0, np.pi / 2]]).as_matrix()[None]
    x = dual_quaternion_skinning(np.array([[1.0, 0, 0]]), np.array([[0.5, 0.5]]), Rz, np.zeros((1, 2, 3)))
    np.testing.assert_allclose(x[0, 0], [np.cos(np.pi / 4), np.sin(np.pi / 4), 0], atol=1e-12)


def test_forward_kinematics_two_joint_chain():
    parents = np.array([-1, 0])
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    frames = np.repeat(np.eye(3)[None], 2, 0)
    ang = np.zeros((1, 2, 3))
    ang[0, 0, 2] = np.pi / 2  # root abducts (about z) by 90 degrees
    ang[0, 1, 1] = np.pi / 2  # child flexes (about y) by 90 degrees
    R, t = forward_kinematics(parents, pos, frames, ang)
    tip = np.array([2.0, 0, 0])
    # root: (1,0,0)->(0,1,0); child about its joint, then the root
    child_local = pos[1] + Rotation.from_rotvec([0, np.pi / 2, 0]).as_matrix() @ (tip - pos[1])
    expect = Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix() @ child_local
    np.testing.assert_allclose(R[0, 1] @ tip + t[0, 1], expect, atol=1e-12)


def test_rigid_vertices_follow_their_part(rigid_tmpl):
    """Rigid family: vertices with weight 1 on a part move by exactly that part's forward-kinematics map."""
    tmpl = rigid_tmpl
    p = data_synth.sample_poses(tmpl, 1, np.random.default_rng(2))[0]
    X = tmpl.pose(p)
    Vd = np.array(tmpl.V)
    for k, d in enumerate(tmpl.dofs):
        if d.kind == "disp":
            Vd += p[k] * tmpl.displacements[d.axis]
    R, t = forward_kinematics(tmpl.parents, tmpl.joints, tmpl.frames, tmpl.angles(p[None]))
    for j in range(len(tmpl.part_names)):
        idx = np.where(tmpl.weights[:, j] == 1.0)[0]
        np.testing.assert_allclose(X[idx], Vd[idx] @ R[0, j].T + t[0, j], atol=1e-10)


# The articulation is near-isometric: vertices with a single part weight move rigidly (exactly
# isometric edges), and those are more than half of the edges of the hand and the face, so the
# median relative edge-length change is at round-off there; in the body the wider blends (0.07,
# chosen to avoid folds at shoulders and hips) cover more edges, and the blended edges change by a
# few percent in random full-range poses (measured median 0.6%, 90th percentile 16%, 30 poses).
# The bound 2% leaves a 3x margin over the body's median; large changes concentrate in the
# narrow creases (armpit, crotch, lips when the jaw opens), which the 90th percentile bound allows.
EDGE_BOUNDS = {"hand": (1e-9, 0.25), "body": (0.02, 0.3), "face": (1e-9, 0.1)}


def test_edge_length_change_bound(rigid_tmpl):
    tmpl = rigid_tmpl
    E = igl.edges(tmpl.F)
    P = data_synth.sample_poses(tmpl, 20, np.random.default_rng(3))
    X = tmpl.pose(P)
    l0 = np.linalg.norm(tmpl.V[E[:, 0]] - tmpl.V[E[:, 1]], axis=1)
    rel = np.abs(np.linalg.norm(X[:, E[:, 0]] - X[:, E[:, 1]], axis=2) / l0 - 1)
    med, p90 = EDGE_BOUNDS[tmpl.family]
    assert np.median(rel) < med
    assert np.percentile(rel, 90) < p90
    rigid = tmpl.weights.max(1) == 1.0
    if med < 1e-6:
        assert (rigid[E[:, 0]] & rigid[E[:, 1]]).mean() > 0.5


PARTS = {"hand": ["index", "thumb_2", ["pinky", "ring"]], "body": ["left_arm", "shin_r", "head"],
         "face": ["jaw", "mouth_left", "brow_right"]}


@pytest.mark.parametrize("k", [0, 1, 2])
def test_partial_pose_is_local(tmpl, k):
    """Affected parts = chosen parts and their descendants (children follow rigidly). Vertices whose
    weight on them is 0 do not move at all; below 1e-3 they move less than 1e-3 of the largest
    motion; vertices mostly on them (weight > 0.5) do move."""
    parts = PARTS[tmpl.family][k]
    # a target pose with every dof of the chosen parts at 80% of its larger limit
    p = np.zeros(tmpl.n_params)
    for i, d in enumerate(tmpl.dofs):
        p[i] = 0.8 * (d.hi if abs(d.hi) >= abs(d.lo) else d.lo)
    q, X, mask = data_synth.partial_pose(tmpl, p, parts)
    assert np.all(q[~tmpl.dof_mask(parts)] == 0) and np.all(q[tmpl.dof_mask(parts)] == p[tmpl.dof_mask(parts)])
    disp = np.linalg.norm(X - tmpl.V, axis=1)
    assert disp.max() > 0.01 * np.ptp(tmpl.V, axis=0).max()
    assert np.all(disp[mask == 0] == 0)
    assert np.all(disp[mask < 1e-3] <= 1e-3 * disp.max())
    assert np.all(disp[mask > 0.5] > 1e-6)
    aff = tmpl.affected_parts(parts)
    np.testing.assert_allclose(mask, tmpl.weights[:, aff].sum(1))
    # descendants are included: in the hand the child of thumb_2 is thumb_3
    if parts == "thumb_2":
        assert tmpl.part_names.index("thumb_3") in aff and tmpl.part_names.index("thumb_1") not in aff


def test_sequences_are_joint_angle_interpolation(rigid_tmpl):
    """Rigid family: motions are straight lines in joint-angle space between their keyframes."""
    tmpl = rigid_tmpl
    for name in data_synth.motion_names(tmpl):
        K = tmpl.motions[name]
        frames = 2 * (len(K) - 1) + 1  # keyframes at even frames, midpoints at odd ones
        P, S = data_synth.sequence(tmpl, name, frames)
        assert S.shape == (frames, len(tmpl.V), 3)
        np.testing.assert_array_equal(S[0], tmpl.V)
        np.testing.assert_allclose(P[::2], K, atol=1e-12)
        np.testing.assert_allclose(P[1::2], 0.5 * (K[:-1] + K[1:]), atol=1e-12)
        np.testing.assert_allclose(S[1], tmpl.pose(0.5 * K[1]), atol=1e-12)
        assert not any(data_synth.self_intersects(s, tmpl.F) for s in S), name


def test_scan_lies_on_posed_surface():
    T = data_synth.make_template("hand", faces=SMALL_FACES["hand"])
    p = data_synth.sample_poses(T, 1, np.random.default_rng(4))[0]
    X = T.pose(p)
    diag = np.linalg.norm(np.ptp(X, axis=0))
    clean = data_synth.scan(T, p, seed=0, noise=0.0, holes=0)
    assert len(clean.V) != len(T.V)
    A = clean.aligned()
    assert not np.allclose(A, clean.V)  # the misalignment was applied and is undone

    # both meshes discretise the same surface: at rest their gap is the chord error of the coarser
    # mesh; posing must not increase it (the scan is the same posed surface, not just a similar one)
    S = data_synth.make_template("hand", faces=2 * len(T.F))
    base = chamfer(T.V, T.F, S.V, S.F)
    mean_edge = np.linalg.norm(T.V[T.F[:, 0]] - T.V[T.F[:, 1]], axis=1).mean()
    assert base < 0.1 * mean_edge
    assert chamfer(X, T.F, A, clean.F) < 1.3 * base
    noisy = data_synth.scan(T, p, seed=1, noise=0.002, holes=2)
    A = noisy.aligned()
    d = np.sqrt(igl.point_mesh_squared_distance(A, X, T.F)[0])
    assert d.mean() < 3 * 0.002 * diag and len(noisy.F) < len(clean.F)
    assert len(igl.boundary_facets(noisy.F)[0]) > 0  # holes are open boundaries


def test_non_manifold_copy_has_the_defects_and_the_surface():
    from pandas_nb.mesh import validate_mesh
    from pandas_nb.metrics import point_to_surface

    T = data_synth.make_template("hand", faces=SMALL_FACES["hand"])
    V, F = T.V, T.F
    W, G = data_synth.non_manifold(V, F, seed=3, doubled=0.02, fins=0.01)
    with pytest.raises(ValueError, match="non-manifold edges"):
        validate_mesh(W, G)
    n_doubled, n_fins = round(0.02 * len(F)), round(0.01 * len(F))
    assert len(G) == len(F) + n_doubled + n_fins
    np.testing.assert_array_equal(W[: len(V)], V)
    # the original faces are still there, on the same positions (the split side on copies)
    np.testing.assert_allclose(W[G[: len(F)]], V[F])
    # doubled faces: the same triangle with the other orientation, so their normals are opposite
    doubled = G[len(F): len(F) + n_doubled]
    seen = {tuple(sorted(f)): f for f in G[: len(F)].tolist()}
    assert all(tuple(sorted(f)) in seen for f in doubled.tolist())
    n = lambda f: np.cross(W[f[:, 1]] - W[f[:, 0]], W[f[:, 2]] - W[f[:, 0]])  # noqa: E731
    originals = np.array([seen[tuple(sorted(f))] for f in doubled.tolist()])
    assert np.all((n(doubled) * n(originals)).sum(1) < 0)
    # fins: each apex is a new vertex half an edge length above the edge's midpoint, along the normal
    # of the face the fin stands on (whose first edge it shares)
    fins = G[len(F) + n_doubled:]
    base = np.array([next(f for f in G[: len(F)].tolist() if f[:2] == fin[:2]) for fin in fins.tolist()])
    normal = n(base) / np.linalg.norm(n(base), axis=1, keepdims=True)
    edge = np.linalg.norm(W[fins[:, 1]] - W[fins[:, 0]], axis=1)
    np.testing.assert_allclose(W[fins[:, 2]] - 0.5 * (W[fins[:, 0]] + W[fins[:, 1]]), 0.5 * edge[:, None] * normal,
                               atol=1e-12)
    # the seam: the two sides share no vertex index, the shared vertices are copied in place
    beyond = V[F].mean(1)[:, 0] > np.median(V[:, 0])
    seam = np.intersect1d(F[beyond], F[~beyond])
    assert len(seam) > 10 and len(W) == len(V) + len(seam) + n_fins
    np.testing.assert_array_equal(W[len(V): len(V) + len(seam)], V[seam])
    assert np.intersect1d(G[: len(F)][beyond], G[: len(F)][~beyond]).size == 0
    # everything but the fins lies on the original surface
    assert point_to_surface(W[: len(W) - n_fins], V, F).max() < 1e-12
    # without defects it is the same mesh; bad input is refused
    W0, G0 = data_synth.non_manifold(V, F, doubled=0, fins=0, split=False)
    np.testing.assert_array_equal(W0, V)
    np.testing.assert_array_equal(G0, F)
    with pytest.raises(ValueError, match="shares in"):
        data_synth.non_manifold(V, F, fins=2.0)
    with pytest.raises(ValueError, match=r"\(m, 3\)"):
        data_synth.non_manifold(V, F[:, :2])


def test_identity_variation():
    a = data_synth.make_template("hand", faces=SMALL_FACES["hand"])
    b = data_synth.make_template("hand", faces=SMALL_FACES["hand"], identity={"scale": 1.1})
    np.testing.assert_allclose(np.ptp(b.V, axis=0) / np.ptp(a.V, axis=0), 1.1, rtol=0.03)
    r = np.random.default_rng(0)
    idn = data_synth.sample_identity("body", r)
    assert set(idn) == set(data_synth.families.IDENTITY_RANGES["body"])


def test_clear_errors():
    T = data_synth.make_template("hand", faces=SMALL_FACES["hand"])
    with pytest.raises(ValueError, match="unknown family"):
        data_synth.make_template("tail")
    with pytest.raises(ValueError, match="too small"):
        data_synth.make_template("hand", faces=100)
    with pytest.raises(ValueError, match="unknown part"):
        data_synth.partial_pose(T, np.zeros(T.n_params), "tail")
    with pytest.raises(ValueError, match="shape"):
        T.pose(np.zeros(3))
    with pytest.raises(ValueError, match="outside its limits"):
        T.pose(np.full(T.n_params, 5.0))
    with pytest.raises(ValueError, match="unknown identity"):
        data_synth.make_template("hand", identity={"tail": 1.0})
    with pytest.raises(ValueError, match="outside"):
        data_synth.make_template("hand", identity={"scale": 3.0})
    with pytest.raises(ValueError, match="unknown motion"):
        data_synth.sequence(T, "moonwalk", 5)
    with pytest.raises(ValueError, match="frames"):
        data_synth.sequence(T, "fist", 1)
    with pytest.raises(ValueError, match="n must be >= 3"):
        data_synth.make_dataset("hand", 2, 0, "/nonexistent", faces=SMALL_FACES["hand"], progress=False)


@pytest.mark.slow
def test_cli_same_seed_same_bytes(tmp_path):
    args = ["make", "--family", "hand", "--n", "6", "--faces", str(SMALL_FACES["hand"]), "--frames", "3", "--scans", "1", "--quiet"]
    for name, seed in (("a", "5"), ("b", "5"), ("c", "6")):
        r = data_synth_cli(*args, "--seed", seed, "--out", str(tmp_path / name))
        assert r.returncode == 0, r.stderr
    a, b, c = (tree_bytes(tmp_path / n) for n in "abc")
    assert set(a) >= {"dataset.json", "shapes.npz", "sequences/fist.npz", "partials/partials.npz", "scans/scan_000.ply"}
    assert a == b
    assert a["shapes.npz"] != c["shapes.npz"]
    r = data_synth_cli("make", "--family", "hand", "--n", "2", "--out", str(tmp_path / "d"))
    assert r.returncode == 2 and "n must be >= 3" in r.stderr


def test_dataset_options_as_one_object_or_as_keywords(tmp_path):
    opts = data_synth.DatasetOptions(faces=SMALL_FACES["hand"], frames=2, n_scans=1, n_partial_targets=1)
    data_synth.make_dataset("hand", 6, 5, str(tmp_path / "a"), opts, progress=False)
    data_synth.make_dataset("hand", 6, 5, str(tmp_path / "b"), faces=SMALL_FACES["hand"], frames=2, n_scans=1,
                            n_partial_targets=1, progress=False)
    data_synth.make_dataset("hand", 6, 5, str(tmp_path / "c"), opts, n_scans=0, progress=False)  # a keyword overrides
    a, b, c = (tree_bytes(tmp_path / n) for n in "abc")
    assert a == b and "scans/scan_000.ply" in a and "scans/scan_000.ply" not in c
    assert opts.changed() == ["faces", "frames", "n_partial_targets", "n_scans"]
    with pytest.raises(ValueError, match="frames must be an integer >= 2"):
        data_synth.DatasetOptions(frames=1)
    with pytest.raises(ValueError, match="remeshed face counts repeat"):
        data_synth.DatasetOptions(remeshed_faces=(1000, 1000))
    with pytest.raises(TypeError, match="n_identities"):
        data_synth.make_dataset("hand", 6, 5, str(tmp_path / "d"), n_identities=2)


@pytest.mark.slow
def test_with_identity_keeps_connectivity(tmp_path):
    T = data_synth.make_template("hand", faces=SMALL_FACES["hand"])
    idn = {"scale": 1.08, "finger_length": 1.1, "finger_width": 1.06, "palm_width": 0.94}
    U = data_synth.with_identity(T, idn)
    np.testing.assert_array_equal(U.F, T.F)
    assert np.abs(U.sdf(U.V)).max() < 1e-6  # on the new identity's surface
    R = data_synth.make_template("hand", faces=SMALL_FACES["hand"], identity=idn)  # meshed from scratch
    np.testing.assert_allclose(np.ptp(U.V, axis=0), np.ptp(R.V, axis=0), rtol=0.03)
    assert min_angle_stats(U.V, U.F)["p1"] > 25
    assert (U.labels == T.labels).mean() > 0.95
    data_synth.make_dataset("hand", 9, 2, str(tmp_path), faces=SMALL_FACES["hand"], frames=2, n_scans=0,
                            identities=3, progress=False)
    from pandas_nb.dataset import load_dataset

    d = load_dataset(tmp_path)
    with np.load(tmp_path / "shapes.npz") as z:
        ident, index = z["identity"], z["identity_index"]
    assert ident.shape == (9, 4)
    np.testing.assert_array_equal(index[:3], [0, 1, 2])  # the rest poses come first
    names = d.meta["generator"]["identity_names"]
    for i in range(9):
        Ui = data_synth.with_identity(T, dict(zip(names, ident[i].astype(float))))
        np.testing.assert_allclose(d.V[i], Ui.pose(d.params[i]), atol=1e-4)


# ------------------------------------------------------------------ soft tissue and staggered motions


def test_face_is_the_same_either_way():
    a = data_synth.make_template("face", faces=SMALL_FACES["face"])
    b = data_synth.make_template("face", faces=SMALL_FACES["face"], rigid=True)
    assert a.rigid and b.rigid and a.tissue is None
    P = data_synth.sample_poses(a, 3, np.random.default_rng(0))
    np.testing.assert_array_equal(a.pose(P), b.pose(P))


@pytest.mark.parametrize("family", ["hand", "body"])
def test_soft_tissue_bulges_inside_a_bent_joint(family):
    """Soft tissue: rest exact; at a bend the flesh moves out on the inside of the joint and in on
    the outside, by at most ``inner`` limb radii at a 90 degree bend (a few percent of the limb's
    width), and non-linearly in the angle; a vertex with no weight on the bent part or its
    descendants does not move with it."""
    from data_synth.tissue import SOFT_TISSUE, limb_radius
    from pandas_nb.mesh import vertex_normals

    soft = data_synth.make_template(family, faces=SMALL_FACES[family])
    rigid = data_synth.make_template(family, faces=SMALL_FACES[family], rigid=True)
    assert not soft.rigid and rigid.rigid and soft.stagger == SOFT_TISSUE[family][2]
    np.testing.assert_array_equal(soft.pose(np.zeros(soft.n_params)), soft.V)
    name = {"hand": "index_pip_flex", "body": "elbow_l_flex"}[family]
    k = soft.dof_names.index(name)
    d = soft.dofs[k]
    j = d.part
    p = np.zeros(soft.n_params)
    p[k] = np.pi / 2 if d.hi >= np.pi / 2 else d.hi
    # the corrective in the rest frame: difference of the rest-space shapes before skinning
    C = soft.tissue[0, k]
    N = vertex_normals(soft.V, soft.F)
    inside = -soft.frames[j][:, 2]
    s = N @ inside
    near = np.linalg.norm(C, axis=1) > 0
    assert near.sum() > 10
    assert ((C * N).sum(1)[near & (s > 0.3)] > 0).all()     # bulge on the inside
    assert ((C * N).sum(1)[near & (s < -0.3)] < 0).all()    # thinning on the outside
    rho = limb_radius(soft.V, soft.weights, soft.parents, soft.joints, j)
    inner = SOFT_TISSUE[family][0]
    assert np.linalg.norm(C, axis=1).max() <= inner * rho * (1 + 1e-9)
    assert np.linalg.norm(C, axis=1).max() >= 0.5 * inner * rho
    # posed: the difference to the rigid family is (1 - cos a) C, skinned, so it grows faster than a
    def gap(a):
        q = np.zeros(soft.n_params)
        q[k] = a
        return np.linalg.norm(soft.pose(q) - rigid.pose(q), axis=1).max()
    a = 0.5 * p[k]
    np.testing.assert_allclose(gap(2 * a) / gap(a), (1 - np.cos(2 * a)) / (1 - np.cos(a)), rtol=0.02)
    # a vertex with no weight on the bent part or its descendants never moves with it
    moved = soft.part_mask([soft.part_names[j]])
    np.testing.assert_array_equal(soft.pose(p)[moved == 0], rigid.pose(p)[moved == 0])


@pytest.mark.parametrize("family", ["hand", "body"])
def test_staggered_motions_keep_keyframes_and_bend_between(family):
    """Default motions: keyframes exact, proximal joints ahead of distal ones, and the path is not
    the straight line between keyframes; the dataset's keyframe frames are the nearest frames."""
    T = data_synth.make_template(family, faces=SMALL_FACES[family])
    depth = T.dof_depths
    name = {"hand": "fist", "body": "jump"}[family]
    K = T.motions[name]
    frames = 4 * (len(K) - 1) + 1
    P, _ = data_synth.sequence(T, name, frames)
    np.testing.assert_allclose(P[::4], K, atol=1e-12)
    straight = 0.5 * (K[0] + K[1])
    mid = P[2]
    assert np.abs(mid - straight).max() > 0.05
    moving = K[0] != K[1]
    prog = (mid - K[0])[moving] / (K[1] - K[0])[moving]
    d = depth[moving]
    assert prog[d == d.min()].min() > prog[d == d.max()].max()
    assert data_synth.motion_keyframes(T, frames)[name] == list(range(0, frames, 4))
    # 9 frames put the keyframes of 2, 3 or 5 on frames, not those of 4 (the jump): it gets 10
    assert data_synth.keyframe_frames(T, name, 9) == (9 if family == "hand" else 10)
    assert (name in data_synth.motion_keyframes(T, 9)) is (family == "hand")
    assert data_synth.motion_keyframes(T, 10)[name] == ([0, 9] if family == "hand" else [0, 3, 6, 9])


def test_oracle_jacobian_interpolation_is_not_exact_on_the_default_families():
    """Issue 20's goal: on the default hand and body, polar Jacobian interpolation given the
    in-between's endpoints in correspondence is no longer exact: its median in-between error over
    the named motions (keyframe to keyframe, 9 frames or 10 for 4 keyframes) is at least 0.3% RMS/diag;
    on the rigid control family it stays at most 0.1% (nearly exact: what is left comes from the
    blend zones between parts and from turns past 180 degrees)."""
    from pandas_nb.baselines import BaselineInterpolator
    from pandas_nb.evaluate.experiments import keyframe_segments
    from pandas_nb.metrics import rms_over_diag

    for family in ("hand", "body"):
        med = {}
        for rigid in (False, True):
            T = data_synth.make_template(family, rigid=rigid)
            errs = []
            for name in sorted(T.motions):
                frames = data_synth.keyframe_frames(T, name, 9)
                _, S = data_synth.sequence(T, name, frames)
                for a, b in keyframe_segments(data_synth.motion_keyframes(T, frames)[name]):
                    ts = (np.arange(a + 1, b) - a) / (b - a)
                    X = BaselineInterpolator("jacobian_interp", S[a], S[b], T.F).frames(ts)
                    errs += [rms_over_diag(x - x.mean(0) + g.mean(0), g) for x, g in zip(X, S[a + 1:b])]
            med[rigid] = float(np.median(errs))
        assert med[False] >= 0.003, (family, med)
        assert med[True] <= 0.001, (family, med)


def test_other_identities_keep_the_templates_soft_tissue_or_its_absence():
    soft = data_synth.make_template("hand", faces=SMALL_FACES["hand"])
    idn = {"scale": 1.05, "finger_length": 0.95}
    a = data_synth.with_identity(soft, idn)
    b = data_synth.with_identity(data_synth.make_template("hand", faces=SMALL_FACES["hand"], rigid=True), idn)
    assert a.tissue is not None and a.stagger == soft.stagger and b.rigid
    assert a.tissue.shape == soft.tissue.shape and not np.array_equal(a.tissue, soft.tissue)  # rebuilt on the new shape
    np.testing.assert_array_equal(a.pose(np.zeros(a.n_params)), a.V)
    with pytest.raises(ValueError, match="stagger must be in"):
        dataclasses.replace(soft, stagger=1.0)
