import igl
import numpy as np
import pytest
import scipy.sparse as sp

from pandas_nb import operators as ops
from pandas_nb.mesh import connected_components, face_areas, vertex_normals
from pandas_nb.operators import (
    compute_eigenbasis,
    cotan_laplacian,
    diffusion_operators,
    eigenbasis,
    face_frames,
    gradient_operator,
    icosphere,
    mass_matrix,
    vertex_gradient_operator,
    vertex_to_face,
)

from conftest import blob, cylinder, ellipsoid, grid, tetrahedron, two_components

MESHES = {
    "tetrahedron": tetrahedron,
    "icosphere": lambda: icosphere(2),
    "grid": lambda: grid(jitter=0.3),
    "cylinder": cylinder,
    "two_components": two_components,
}


def naive_cotan_laplacian(V, F):
    """Loop over faces; for each corner, half the cotangent of its angle on the opposite edge."""
    n = len(V)
    L = np.zeros((n, n))
    for f in F:
        for k in range(3):
            i, j, o = f[(k + 1) % 3], f[(k + 2) % 3], f[k]
            u, w = V[i] - V[o], V[j] - V[o]
            cot = np.dot(u, w) / np.linalg.norm(np.cross(u, w))
            L[i, j] -= 0.5 * cot
            L[j, i] -= 0.5 * cot
            L[i, i] += 0.5 * cot
            L[j, j] += 0.5 * cot
    return L


def naive_face_gradient(V, F, f):
    """grad f on each face = sum_i f_i (n x e_i) / (2A), e_i the edge opposite vertex i (ccw)."""
    out = np.zeros((len(F), 3))
    for j, (a, b, c) in enumerate(F):
        nrm = np.cross(V[b] - V[a], V[c] - V[a])
        dA = np.linalg.norm(nrm)
        n = nrm / dA
        for vi, (p, q) in ((a, (b, c)), (b, (c, a)), (c, (a, b))):
            out[j] += f[vi] * np.cross(n, V[q] - V[p]) / dA
    return out


@pytest.mark.parametrize("name", list(MESHES))
def test_cotan_laplacian_matches_naive_reference(name):
    V, F = MESHES[name]()
    L = cotan_laplacian(V, F)
    np.testing.assert_allclose(L.toarray(), naive_cotan_laplacian(V, F), atol=1e-12)
    # sign convention: positive semi-definite, constants in the kernel
    w = np.linalg.eigvalsh(L.toarray())
    assert w.min() > -1e-10
    assert abs(L @ np.ones(len(V))).max() < 1e-12


@pytest.mark.parametrize("name", list(MESHES))
def test_gradient_matches_naive_reference_and_is_stacked_by_coordinate(name):
    V, F = MESHES[name]()
    f = np.random.default_rng(1).normal(size=len(V))
    G = gradient_operator(V, F)
    m = len(F)
    assert G.shape == (3 * m, len(V))
    g = (G @ f).reshape(3, m).T
    np.testing.assert_allclose(g, naive_face_gradient(V, F, f), atol=1e-10)


@pytest.mark.parametrize("name", ["icosphere", "cylinder", "grid"])
def test_gradient_of_linear_function_is_exact(name):
    V, F = MESHES[name]()
    a = np.array([0.3, -1.2, 0.7])
    G = gradient_operator(V, F)
    g = (G @ (V @ a)).reshape(3, len(F)).T
    n = face_frames(V, F)[:, 2]
    expected = a - (n @ a)[:, None] * n  # the tangential part of a
    np.testing.assert_allclose(g, expected, atol=1e-12)


@pytest.mark.parametrize("name", list(MESHES))
def test_poisson_matrix_is_the_laplacian(name):
    V, F = MESHES[name]()
    G = gradient_operator(V, F)
    A = sp.diags(np.tile(face_areas(V, F), 3))
    np.testing.assert_allclose((G.T @ A @ G).toarray(), cotan_laplacian(V, F).toarray(), atol=1e-10)


def test_mass_matrices_against_libigl_and_definitions():
    V, F = icosphere(2)
    area = face_areas(V, F).sum()
    for kind, t in (("voronoi", igl.MASSMATRIX_TYPE_VORONOI), ("barycentric", igl.MASSMATRIX_TYPE_BARYCENTRIC)):
        M = mass_matrix(V, F, kind)
        np.testing.assert_allclose(M.toarray(), igl.massmatrix(V, F, t).toarray(), atol=1e-15)
        assert abs(M.diagonal().sum() - area) < 1e-12 * area
    # barycentric: a third of the incident areas
    bary = np.zeros(len(V))
    np.add.at(bary, F.ravel(), np.repeat(face_areas(V, F) / 3, 3))
    np.testing.assert_allclose(mass_matrix(V, F, "barycentric").diagonal(), bary, rtol=1e-12)
    # voronoi on an all-acute mesh: (1/8) sum over incident edges |e|^2 (cot a + cot b)
    L = naive_cotan_laplacian(V, F)
    D2 = ((V[:, None] - V[None]) ** 2).sum(-1)
    vor = (-L * D2).sum(1) / 4.0
    np.testing.assert_allclose(mass_matrix(V, F, "voronoi").diagonal(), vor, rtol=1e-10)
    with pytest.raises(ValueError, match="kind must be one of"):
        mass_matrix(V, F, "lumped")


def test_vertex_gradient_exact_for_linear_functions_on_a_plane():
    V, F = grid(jitter=0.3)
    frames = ops.vertex_frames(V, F)
    gx, gy = vertex_gradient_operator(V, F, frames)
    a = np.array([0.4, -0.9, 0.0])
    f = V @ a
    np.testing.assert_allclose(gx @ f, frames[:, 0] @ a, atol=1e-12)
    np.testing.assert_allclose(gy @ f, frames[:, 1] @ a, atol=1e-12)
    np.testing.assert_allclose(np.abs(frames[:, 2, 2]), 1.0)


def test_frames_are_orthonormal():
    V, F = ellipsoid(2)
    for Fr in (ops.vertex_frames(V, F), face_frames(V, F)):
        np.testing.assert_allclose(np.einsum("nij,nkj->nik", Fr, Fr), np.broadcast_to(np.eye(3), Fr.shape), atol=1e-12)


def test_vertex_normals_match_libigl_and_frames_refuse_isolated_vertices():
    V, F = ellipsoid(2)
    ref = igl.per_vertex_normals(V, F, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA)
    np.testing.assert_allclose(vertex_normals(V, F), ref, atol=1e-12)
    V2 = np.vstack([V, [[5.0, 5.0, 5.0]]])  # an unreferenced vertex: normal 0, no tangent frame
    np.testing.assert_array_equal(vertex_normals(V2, F)[-1], 0.0)
    with pytest.raises(ValueError, match="no incident face"):
        ops.vertex_frames(V2, F)


def test_vertex_to_face_is_the_mean():
    V, F = tetrahedron()
    np.testing.assert_allclose(vertex_to_face(F, V), V[F].mean(1))
    # a tensor stays a tensor and keeps its graph (the spectral aggregator's face values)
    import torch

    Vt = torch.tensor(V, requires_grad=True)
    out = vertex_to_face(F, Vt)
    assert isinstance(out, torch.Tensor)
    np.testing.assert_allclose(out.detach().numpy(), V[F].mean(1))
    out.sum().backward()
    np.testing.assert_allclose(Vt.grad.numpy(), np.full((4, 3), 1.0))  # every vertex is in 3 faces


def test_sphere_spectrum_is_l_times_l_plus_one_over_r_squared():
    r = 2.0
    V, F = icosphere(5, radius=r)  # 10242 vertices
    eb = eigenbasis(V, F, 25, cache_dir=False)
    ref = np.concatenate([[l * (l + 1) / r**2] * (2 * l + 1) for l in range(5)])
    assert abs(eb.evals[0]) < 1e-8
    rel = np.abs(eb.evals[1:] - ref[1:]) / ref[1:]
    assert rel.max() < 0.01, rel.max()


@pytest.mark.parametrize("name", ["icosphere", "cylinder", "two_components"])
def test_eigenbasis_is_an_m_orthonormal_generalised_eigenbasis(name):
    V, F = MESHES[name]()
    k = 12
    eb = compute_eigenbasis(V, F, k)
    L = cotan_laplacian(V, F)
    M = mass_matrix(V, F)
    np.testing.assert_allclose(eb.evecs.T @ M @ eb.evecs, np.eye(k), atol=1e-9)
    res = L @ eb.evecs - (M @ eb.evecs) * eb.evals
    assert np.abs(res).max() < 1e-7 * max(1.0, eb.evals.max())
    assert np.all(np.diff(eb.evals) >= -1e-10)
    n_zero = int((np.abs(eb.evals) < 1e-8).sum())
    assert n_zero == connected_components(F, len(V))[0]


@pytest.mark.slow
def test_shift_invert_path_matches_dense_solve():
    V, F = ellipsoid(4)  # 2562 vertices: shift-invert path
    eb = compute_eigenbasis(V, F, 10)
    import scipy.linalg

    w = scipy.linalg.eigh(cotan_laplacian(V, F).toarray(), mass_matrix(V, F).toarray(), eigvals_only=True,
                          subset_by_index=[0, 9])
    np.testing.assert_allclose(eb.evals, w, rtol=1e-8, atol=1e-10)



@pytest.mark.slow
@pytest.mark.parametrize("level, k", [(3, 9), (3, 16), (4, 16)])
def test_shift_invert_finds_every_copy_of_a_repeated_eigenvalue(level, k):
    """Icosphere spectra are exactly repeated (2l + 1 copies for l <= 2); a single Lanczos run
    returned 5.97 three times instead of five at level 3, k = 9, and a later eigenvalue in place
    of the missing copies."""
    V, F = icosphere(level)  # 642 and 2562 vertices: the shift-invert path
    eb = compute_eigenbasis(V, F, k)
    import scipy.linalg

    w = scipy.linalg.eigh(cotan_laplacian(V, F).toarray(), mass_matrix(V, F).toarray(), eigvals_only=True,
                          subset_by_index=[0, k - 1])
    np.testing.assert_allclose(eb.evals, w, rtol=1e-8, atol=1e-10)
    M = mass_matrix(V, F)
    np.testing.assert_allclose(eb.evecs.T @ M @ eb.evecs, np.eye(k), atol=1e-9)
    res = cotan_laplacian(V, F) @ eb.evecs - (M @ eb.evecs) * eb.evals
    assert np.abs(res).max() < 1e-7 * eb.evals.max()

def test_canonical_sign_survives_flips_and_vertex_reordering():
    V, F = blob(4)  # no symmetry: distinct eigenvalues, every sign decided by the third moment
    eb = compute_eigenbasis(V, F, 8)
    assert np.all(np.diff(eb.evals[1:]) > 1e-3 * eb.evals[1:-1])
    perm = np.random.default_rng(3).permutation(len(V))
    inv = np.argsort(perm)
    eb2 = compute_eigenbasis(V[perm], inv[F], 8)
    mass = mass_matrix(V, F).diagonal()[:, None]
    m3 = (mass * eb.evecs**3).sum(0)
    assert np.all(m3 > 1e-3 * (mass * np.abs(eb.evecs) ** 3).sum(0))  # decided, positive third moments
    np.testing.assert_allclose(eb2.evecs[inv], eb.evecs, atol=1e-6)
    # an explicit flip is undone by the rule
    flipped = -eb.evecs.copy()
    ops._canonical_signs(flipped, mass_matrix(V, F).diagonal())
    np.testing.assert_allclose(flipped, eb.evecs)


def test_eigenbasis_cache_hit_is_equal_and_verified(tmp_path, monkeypatch):
    V, F = blob(5)
    cold = eigenbasis(V, F, 16, cache_dir=tmp_path)
    files = list(tmp_path.glob("eig-*.npz"))
    assert len(files) == 1
    # a hit is read, not recomputed (its speed-up is measured in benchmarks/bench_geometry.py)
    with monkeypatch.context() as m:
        m.setattr(ops, "compute_eigenbasis", lambda *a, **k: pytest.fail("cache hit recomputed"))
        warm = eigenbasis(V, F, 16, cache_dir=tmp_path)
    np.testing.assert_array_equal(cold.evecs, warm.evecs)
    # other parameters or other vertices are other entries
    eigenbasis(V, F, 8, cache_dir=tmp_path)
    eigenbasis(V * 1.01, F, 16, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("eig-*.npz"))) == 3
    # a corrupt entry is recomputed with a warning, not trusted
    files[0].write_bytes(b"not a zip file")
    with pytest.warns(UserWarning, match="unreadable cache entry"):
        again = eigenbasis(V, F, 16, cache_dir=tmp_path)
    np.testing.assert_allclose(again.evecs, cold.evecs, atol=1e-8)
    # an entry whose stored key does not match is recomputed
    z = dict(np.load(files[0]))
    z["evecs"] = z["evecs"] * 0 + 1
    z["key"] = np.array("0" * 64)
    np.savez(files[0], **z)
    np.testing.assert_allclose(eigenbasis(V, F, 16, cache_dir=tmp_path).evecs, cold.evecs, atol=1e-8)


def test_eigenbasis_errors():
    V, F = tetrahedron()
    with pytest.raises(ValueError, match="k must be in"):
        compute_eigenbasis(V, F, 5)


def test_diffusion_operators_cached_round_trip(tmp_path):
    V, F = icosphere(3)
    a = diffusion_operators(V, F, 10, cache_dir=tmp_path)
    b = diffusion_operators(V, F, 10, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("dop-*.npz"))) == 1
    for x, y in zip(a, b):
        if sp.issparse(x):
            assert (x != y).nnz == 0
        else:
            np.testing.assert_array_equal(x, y)
    np.testing.assert_allclose(a.mass, mass_matrix(V, F).diagonal())


def test_eigenbasis_does_not_depend_on_earlier_calls():
    V, F = blob(4)
    first = compute_eigenbasis(V, F, 8)
    compute_eigenbasis(*ellipsoid(4), 12)  # another solve in between
    again = compute_eigenbasis(V, F, 8)
    np.testing.assert_array_equal(first.evecs, again.evecs)
    np.testing.assert_array_equal(first.evals, again.evals)


# ------------------------------------------------------------------ raw targets (robust Laplacian)


def test_robust_laplacian_of_a_clean_mesh_is_the_cotangent_laplacian():
    V, F = icosphere(3)
    L, M = ops.robust_laplacian_and_mass(V, F)
    assert abs(L - cotan_laplacian(V, F)).max() < 1e-12  # an icosphere is intrinsically Delaunay
    np.testing.assert_allclose(M, mass_matrix(V, F, "barycentric").diagonal(), rtol=1e-12)
    Lp, Mp = ops.robust_laplacian_and_mass(V)  # its vertices as a point cloud
    assert Mp.sum() == pytest.approx(M.sum(), rel=0.05) and (Mp > 0).all()


def test_point_cloud_normals_are_consistently_oriented():
    V, F = ellipsoid(3)
    N = ops.point_cloud_normals(V)
    cos = (N * vertex_normals(V, F)).sum(1)
    assert cos.min() > 0.95  # outward everywhere, like the mesh's
    flipped = ops.point_cloud_normals(V, reference=-vertex_normals(V, F))
    np.testing.assert_allclose(flipped, -N, atol=1e-12)
    # two separate pieces are oriented each on its own
    V2, F2 = two_components()
    cos2 = (ops.point_cloud_normals(V2) * vertex_normals(V2, F2)).sum(1)
    assert cos2.min() > 0.9


def test_neighbor_gradient_is_exact_for_linear_functions_on_a_plane():
    V, F = grid(9, 7, jitter=0.3)
    N = np.tile([0.0, 0.0, 1.0], (len(V), 1))
    gx, gy, frames = ops.neighbor_gradient_operator(V, N, reg=0.0)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", frames, frames), np.broadcast_to(np.eye(3), frames.shape),
                               atol=1e-12)
    f = V @ np.array([2.0, -3.0, 0.5])
    want_x = frames[:, 0] @ np.array([2.0, -3.0, 0.0])
    want_y = frames[:, 1] @ np.array([2.0, -3.0, 0.0])
    np.testing.assert_allclose(gx @ f, want_x, atol=1e-9)
    np.testing.assert_allclose(gy @ f, want_y, atol=1e-9)


def test_robust_operators_of_a_non_manifold_mesh_keep_the_spectrum():
    from data_synth import non_manifold

    from pandas_nb.mesh import validate_mesh

    V, F = ellipsoid(3)
    Vn, Fn = non_manifold(V, F, split=False)
    with pytest.raises(ValueError, match="non-manifold edges"):
        validate_mesh(Vn, Fn)
    ref = compute_eigenbasis(V, F, 10).evals
    raw = ops.compute_robust_operators(Vn, Fn, 10)
    # flipped duplicates do not change the surface; the fins add a little area of their own
    np.testing.assert_allclose(raw.evals[1:], ref[1:], rtol=0.05)
    assert raw.mass.sum() == pytest.approx(mass_matrix(V, F).diagonal().sum(), rel=0.05)
    cloud = ops.compute_robust_operators(V, None, 10)
    np.testing.assert_allclose(cloud.evals[1:], ref[1:], rtol=0.05)
    assert cloud.evecs.shape == (len(V), 10) and np.isfinite(cloud.grad_x.data).all()
    with pytest.raises(ValueError, match="not referenced"):
        ops.compute_robust_operators(np.vstack([V, [[9.0, 9, 9]]]), F, 10)


def test_sphere_eigenvalues_list_degrees_with_multiplicity():
    ref = np.concatenate([[l * (l + 1) / 4.0] * (2 * l + 1) for l in range(6)])
    np.testing.assert_array_equal(ops.sphere_eigenvalues(36, radius=2.0), ref)
    np.testing.assert_array_equal(ops.sphere_eigenvalues(5), [0.0, 2.0, 2.0, 2.0, 6.0])
    V, F = icosphere(4, radius=2.0)
    ref = ops.sphere_eigenvalues(25, 2.0)                      # l = 0..4: whole eigenspaces
    eb = eigenbasis(V, F, 25, cache_dir=False)
    rel = np.abs(eb.evals[1:] - ref[1:]) / ref[1:]
    assert rel.max() < 0.02, rel.max()
    with pytest.raises(ValueError, match="positive integer"):
        ops.sphere_eigenvalues(0)
    with pytest.raises(ValueError, match="radius"):
        ops.sphere_eigenvalues(4, radius=-1.0)


def test_heat_diffusion_is_the_matrix_exponential_and_conserves_heat():
    import scipy.linalg

    V, F = icosphere(1, radius=1.5)                  # 42 vertices: the full basis is the exact flow
    eb = compute_eigenbasis(V, F, len(V))
    mass = mass_matrix(V, F).diagonal()
    f = np.random.default_rng(0).normal(size=(len(V), 2))
    ts = np.array([0.0, 0.03, 0.3])
    u = ops.heat_diffusion(eb.evals, eb.evecs, mass, f, ts)
    assert u.shape == (3, len(V), 2)
    A = np.linalg.solve(np.diag(mass), cotan_laplacian(V, F).toarray())
    for i, t in enumerate(ts):
        np.testing.assert_allclose(u[i], scipy.linalg.expm(-t * A) @ f, atol=1e-10)
    np.testing.assert_allclose(mass @ u[2], mass @ f, atol=1e-10)                  # heat is conserved
    one = ops.heat_diffusion(eb.evals, eb.evecs, mass, f[:, 0], 0.03)
    np.testing.assert_allclose(one, u[1, :, 0], atol=1e-12)
    # a truncated basis is a low-pass filter: at t = 0 it gives the projection, not f
    low = ops.heat_diffusion(eb.evals[:9], eb.evecs[:, :9], mass, f[:, 0], 0.0)
    proj = eb.evecs[:, :9] @ (eb.evecs[:, :9].T @ (mass * f[:, 0]))
    np.testing.assert_allclose(low, proj, atol=1e-12)
    assert np.abs(low - f[:, 0]).max() > 0.1
    with pytest.raises(ValueError, match="t must be"):
        ops.heat_diffusion(eb.evals, eb.evecs, mass, f, -1.0)
    with pytest.raises(ValueError, match="f must have shape"):
        ops.heat_diffusion(eb.evals, eb.evecs, mass, f[:5], 0.1)
    with pytest.raises(ValueError, match="mass must have shape"):
        ops.heat_diffusion(eb.evals, eb.evecs, mass[:5], f, 0.1)
