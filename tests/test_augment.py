"""pandas_nb.augment: barycentric transfer between triangulations, holes, scan-like variants."""

import igl
import numpy as np
import pytest

from conftest import bend, finger
from pandas_nb.augment import Triangulation, barycentric_correspondence, cut_holes, transfer
from pandas_nb.mesh import boundary_loops, connected_components, validate_mesh
from pandas_nb.operators import icosphere


def test_points_on_the_mesh_are_reproduced_and_others_projected():
    V, F = icosphere(2)
    rng = np.random.default_rng(0)
    f = rng.integers(len(F), size=50)
    w = rng.dirichlet(np.ones(3), size=50)
    P = np.einsum("kjc,kj->kc", V[F[f]], w)
    faces, weights = barycentric_correspondence(V, F, P)
    np.testing.assert_allclose(transfer(V, F, faces, weights), P, atol=1e-12)
    assert (weights >= 0).all() and np.allclose(weights.sum(1), 1)
    # vertices of a finer sphere land on the coarse polyhedron, at igl's closest points
    W, _ = icosphere(3)
    faces, weights = barycentric_correspondence(V, F, W)
    Y = transfer(V, F, faces, weights)
    d2, _, C = igl.point_mesh_squared_distance(W, V, F)
    np.testing.assert_allclose(Y, C, atol=1e-12)
    assert np.sqrt(d2).max() < 0.05  # the chord error of a level-2 icosphere
    with pytest.raises(ValueError, match=r"P must be \(k, 3\)"):
        barycentric_correspondence(V, F, W[:, :2])


def test_transfer_commutes_with_affine_maps_and_carries_batches():
    V, F = finger(2)
    W, _ = finger(3)
    faces, weights = barycentric_correspondence(V, F, W)
    A = np.array([[1.2, 0.3, 0.0], [-0.1, 0.9, 0.2], [0.0, 0.4, 1.1]])
    b = np.array([0.5, -1.0, 2.0])
    np.testing.assert_allclose(transfer(V @ A.T + b, F, faces, weights), transfer(V, F, faces, weights) @ A.T + b,
                               atol=1e-12)
    X = np.stack([bend(V, 0.5, 0.2), bend(V, -0.4, 0.1)])
    Y = transfer(X, F, faces, weights)
    assert Y.shape == (2, len(W), 3)
    np.testing.assert_allclose(Y[1], transfer(X[1], F, faces, weights), atol=0)


def test_cut_holes_leaves_one_manifold_piece_with_one_boundary_per_hole():
    V, F = icosphere(3)
    kept, G = cut_holes(V, F, 2, 0.3, np.random.default_rng(1))
    W = V[kept]
    rep = validate_mesh(W, G)
    assert rep.n_components == 1 and len(boundary_loops(G)) == 2 and len(G) < len(F)
    assert np.asarray(igl.is_vertex_manifold(G), bool).all()
    # no hole: the mesh unchanged
    kept0, G0 = cut_holes(V, F, 0, 0.3, np.random.default_rng(1))
    np.testing.assert_array_equal(kept0, np.arange(len(V)))
    np.testing.assert_array_equal(G0, F)
    assert connected_components(G0, len(V))[0] == 1
    with pytest.raises(ValueError, match="radius"):
        cut_holes(V, F, 1, 0.0, np.random.default_rng(0))


def test_triangulation_poses_a_variant_with_noise_and_holes_per_seed():
    V, F = finger(2)
    W, G = finger(3)
    X = bend(V, 0.6, -0.3)
    clean = transfer(X, F, *barycentric_correspondence(V, F, W))
    noisy = Triangulation.from_mesh(V, F, W, G, noise=0.01)
    Y, G1 = noisy.pose(X, F, seed=5)
    assert G1 is noisy.F and np.array_equal(G1, G)
    np.testing.assert_array_equal(Y, noisy.pose(X, F, seed=5)[0])  # the seed decides
    assert not np.array_equal(noisy.pose(X, F, seed=6)[0], Y)
    assert np.std(Y - clean) == pytest.approx(0.01 * np.linalg.norm(np.ptp(clean, 0)), rel=0.15)
    # holes: drawn per seed, the vertices kept are the clean transfer's
    holed = Triangulation.from_mesh(V, F, W, G, holes=1, hole_radius=0.1)
    (Y1, H1), (Y2, H2) = holed.pose(X, F, seed=1), holed.pose(X, F, seed=2)
    assert len(H1) < len(G) and len(H2) < len(G) and not (len(H1) == len(H2) and np.array_equal(H1, H2))
    rep = validate_mesh(Y1, H1)
    assert rep.n_components == 1 and rep.n_boundary_loops == 1
    rows = [int(np.flatnonzero((np.abs(clean - y).max(1) < 1e-12))[0]) for y in Y1]
    np.testing.assert_allclose(Y1, clean[rows], atol=0)
    np.testing.assert_array_equal(G[np.isin(G, rows).all(1)].shape, H1.shape)
    quiet = Triangulation.from_mesh(V, F, W, G)
    np.testing.assert_allclose(quiet.pose(X, F)[0], clean, atol=0)
    with pytest.raises(ValueError, match="noise and holes"):
        Triangulation.from_mesh(V, F, W, G, noise=-1)
