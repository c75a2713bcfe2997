"""Rigid alignment: Procrustes, trimmed point-to-plane ICP with several starts, analysis-by-synthesis refinement."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pandas_nb.align import (RotationSearch, fit_translation, icp, principal_axes, procrustes, refine_alignment,
                             rigid_align)

from conftest import blob


def _angle(R):
    return float(np.degrees(Rotation.from_matrix(R).magnitude()))


@pytest.fixture(scope="module")
def shapes():
    """An asymmetric closed surface at two resolutions (same surface, unrelated vertex counts)."""
    return blob(3), blob(2)


def test_procrustes_recovers_a_rigid_map():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(40, 3))
    R = Rotation.from_rotvec([0.4, -1.1, 0.3]).as_matrix()
    t = np.array([0.5, -2.0, 1.0])
    R2, t2 = procrustes(P, P @ R.T + t)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)
    # a mirror image has no rotation that fits it: the result is still a proper rotation
    R3, _ = procrustes(P, P * [-1.0, 1.0, 1.0])
    assert np.linalg.det(R3) == pytest.approx(1.0)
    # weights: points with weight 0 do not count
    Q = P @ R.T + t
    Q[:5] += 10.0
    R4, t4 = procrustes(P, Q, weights=np.r_[np.zeros(5), np.ones(35)])
    np.testing.assert_allclose(R4, R, atol=1e-12)
    with pytest.raises(ValueError, match="k >= 3"):
        procrustes(P[:2], P[:2])
    c, axes = principal_axes(P * [3.0, 1.0, 0.2])
    assert np.linalg.det(axes) == pytest.approx(1.0) and abs(axes[0, 0]) > 0.9


def test_rigid_align_recovers_a_rotation_of_another_triangulation(shapes):
    (V, F), (V2, F2) = shapes
    for rotvec, start in (([0.2, -0.25, 0.1], "identity"), ([0.0, 2.2, 0.9], "axes")):
        R = Rotation.from_rotvec(rotvec).as_matrix()
        moved = V2 @ R.T + [0.3, -0.2, 0.1]
        # no holes, same pose: fit every point (trimming would favour the vertices of the coarse copy,
        # which lie on the surface, over its chords, and leave 1.7-2.2 degrees)
        fit = rigid_align(moved, F2, V, F, trim=1.0)
        assert fit.start.startswith(start), fit
        assert _angle(fit.rotation @ R) < 0.5  # 0.39 measured: the copy differs from the surface by its chords
        assert fit.residual < 0.02
        np.testing.assert_allclose(fit.apply(moved), V2, atol=0.02)
    # from the identity alone, ICP does not come back from 135 degrees: the principal-axes starts are needed
    R = Rotation.from_rotvec([0.0, 2.2, 0.9]).as_matrix()
    only = rigid_align(V2 @ R.T, F2, V, F, starts="identity", trim=1.0)
    assert _angle(only.rotation @ R) > 20.0 and only.residual > 1.5 * fit.residual


@pytest.mark.slow
def test_rigid_align_with_holes_and_as_a_point_cloud(shapes):
    (V, F), _ = shapes
    R = Rotation.from_rotvec([0.15, 0.2, -0.3]).as_matrix()
    keep = V[F].mean(1)[:, 0] < 0.6  # cut the faces beyond x = 0.6 (a hole on one side)
    fit = rigid_align(V @ R.T, F[keep], V, F)
    assert _angle(fit.rotation @ R) < 0.1
    cloud = rigid_align((V @ R.T)[::3], None, V, F)
    assert _angle(cloud.rotation @ R) < 0.5
    with pytest.raises(ValueError, match="finite"):
        rigid_align(np.full((5, 3), np.nan), None, V, F)


def test_icp_converges_and_fit_translation(shapes):
    (V, F), _ = shapes
    R = Rotation.from_rotvec([0.1, 0.0, 0.05]).as_matrix()
    P = V[::2] @ R.T + 0.05
    R2, t2, res = icp(P, V, F, trim=1.0)
    assert _angle(R2 @ R) < 1e-4 and res < 1e-6
    t, res = fit_translation(V[::2] + [0.02, -0.01, 0.03], V, F)
    np.testing.assert_allclose(t, [-0.02, 0.01, -0.03], atol=1e-6)


def test_refine_alignment_finds_the_frame_a_reconstruction_prefers(shapes):
    """A stand-in model that always reconstructs the surface in its own frame: the energy is smallest
    where the target is turned back into that frame, and the compass search gets there."""
    (V, F), (V2, F2) = shapes
    R = Rotation.from_rotvec([0.2, 0.0, -0.15]).as_matrix()
    calls = []

    def reconstruct(rotations):
        calls.append(len(rotations))
        return np.broadcast_to(V, (len(rotations), *V.shape))

    # steps down to 1/4 degree; every point counts (no holes here, see above)
    fit = refine_alignment(V2 @ R.T + 1.0, F2, reconstruct, F,
                           search=RotationSearch(min_step_degrees=0.25, max_evaluations=200, trim=1.0))
    assert _angle(fit.rotation @ R) < 0.7  # 0.41 measured: the coarse copy's chords
    assert fit.residual < 0.3 * fit.residuals[0]  # 0.013 against 0.056 at the start
    assert calls[0] == 1 and set(calls[1:]) == {6}
    np.testing.assert_allclose(fit.apply(V2 @ R.T + 1.0).mean(0), V2.mean(0), atol=0.02)
    with pytest.raises(ValueError, match="reconstruct must return"):
        refine_alignment(V2, F2, lambda rotations: np.zeros((len(rotations), 3)), F)
