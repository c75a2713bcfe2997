"""Decimation and the barycentric maps between two resolutions (pandas_nb.resolution)."""

import igl
import numpy as np
import pytest
from conftest import cylinder, deform, grid

from pandas_nb import resolution
from pandas_nb.config import PaNDaSConfig
from pandas_nb.data import load_ict_face
from pandas_nb.mesh import boundary_loops, bounding_box_diagonal, validate_mesh
from pandas_nb.operators import icosphere
from pandas_nb.resolution import CoarseMeshes, closest_point_weights, coarse_map, decimate


@pytest.fixture(scope="module")
def ball():
    V, F = icosphere(3)
    return V, F, coarse_map(V, F, 320)


@pytest.mark.parametrize("method", resolution.DECIMATORS)
def test_decimate_gives_a_valid_mesh_of_the_same_topology(method):
    V, F = icosphere(3)
    U, G = decimate(V, F, 320, method)
    rep = validate_mesh(U, G)
    assert len(G) <= 320 and len(G) > 250
    assert (rep.n_components, rep.n_boundary_loops, rep.euler_characteristic) == (1, 0, 2)
    U2, G2 = decimate(V, F, 320, method)  # deterministic: training and inference agree
    np.testing.assert_array_equal(U, U2)
    np.testing.assert_array_equal(G, G2)
    Vg, Fg = cylinder(24, 10)
    _, Gc = decimate(Vg, Fg, 120, method)
    assert len(boundary_loops(Gc)) == 2  # an open mesh keeps its boundary loops


def test_closest_point_weights_match_libigl():
    V, F = icosphere(2)
    rng = np.random.default_rng(0)
    P = rng.normal(size=(50, 3))
    W, faces = closest_point_weights(P, V, F)
    _, fi, C = igl.point_mesh_squared_distance(P, V, F)
    np.testing.assert_array_equal(faces, fi)
    np.testing.assert_allclose(W @ V, C, atol=1e-12)
    assert W.min() >= 0 and np.allclose(W.sum(1), 1.0)
    W2, _ = closest_point_weights(V[:7], V, F)  # points on vertices: themselves
    np.testing.assert_allclose(W2 @ V, V[:7], atol=1e-12)


def test_linear_fields_are_carried_exactly(ball):
    V, F, R = ball
    a, b = np.array([0.3, -1.2, 0.7]), 0.25
    np.testing.assert_allclose(R.to_coarse(V @ a + b), R.V_c @ a + b, atol=1e-12)
    # up carries a field to the closest points of the fine vertices on the coarse mesh
    _, _, C = igl.point_mesh_squared_distance(V, R.V_c, R.F_c)
    np.testing.assert_allclose(R.to_fine(R.V_c @ a + b), C @ a + b, atol=1e-12)
    np.testing.assert_allclose(R.to_coarse(np.full((len(V), 2), 3.5)), 3.5, atol=1e-12)
    np.testing.assert_allclose(R.faces_to_coarse(np.full(len(F), 0.4)), 0.4, atol=1e-12)
    np.testing.assert_array_equal(R.faces_to_fine(np.arange(len(R.F_c))), R.face_up)


def test_the_coarse_rest_mesh_lies_on_the_fine_surface(ball):
    V, F, R = ball
    d, _, _ = igl.point_mesh_squared_distance(R.V_c, V, F)
    assert np.sqrt(d.max()) < 1e-12
    assert R.n_faces_coarse <= 320 and R.down.shape == (R.n_vertices_coarse, len(V))
    assert R.up.shape == (len(V), R.n_vertices_coarse) and R.face_up.shape == (len(F),)
    assert R.face_down.shape == (R.n_faces_coarse,) and R.face_up.max() < R.n_faces_coarse


def test_a_pose_carried_to_coarse_and_back_stays_close(ball):
    V, F, R = ball
    X = deform(V, 0)
    diag = bounding_box_diagonal(X)
    motion = np.linalg.norm(X - V, axis=1).max()
    back = V + R.to_fine(R.to_coarse(X) - R.V_c)  # the displacement carried down and up again
    assert np.linalg.norm(back - X, axis=1).max() < 0.05 * motion
    assert np.linalg.norm(back - X, axis=1).max() < 0.005 * diag
    stack = np.stack([X, V])  # (B, n, 3) stacks go row by row
    np.testing.assert_allclose(R.to_coarse(stack)[0], R.to_coarse(X))
    np.testing.assert_allclose(R.to_coarse(stack)[1], R.V_c, atol=1e-12)


def test_face_masks_go_down_as_area_weighted_means(ball):
    V, F, R = ball
    centre = V[F].mean(1)
    mask = (centre[:, 0] > 0).astype(float)
    mc = R.faces_to_coarse(mask)
    assert mc.min() >= 0 and mc.max() <= 1
    cc = R.V_c[R.F_c].mean(1)
    far = np.abs(cc[:, 0]) > 0.2  # coarse faces away from the cut are all in or all out
    np.testing.assert_allclose(mc[far], (cc[far, 0] > 0).astype(float))
    np.testing.assert_allclose(R.vertex_mask_to_coarse(np.ones(len(V))), 1.0)


def test_bad_inputs_raise_clear_errors(ball):
    V, F, R = ball
    with pytest.raises(ValueError, match="method must be one of"):
        decimate(V, F, 100, "random")
    with pytest.raises(ValueError, match="faces must be an integer"):
        decimate(V, F, len(F), "qslim")
    with pytest.raises(ValueError, match="faces must be an integer"):
        decimate(V, F, 2.5, "qslim")
    Vc, Fc = cylinder(24, 10)
    with pytest.raises(ValueError, match="stopped at 6 faces"):
        decimate(Vc, Fc, 4)  # a tube cannot lose more faces without closing
    with pytest.raises(ValueError, match="expected 642 values"):
        R.to_coarse(np.zeros((641, 3)))
    with pytest.raises(ValueError, match="coarse face values"):
        R.faces_to_fine(np.zeros(3))
    with pytest.raises(ValueError, match="fine face values"):
        R.faces_to_coarse(np.zeros(3))
    bad_F = F.copy()
    bad_F[0] = [0, 0, 1]
    with pytest.raises(ValueError, match="repeat a vertex"):
        coarse_map(V, bad_F, 100)
    for field, value, msg in (("encode_faces", 2, "encode_faces"), ("decimation", "x", "decimation"),
                              ("local_features_at", "middle", "local_features_at")):
        with pytest.raises(ValueError, match=msg):
            PaNDaSConfig(**{field: value})


def test_a_decimation_that_changes_the_topology_is_refused(monkeypatch):
    V, F = grid(10, 8)
    G_open = igl.qslim(V, F.astype(np.int32), 60)

    def closed_up(V, F, m, block_intersections=False):  # libigl stand-in that fills the boundary
        U, G, J, I = G_open
        loop = boundary_loops(np.asarray(G))[0]
        centre = len(U)
        fan = np.stack([loop, np.roll(loop, -1), np.full(len(loop), centre)], 1)[:, ::-1]
        return np.vstack([U, U[loop].mean(0) + [0, 0, 0.3]]), np.vstack([G, fan]), J, I

    monkeypatch.setattr(igl, "qslim", closed_up)
    with pytest.raises(ValueError, match="changed the topology"):
        decimate(V, F, 120)


def test_coarse_meshes_keep_the_first_map_of_a_connectivity():
    V, F = icosphere(3)
    cache = CoarseMeshes(max_entries=2)
    R = cache.get(V, F, 320)
    assert cache.get(deform(V, 1), F, 320) is R  # a pose of the same mesh: the same map
    other = cache.get(*icosphere(4), 320)
    assert other is not R and other.F.shape[0] == 5120
    cache.get(V, F, 200)
    assert cache.get(V, F, 200) is not R
    assert len(cache._maps) == 2


def test_the_ict_face_decimates_to_a_sensible_coarse_face():
    face = load_ict_face()
    R = coarse_map(face.neutral, face.faces, 2000)
    rep = validate_mesh(R.V_c, R.F_c)
    assert rep.n_components == 1 and rep.n_boundary_loops == 4  # rim, mouth and the two eyes
    assert 1900 < R.n_faces_coarse <= 2000
    diag = bounding_box_diagonal(face.neutral)
    d, _, _ = igl.point_mesh_squared_distance(face.neutral, R.V_c, R.F_c)
    assert np.sqrt(d.mean()) < 1e-3 * diag and np.sqrt(d.max()) < 5e-3 * diag
    # a blendshape carried to the coarse face and back keeps most of its motion
    delta = face.deltas[list(face.names).index("mouthSmile_L")]
    back = R.to_fine(R.to_coarse(delta))
    assert np.linalg.norm(back - delta) < 0.25 * np.linalg.norm(delta)
