"""The geometry core on a real scanned-and-cleaned face (ICT FaceKit, shipped in pandas_nb/data)."""

import numpy as np
import pytest
import scipy.sparse.linalg as sla

from pandas_nb.data import load_ict_face
from pandas_nb.mesh import bounding_box_diagonal, validate_mesh
from pandas_nb.operators import compute_eigenbasis, cotan_laplacian, eigenbasis, mass_matrix
from pandas_nb.poisson import PoissonSolver


@pytest.fixture(scope="module")
def face():
    return load_ict_face()


def test_shipped_face_is_a_valid_open_mesh(face):
    r = validate_mesh(face.neutral, face.faces)
    assert (r.n_vertices, r.n_faces, r.n_components) == (9409, 18460, 1)
    assert r.n_boundary_loops == 4  # outer rim, two eye openings, mouth
    assert face.deltas.shape == (57, 9409, 3)
    with pytest.raises(ValueError, match="unknown ICT expression 'smile'"):
        face.expression({"smile": 1.0})


def test_expressions_are_reconstructed_exactly_from_their_jacobians(face):
    solver = PoissonSolver(face.neutral, face.faces)
    X = np.stack([face.expression({"jawOpen": 1.0}), face.expression({"mouthSmile_L": 1.0, "browDown_R": 0.7})])
    Xr = solver.solve(solver.jacobians(X), centroids=solver.component_centroids(X))
    assert np.abs(Xr - X).max() < 1e-9 * bounding_box_diagonal(face.neutral)


def test_eigenbasis_on_the_real_mesh(face, tmp_path):
    eb = eigenbasis(face.neutral, face.faces, 32, cache_dir=tmp_path)
    L, M = cotan_laplacian(face.neutral, face.faces), mass_matrix(face.neutral, face.faces)
    assert abs(eb.evals[0]) < 1e-10 and eb.evals[1] > 1e-4
    np.testing.assert_allclose(eb.evecs.T @ M @ eb.evecs, np.eye(32), atol=1e-8)
    assert np.abs(L @ eb.evecs - (M @ eb.evecs) * eb.evals).max() < 1e-7


def test_shift_invert_retries_with_another_shift(face, monkeypatch):
    calls = []
    real = sla.eigsh

    def flaky(*args, **kwargs):
        calls.append(kwargs["sigma"])
        if len(calls) == 1:
            raise sla.ArpackNoConvergence("no convergence (injected)", np.zeros(0), np.zeros((0, 0)))
        return real(*args, **kwargs)

    monkeypatch.setattr(sla, "eigsh", flaky)
    eb = compute_eigenbasis(face.neutral, face.faces, 8)
    assert len(calls) == 2 and calls[1] == 10 * calls[0] < 0
    assert abs(eb.evals[0]) < 1e-10


def test_shift_invert_gives_up_with_a_clear_error(face, monkeypatch):
    def never(*args, **kwargs):
        raise sla.ArpackNoConvergence("no convergence (injected)", np.zeros(0), np.zeros((0, 0)))

    monkeypatch.setattr(sla, "eigsh", never)
    with pytest.raises(RuntimeError, match="shift-invert failed after 4 tries"):
        compute_eigenbasis(face.neutral, face.faces, 8)
