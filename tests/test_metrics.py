import numpy as np
import pytest

from pandas_nb.metrics import (
    SurfaceSampling,
    area_distortion,
    chamfer,
    dihedral_angle_changes,
    dihedral_angles,
    displacement_outside,
    edge_length_changes,
    edge_length_distortion,
    hausdorff,
    interior_edges,
    locality,
    mse,
    normal_angle,
    normal_cosine_distance,
    point_to_surface,
    rms_over_diag,
    sample_surface,
)
from pandas_nb.operators import icosphere

from conftest import grid


def test_registered_metrics_against_hand_computed_values():
    V, F = icosphere(2)
    shift = np.array([0.3, -0.4, 0.0])  # |shift| = 0.5
    assert mse(V + shift, V) == pytest.approx(0.25)
    assert rms_over_diag(V + shift, V) == pytest.approx(0.5 / np.linalg.norm(V.max(0) - V.min(0)))
    assert rms_over_diag(V + shift, V, align="centroid") == pytest.approx(0.0, abs=1e-15)
    assert rms_over_diag(2 * V, V, diag=1.0) == pytest.approx(1.0)  # unit sphere: every vertex moves by 1
    with pytest.raises(ValueError, match="equal shape"):
        mse(V[:-1], V)
    with pytest.raises(ValueError, match="align must be"):
        mse(V, V, align="procrustes")


def test_normal_cosine_distance():
    V, F = icosphere(2)
    assert normal_cosine_distance(V * 1.7, V, F) == pytest.approx(0.0, abs=1e-12)
    assert normal_cosine_distance(V, V, F[:, ::-1]) == pytest.approx(0.0, abs=1e-12)
    assert normal_cosine_distance(V * [1, 1, -1], V, F) > 0.5  # mirrored: normals no longer agree


def test_point_to_surface_of_a_plane_is_the_height():
    V, F = grid(5, 5)
    P = np.array([[0.5, 0.3, 0.2], [0.2, 0.2, -0.7], [1.5, 0.35, 0.0]])
    np.testing.assert_allclose(point_to_surface(P, V, F), [0.2, 0.7, 0.5], atol=1e-12)


def test_chamfer_and_hausdorff_of_concentric_spheres():
    """Spheres of radius 1 and 1.1: every point is ~0.1 from the other surface (up to the
    chord error of the triangulation, which is below 0.003 at this level)."""
    V, F = icosphere(4)
    c = chamfer(V, F, 1.1 * V, F, n_samples=4000)
    h = hausdorff(V, F, 1.1 * V, F, n_samples=4000)
    assert 0.097 < c < 0.103 and 0.097 < h < 0.106
    assert chamfer(V, F, V, F, n_samples=2000) < 1e-12
    # connectivity-free: a sphere of another triangulation is close
    V3, F3 = icosphere(3)
    assert chamfer(V, F, V3, F3, n_samples=4000) < 0.005


def test_sampling_is_uniform_by_area_and_deterministic():
    V, F = grid(9, 9, size=(1.0, 1.0), jitter=0.3)
    P = sample_surface(V, F, 20000, seed=3)
    np.testing.assert_array_equal(P, sample_surface(V, F, 20000, seed=3))
    # fraction of points in the left half equals its area fraction (0.5) within sampling noise
    assert abs((P[:, 0] < 0.5).mean() - 0.5) < 0.015
    with pytest.raises(ValueError, match="n must be >= 1"):
        sample_surface(V, F, 0)


def test_distortion_metrics_against_hand_computed_values():
    V, F = grid(4, 3, size=(1.0, 1.0))
    assert edge_length_distortion(2.0 * V, V, F) == pytest.approx(1.0)     # every edge doubles
    assert area_distortion(2.0 * V, V, F) == pytest.approx(3.0)            # every area x4
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    assert edge_length_distortion(V @ R.T + 5.0, V, F) == pytest.approx(0.0, abs=1e-15)
    # stretch x by 1.5: axis-x edges change by 0.5, axis-y edges by 0, diagonals (dx = 1/3, dy = 1/2)
    # by sqrt(0.75^2 + 0.5^2) / sqrt((1/3)^2 + (1/2)^2) - 1; grid(4, 3) has 9 x, 8 y, 6 diagonal edges
    diag = np.hypot(0.5, 0.5) / np.hypot(1 / 3, 0.5) - 1
    expected = (9 * 0.5 + 8 * 0.0 + 6 * diag) / 23
    assert edge_length_distortion(V * [1.5, 1.0, 1.0], V, F) == pytest.approx(expected)
    assert area_distortion(V * [1.5, 1.0, 1.0], V, F) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="zero length"):
        edge_length_distortion(V, V * [0.0, 0.0, 1.0], F)


def test_interior_edges_against_a_loop_over_faces():
    V, F = grid(5, 4, jitter=0.2)
    E, faces = interior_edges(F)
    owners = {}
    for f, tri in enumerate(F.tolist()):
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            owners.setdefault((min(a, b), max(a, b)), []).append(f)
    expected = sorted((e, fs) for e, fs in owners.items() if len(fs) == 2)
    assert [tuple(e) for e in E.tolist()] == [e for e, _ in expected]
    assert faces.tolist() == [sorted(fs) for _, fs in expected]
    Vs, Fs = icosphere(1)                      # closed: every edge is interior, 3m / 2 of them
    assert len(interior_edges(Fs)[0]) == 3 * len(Fs) // 2


def test_dihedral_angles_of_a_folded_square():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2], [0, 2, 3]])             # one interior edge, the diagonal 0-2
    assert dihedral_angles(V, F) == pytest.approx([0.0], abs=1e-6)
    for fold in (30.0, 90.0, 150.0):
        # turn vertex 3 about the diagonal by `fold` degrees: the normals then differ by `fold`
        axis = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
        p = V[3] - (V[3] @ axis) * axis
        c, s = np.cos(np.radians(fold)), np.sin(np.radians(fold))
        X = V.copy()
        X[3] = (V[3] @ axis) * axis + c * p + s * np.cross(axis, p)
        assert dihedral_angles(X, F) == pytest.approx([fold])
        assert dihedral_angle_changes(X, V, F) == pytest.approx([fold])
    Vs, Fs = icosphere(2)
    R = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    assert dihedral_angle_changes(2.5 * Vs @ R.T + 1.0, Vs, Fs).max() < 1e-9   # a similarity folds nothing
    assert dihedral_angle_changes(Vs * [1.0, 1.0, 0.3], Vs, Fs).max() > 1.0
    # per face: the largest change among the face's edges; both faces of the square share the one edge
    assert dihedral_angle_changes(X, V, F, per="face") == pytest.approx([150.0, 150.0])
    E3, faces3 = interior_edges(Fs)
    per_edge = dihedral_angle_changes(Vs * [1.0, 1.0, 0.3], Vs, Fs)
    per_face = dihedral_angle_changes(Vs * [1.0, 1.0, 0.3], Vs, Fs, per="face")
    assert per_face[7] == pytest.approx(per_edge[(faces3 == 7).any(axis=1)].max())
    with pytest.raises(ValueError, match="per must be"):
        dihedral_angle_changes(X, V, F, per="vertex")


def test_edge_length_changes_per_edge():
    V, F = grid(4, 3, size=(1.0, 1.0))
    assert np.allclose(edge_length_changes(1.5 * V, V, F), 0.5)
    X = V * [1.5, 1.0, 1.0]
    changes = edge_length_changes(X, V, F)
    assert changes.mean() == pytest.approx(edge_length_distortion(X, V, F))
    assert changes.max() == pytest.approx(0.5) and changes.min() == pytest.approx(0.0, abs=1e-15)


def test_normal_angle_of_a_tilted_triangle():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    X = V @ np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]]).T    # rotated 30 degrees about x
    assert normal_angle(X, V, F) == pytest.approx(30.0)
    assert normal_cosine_distance(X, V, F) == pytest.approx(1 - c)


def test_locality_against_a_hand_computation():
    V = np.zeros((4, 3))
    X = np.array([[0.0, 0, 0], [0.1, 0, 0], [2.0, 0, 0], [0, 0, 1.0]])
    inside = np.array([False, False, True, True])
    assert locality(X, V, inside) == pytest.approx((0 + 0.1) / 2 / ((2 + 1) / 2))
    assert locality(X + [1.0, 0, 0], V + [1.0, 0, 0], inside) == pytest.approx(0.1 / 3)
    with pytest.raises(ValueError, match="complement"):
        locality(X, V, np.ones(4, bool))
    with pytest.raises(ValueError, match="nothing inside"):
        locality(V, V, inside)


def test_displacement_outside_against_a_hand_computation():
    rng = np.random.default_rng(0)
    V, F = icosphere(2)
    V = V * [2.0, 1.0, 0.5]
    X = V + 0.01 * rng.standard_normal(V.shape)
    mask = np.where(V[F, 0].mean(1) > 0.8, rng.uniform(0.1, 1.0, len(F)), 0.0)
    d = displacement_outside(X, V, F, mask)
    # by hand: a vertex is outside when no face that contains it has a non-zero mask value
    outside = [i for i in range(len(V)) if all(mask[j] == 0 for j in range(len(F)) if i in F[j])]
    diag = np.sqrt(sum((V[:, k].max() - V[:, k].min()) ** 2 for k in range(3)))
    moved = [np.sqrt(sum((X[i, k] - V[i, k]) ** 2 for k in range(3))) / diag for i in range(len(V))]
    assert d["n_outside"] == len(outside) and 0 < len(outside) < len(V)
    assert d["mean_outside"] == pytest.approx(np.mean([moved[i] for i in outside]), rel=1e-12)
    assert d["max_outside"] == pytest.approx(max(moved[i] for i in outside), rel=1e-12)
    inside = sorted(set(range(len(V))) - set(outside))
    assert d["mean_inside"] == pytest.approx(np.mean([moved[i] for i in inside]), rel=1e-12)
    # the locality of the same edit is the ratio of the two means
    assert locality(X, V, np.isin(np.arange(len(V)), inside)) == pytest.approx(
        d["mean_outside"] / d["mean_inside"], rel=1e-12)
    full = displacement_outside(X, V, F, np.ones(len(F)))
    assert full["n_outside"] == 0 and np.isnan(full["mean_outside"])
    with pytest.raises(ValueError, match="mask_faces"):
        displacement_outside(X, V, F, np.ones(len(F) + 1))


def test_shared_sampling_is_the_same_points_on_every_method():
    V, F = grid(6, 6, size=(1.0, 1.0), jitter=0.2)
    s = SurfaceSampling(V, F, 5000, seed=2)
    np.testing.assert_array_equal(s.points(V), sample_surface(V, F, 5000, seed=2))
    lifted = V + [0.0, 0.0, 0.25]
    np.testing.assert_allclose(s.points(lifted), s.points(V) + [0.0, 0.0, 0.25])
    # a plane lifted by h: every sample is h from the other plane, inside its footprint
    P = s.points(V)
    assert chamfer(V, F, lifted, F, samples_a=s, samples_b=s) == pytest.approx(0.25, abs=1e-12)
    assert hausdorff(V, F, lifted, F, samples_a=P, samples_b=s.points(lifted)) == pytest.approx(0.25, abs=1e-12)
    with pytest.raises(ValueError, match="shape"):
        s.points(V[:-1])
