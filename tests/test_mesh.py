import numpy as np
import pytest

from pandas_nb.mesh import (
    boundary_loops,
    check_same_connectivity,
    clean_mesh,
    connected_components,
    face_areas,
    face_edges,
    face_normals,
    load_mesh,
    save_mesh,
    submesh,
    validate_mesh,
    weld_vertices,
)
from pandas_nb.operators import icosphere

from conftest import cylinder, grid, tetrahedron, two_components


def test_report_closed_open_and_components():
    r = validate_mesh(*icosphere(2))
    assert (r.n_components, r.n_boundary_loops, r.euler_characteristic, r.is_closed) == (1, 0, 2, True)
    r = validate_mesh(*grid())
    assert (r.n_components, r.n_boundary_loops, r.euler_characteristic) == (1, 1, 1)
    r = validate_mesh(*cylinder())
    assert (r.n_components, r.n_boundary_loops, r.euler_characteristic) == (1, 2, 0)
    r = validate_mesh(*two_components())
    assert (r.n_components, r.n_boundary_loops, r.euler_characteristic) == (2, 0, 4)


def test_boundary_loop_of_grid_is_its_perimeter():
    V, F = grid(nx=5, ny=4)
    (loop,) = boundary_loops(F)
    assert len(loop) == 2 * (5 - 1) + 2 * (4 - 1)
    on_border = (V[loop, 0] % 1.0 == 0) | np.isclose(V[loop, 1], 0) | np.isclose(V[loop, 1], 0.7)
    assert on_border.all()


def test_components_numbered_from_vertex_zero():
    V, F = two_components()
    n, lab = connected_components(F, len(V))
    assert n == 2 and lab[0] == 0 and lab[-1] == 1
    assert np.bincount(lab).tolist() == [162, 42]


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda V, F: (V[:, :2], F), r"shape \(n, 3\)"),
        (lambda V, F: (V, F[:, :2]), r"shape \(m, 3\)"),
        (lambda V, F: (V, F.astype(np.float64)), "integer dtype"),
        (lambda V, F: (np.where(np.arange(len(V))[:, None] == 2, np.nan, V), F), "NaN or inf"),
        (lambda V, F: (V, np.where(F == 3, 7, F)), r"must lie in \[0, 3\]"),
        (lambda V, F: (V, np.vstack([F, [[0, 0, 1]]])), "repeat a vertex index"),
        (lambda V, F: (np.vstack([V, [0.5, 0.5, 0.0]]), F), "not referenced"),
        (lambda V, F: (V.astype(complex), F), "real numbers"),
    ],
)
def test_validation_names_the_problem(mutate, message):
    V, F = tetrahedron()
    with pytest.raises(ValueError, match=message):
        validate_mesh(*mutate(V, F))


def test_zero_area_and_non_manifold_faces_are_refused():
    V, F = tetrahedron()
    V2 = np.vstack([V, [0.5, 0.0, 0.0]])  # a point on edge (0, 1)
    with pytest.raises(ValueError, match="zero area"):
        validate_mesh(V2, np.vstack([F, [[0, 1, 4]]]))
    # a fin: a third face on edge (1, 2)
    V3 = np.vstack([V, [1.0, 1.0, 1.0]])
    with pytest.raises(ValueError, match="non-manifold edges"):
        validate_mesh(V3, np.vstack([F, [[1, 2, 4]]]))


def test_clean_mesh_drops_degenerate_faces_and_unused_vertices():
    V, F = tetrahedron()
    V2 = np.vstack([V[:2], [9.0, 9.0, 9.0], V[2:], [0.5, 0.0, 0.0]])  # unused vertex at index 2
    remap = np.array([0, 1, 3, 4])
    F2 = np.vstack([remap[F], [[0, 1, 5]], [[1, 1, 3]]])  # zero-area face and repeated index
    Vc, Fc, kept = clean_mesh(V2, F2)
    assert kept.tolist() == [0, 1, 3, 4]
    np.testing.assert_array_equal(Vc, V)
    np.testing.assert_array_equal(Fc, F)
    validate_mesh(Vc, Fc)


def test_clean_mesh_welds_coinciding_vertices():
    """Two patches exported separately (the seam's vertices doubled) weld back into the mesh,
    against the mesh itself; ``area_tol=None`` keeps zero-area faces that repeat no index."""
    V, F = tetrahedron()
    n = len(V)
    # face 3 refers to copies of its vertices (off by 1e-12 of the diagonal: within the tolerance)
    V2 = np.vstack([V, V[F[3]] + 1e-12])
    F2 = F.copy()
    F2[3] = [n, n + 1, n + 2]
    assert not validate_mesh(V2, F2).is_closed  # the copies open the seam
    Vc, Fc, kept = clean_mesh(V2, F2, weld=1e-9)
    assert kept.tolist() == list(range(n))
    np.testing.assert_array_equal(Vc, V)
    np.testing.assert_array_equal(Fc, F)
    assert validate_mesh(Vc, Fc).is_closed
    # copies farther apart than the tolerance stay apart
    V3 = np.vstack([V, V[F[3]] + 1e-6])
    assert len(clean_mesh(V3, F2, weld=1e-9)[0]) == n + 3
    # welding can collapse a face: it is dropped as a repeated index
    V4 = np.vstack([V, V[0] + 1e-12])
    F4 = np.vstack([F, [[0, n, 1]]])
    _, F4c, _ = clean_mesh(V4, F4, weld=1e-9)
    np.testing.assert_array_equal(F4c, F)
    # area_tol=None keeps a zero-area face (collinear vertices, no repeated index)
    V5 = np.vstack([V, 0.5 * (V[0] + V[1])])
    F5 = np.vstack([F, [[0, 1, n]]])
    assert len(clean_mesh(V5, F5)[1]) == len(F) and len(clean_mesh(V5, F5, area_tol=None)[1]) == len(F) + 1
    assert weld_vertices(V2, 1e-9).tolist() == list(range(n)) + F[3].tolist()
    with pytest.raises(ValueError, match="weld"):
        clean_mesh(V, F, weld=-1.0)


def test_face_edges_areas_and_normals_agree():
    V, F = tetrahedron()
    E = face_edges(V, F)
    assert E.shape == (len(F), 2, 3)
    for j, (a, b, c) in enumerate(F):
        np.testing.assert_array_equal(E[j], [V[b] - V[a], V[c] - V[a]])
        cross = np.cross(V[b] - V[a], V[c] - V[a])
        assert face_areas(V, F)[j] == pytest.approx(0.5 * np.linalg.norm(cross), rel=1e-15)
        np.testing.assert_allclose(face_normals(V, F)[j], cross / np.linalg.norm(cross), rtol=1e-15)


def test_check_same_connectivity():
    _, F = tetrahedron()
    check_same_connectivity(F, F.copy())
    with pytest.raises(ValueError, match="4 faces and target has 3"):
        check_same_connectivity(F, F[:3])
    with pytest.raises(ValueError, match="first: face 1"):
        check_same_connectivity(F, F[[0, 2, 1, 3]])


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".off"])
def test_save_load_round_trip_keeps_order(tmp_path, suffix):
    V, F = icosphere(2)
    perm = np.random.default_rng(0).permutation(len(V))
    inv = np.argsort(perm)
    Vp, Fp = V[perm], inv[F]
    path = save_mesh(tmp_path / f"m{suffix}", Vp, Fp)
    V2, F2 = load_mesh(path)
    np.testing.assert_allclose(V2, Vp, atol=1e-6)
    np.testing.assert_array_equal(F2, Fp)


def test_textured_obj_is_not_split_at_seams(tmp_path):
    # one quad whose two triangles use different texture coordinates for shared vertices
    text = "\n".join([
        "v 0 0 0", "v 1 0 0", "v 1 1 0", "v 0 1 0",
        "vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "vt 0.5 0.5",
        "vn 0 0 1",
        "f 1/1/1 2/2/1 3/3/1", "f 1/9/1 3/5/1 4/4/1", "",
    ])
    p = tmp_path / "seam.obj"
    p.write_text(text)
    V, F = load_mesh(p)
    assert V.shape == (4, 3)
    assert F.tolist() == [[0, 1, 2], [0, 2, 3]]


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_mesh(tmp_path / "missing.obj")
    (tmp_path / "x.stl").write_text("solid")
    with pytest.raises(ValueError, match="unsupported mesh format"):
        load_mesh(tmp_path / "x.stl")
    (tmp_path / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nf 1 2 3\n")
    with pytest.raises(ValueError, match="not referenced"):
        load_mesh(tmp_path / "bad.obj")
    V, F = load_mesh(tmp_path / "bad.obj", validate=False)
    assert V.shape == (4, 3)


def test_submesh_keeps_the_selected_faces_and_their_vertices():
    V, F = grid(5, 4)
    pick = np.flatnonzero(V[F].mean(axis=1)[:, 0] < 0.4)
    V2, F2, kept = submesh(V, F, pick)
    np.testing.assert_array_equal(V2[F2], V[F[pick]])               # the same triangles, same corners
    assert np.array_equal(kept, np.unique(F[pick])) and len(V2) == len(kept)
    mask = np.zeros(len(F), bool)
    mask[pick] = True
    assert all(np.array_equal(a, b) for a, b in zip(submesh(V, F, mask), (V2, F2, kept)))
    with pytest.raises(ValueError, match="no face"):
        submesh(V, F, np.zeros(len(F), bool))
    with pytest.raises(ValueError, match="shape"):
        submesh(V, F, mask[:-1])
    with pytest.raises(ValueError, match=r"lie in \[0"):
        submesh(V, F, [len(F)])


def test_load_target_reads_point_clouds_and_non_manifold_meshes(tmp_path):
    import trimesh

    from pandas_nb.mesh import load_target

    from data_synth import non_manifold

    V, F = icosphere(2)
    trimesh.PointCloud(V).export(tmp_path / "cloud.ply")
    P, none = load_target(tmp_path / "cloud.ply")
    assert none is None
    np.testing.assert_allclose(P, V, atol=1e-6)
    Vn, Fn = non_manifold(V, F)
    save_mesh(tmp_path / "raw.obj", Vn, Fn)
    with pytest.raises(ValueError, match="non-manifold"):
        load_mesh(tmp_path / "raw.obj")
    V2, F2 = load_target(tmp_path / "raw.obj")
    np.testing.assert_array_equal(F2, Fn)
    with pytest.raises(FileNotFoundError):
        load_target(tmp_path / "missing.ply")
