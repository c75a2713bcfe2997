"""Baselines: polar decomposition, Jacobian interpolation and mixing, linear blending, ARAP, the
shared interpolator interface; each on a case with a known answer."""
import numpy as np
import pytest

from pandas_nb.baselines import (
    BASELINES,
    ARAPInterpolation,
    BaselineInterpolator,
    JacobianInterpolation,
    JacobianMix,
    arap_interpolation,
    farthest_point_samples,
    handle_count,
    linear_interpolation,
    local_arap,
    polar,
    vertex_weights,
)


def test_jacobian_interpolation_rotates_rigidly(sphere):
    from scipy.spatial.transform import Rotation

    V, F = sphere()
    V = V * [2.0, 1.0, 0.5]
    R = Rotation.from_rotvec([0, 0, np.radians(120)]).as_matrix()
    interp = JacobianInterpolation(V, V @ R.T, F)
    half = Rotation.from_rotvec([0, 0, np.radians(60)]).as_matrix()
    assert np.abs(interp(0.5) - V @ half.T).max() < 1e-8          # halfway rotation, no shrinking
    assert np.abs(interp(1.0) - V @ R.T).max() < 1e-8
    lin = linear_interpolation(V, V @ R.T)(0.5)
    assert np.abs(lin - V @ half.T).max() > 0.5                    # the naive blend collapses


def test_jacobian_mix_regions_and_masked_interpolation(sphere):
    V, F = sphere(3)
    up = (V[:, 1] > 0.2).astype(float)
    big = V * [1.0, 1.3, 1.0]
    wide = V * [1.5, 1.0, 1.0]
    mix = JacobianMix(V, F, {"big": big, "wide": wide}, {"top": up, "all": np.ones(len(F))})
    assert np.array_equal(mix({"top": None, "all": None}), V)
    assert np.abs(mix({"all": "wide", "top": None}) - (wide - wide.mean(0) + V.mean(0))).max() < 1e-8
    # a region mask: faces outside it keep their shape and the untouched vertices stay in place
    X = mix({"top": "wide", "all": None})
    face_top = up[F].mean(1)
    untouched = np.ones(len(V), bool)
    untouched[np.unique(F[face_top > 0])] = False
    dev = np.abs(mix.solver.jacobians(X) - mix.solver.jacobians(V)).max(axis=(1, 2))
    far = V[F].mean(1)[:, 1] < -0.5
    assert dev[far].mean() < 0.6 * dev[face_top == 1].mean()       # the change is mostly local
    # two regions covering everything, both assigned the target: the target itself
    mix2 = JacobianMix(V, F, {"wide": wide}, {"a": up, "b": 1 - up})
    assert np.abs(mix2({"a": "wide", "b": "wide"}) - (wide - wide.mean(0) + V.mean(0))).max() < 1e-8
    assert np.allclose(X[untouched].mean(0), V[untouched].mean(0))
    assert np.abs(X[up == 1, 0] / V[up == 1, 0]).mean() > 1.3            # the top got wider
    with pytest.raises(ValueError, match="unknown target"):
        mix({"top": "tall"})
    interp = JacobianInterpolation(V, wide, F)
    assert np.allclose(interp(np.ones(len(F))), interp(1.0) - interp(1.0).mean(0) + V.mean(0), atol=1e-8)
    with pytest.raises(ValueError, match="per-face t"):
        interp(np.ones(3))


def test_polar_factors_rotation_and_symmetric_stretch():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    R = Rotation.random(20, random_state=1).as_matrix()
    A = rng.normal(size=(20, 3, 3))
    S = A @ np.transpose(A, (0, 2, 1)) + 0.5 * np.eye(3)      # symmetric positive definite
    R2, S2 = polar(R @ S)
    np.testing.assert_allclose(R2, R, atol=1e-10)
    np.testing.assert_allclose(S2, S, atol=1e-10)
    Rf, Sf = polar(R @ S @ np.diag([1.0, 1.0, -1.0]))           # a reflection goes into S
    np.testing.assert_allclose(np.linalg.det(Rf), 1.0, atol=1e-10)
    np.testing.assert_allclose(Sf, np.transpose(Sf, (0, 2, 1)), atol=1e-10)
    np.testing.assert_allclose(Rf @ Sf, R @ S @ np.diag([1.0, 1.0, -1.0]), atol=1e-10)


# ------------------------------------------------------------------------------------ ARAP


def _rotation(axis, degrees):
    from scipy.spatial.transform import Rotation

    axis = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(np.radians(degrees) * axis / np.linalg.norm(axis)).as_matrix()


def test_arap_with_every_vertex_as_a_handle_reproduces_the_target(sphere):
    from conftest import deform

    V, F = sphere(2)
    T = deform(V)
    arap = ARAPInterpolation(V, F, np.arange(len(V)), T)
    frames = arap.frames([0.25, 1.0])
    np.testing.assert_allclose(frames[1], T, atol=1e-12)
    np.testing.assert_allclose(frames[0], V + 0.25 * (T - V), atol=1e-12)   # handles on their paths


def test_arap_and_jacobian_interpolation_reproduce_a_rigid_motion(sphere):
    V, F = sphere(2)
    V = V * [1.5, 1.0, 0.6]
    R = _rotation([1, 2, 0.5], 70)
    c = np.array([0.3, -0.2, 0.5])
    T = V @ R.T + c
    arap = arap_interpolation(V, T, F, handle_fraction=0.05)
    assert len(arap.handles) == handle_count(len(V), 0.05) == 9
    np.testing.assert_allclose(arap(1.0, steps=8), T, atol=1e-4)     # sparse handles, exact answer
    # a translation keeps the straight handle paths rigid: exact at every frame
    shift = arap_interpolation(V, V + c, F).frames(np.linspace(0, 1, 5))
    np.testing.assert_allclose(shift, V[None] + np.linspace(0, 1, 5)[:, None, None] * c, atol=1e-4)
    # Jacobian interpolation turns along the geodesic: exact at every t (centroid moves linearly)
    half = _rotation([1, 2, 0.5], 35)
    X = JacobianInterpolation(V, T, F)(0.5)
    np.testing.assert_allclose(X, (V - V.mean(0)) @ half.T + V.mean(0) + 0.5 * (T.mean(0) - V.mean(0)), atol=1e-8)


def test_linear_interpolation_at_t_is_the_weighted_average(sphere):
    from conftest import deform

    V, F = sphere(2)
    T = deform(V, 1)
    np.testing.assert_allclose(linear_interpolation(V, T)(0.5), 0.5 * (V + T), atol=0)
    np.testing.assert_allclose(BaselineInterpolator("linear", V, T, F).frames([0.25])[0], 0.75 * V + 0.25 * T)


def test_local_arap_keeps_the_outside_fixed_and_moves_a_free_part_rigidly():
    """Two spheres in one mesh; the mask covers the second one, whose target is a rotation of it:
    the first stays exactly, the second lands exactly on its target."""
    from conftest import two_components

    V, F = two_components()
    second = np.arange(len(V)) >= 162
    c2 = V[second].mean(0)
    T = V.copy()
    T[second] = (V[second] - c2) @ _rotation([0, 0, 1], 50).T + c2 + [0.0, 0.4, 0.0]
    w = second.astype(float)
    arap = local_arap(V, T, F, w, handle_fraction=0.1)
    X = arap(1.0, steps=8)
    np.testing.assert_array_equal(X[~second], V[~second])
    np.testing.assert_allclose(X[second], T[second], atol=1e-4)
    assert np.isin(arap.handles, np.flatnonzero(second)).sum() == handle_count(int(second.sum()), 0.1) == 5
    with pytest.raises(ValueError, match="zero everywhere"):
        local_arap(V, T, F, np.zeros(len(V)))


def test_farthest_point_samples_spread_and_validate():
    from conftest import grid

    V, F = grid(11, 11, size=(1.0, 1.0))
    b = farthest_point_samples(V, 4)
    corners = {tuple(p) for p in V[b][:, :2].round(6)}
    assert corners == {(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)}
    inside = V[:, 0] > 0.5
    assert inside[farthest_point_samples(V, 5, inside)].all()
    with pytest.raises(ValueError, match="k must be"):
        farthest_point_samples(V, 0)


def test_vertex_weights_of_a_face_mask():
    F = np.array([[0, 1, 2], [0, 2, 3]])
    np.testing.assert_allclose(vertex_weights(F, np.array([1.0, 0.0]), 4), [0.5, 1.0, 0.5, 0.0])
    np.testing.assert_allclose(vertex_weights(F, np.ones(2), 4), np.ones(4))
    with pytest.raises(ValueError, match="one value per face"):
        vertex_weights(F, np.ones(3), 4)


def test_baseline_interpolator_masks_like_the_model(sphere):
    """The masked baselines: faces off the mask keep the source (linear, local ARAP: exactly;
    Jacobian: identity Jacobians and the untouched vertices' mean in place)."""
    from conftest import deform
    from pandas_nb.poisson import untouched_vertices

    V, F = sphere(3)
    T = deform(V)
    M = (V[F].mean(1)[:, 1] > 0.3).astype(float)
    untouched = untouched_vertices(F, M > 0, len(V))
    for method in BASELINES:
        ip = BaselineInterpolator(method, V, T, F, mask=M)
        X = ip.frame(1.0)
        if method == "jacobian_interp":
            np.testing.assert_allclose(X, JacobianInterpolation(V, T, F)(M), atol=1e-12)
            np.testing.assert_allclose(X[untouched].mean(0), V[untouched].mean(0), atol=1e-12)
        else:
            np.testing.assert_array_equal(X[untouched], V[untouched])
        assert np.abs(X[~untouched] - V[~untouched]).max() > 0.05
        full = BaselineInterpolator(method, V, T, F)
        np.testing.assert_allclose(full.frame(0.0), V, atol=1e-4 if method == "arap" else 1e-12)
    with pytest.raises(ValueError, match="unknown baseline"):
        BaselineInterpolator("vcmc", V, T, F)
    with pytest.raises(ValueError, match="values but the source mesh has"):
        BaselineInterpolator("linear", V, T, F, mask=np.ones(3))
