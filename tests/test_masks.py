"""Masks: vertex -> face rules, part and vertex-set masks, geodesic balls against analytic values."""

import numpy as np
import pytest

from pandas_nb import masks

R = 2.0  # sphere(3, R): 642 vertices, 1280 faces; sphere(4, R): 2562 vertices, mean edge ~0.08


def _great_circle(V, c):
    cos = np.clip(V @ V[c] / (np.linalg.norm(V, axis=1) * np.linalg.norm(V[c])), -1.0, 1.0)
    return R * np.arccos(cos)


def test_vertex_to_face_rules_match_loops():
    rng = np.random.default_rng(0)
    F = rng.integers(0, 20, size=(30, 3))
    w = rng.random(20)
    for rule, fn in (("mean", np.mean), ("min", np.min), ("max", np.max)):
        ref = np.array([fn([w[a], w[b], w[c]]) for a, b, c in F])
        np.testing.assert_allclose(masks.vertex_to_face_mask(F, w, rule=rule), ref, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="rule"):
        masks.vertex_to_face_mask(F, w, rule="median")
    with pytest.raises(ValueError, match="vertex 19"):
        masks.vertex_to_face_mask(F, w[:10])


@pytest.mark.parametrize(
    "bad, pattern",
    [
        (np.ones(4), "4 values but the source mesh has 5 faces"),
        (np.ones((5, 1)), "1-D"),
        (np.array([0, 0.5, 1.5, 0, 0]), r"\[0, 1\]"),
        (np.array([0, -0.1, 1, 0, 0]), r"\[0, 1\]"),
        (np.array([0, np.nan, 1, 0, 0]), "NaN"),
        (np.array(["a"] * 5), "numeric"),
    ],
)
def test_validate_mask_errors(bad, pattern):
    with pytest.raises(ValueError, match=pattern):
        masks.validate_mask(bad, 5)


def test_validate_masks_stack():
    out = masks.validate_masks([np.zeros(3), np.ones(3)], 3, n_masks=2)
    assert out.shape == (2, 3) and out.dtype == np.float64
    with pytest.raises(ValueError, match="one mask per target"):
        masks.validate_masks([np.zeros(3)], 3, n_masks=2)
    with pytest.raises(ValueError, match=r"masks\[1\]"):
        masks.validate_masks([np.zeros(3), np.full(3, 2.0)], 3)


def test_mask_from_vertices_and_parts(sphere):
    V, F = sphere(3, R)
    n = V.shape[0]
    labels = (V[:, 2] > 0).astype(np.int64) + 2 * (V[:, 0] > 1.0)  # parts 0, 1, 2, 3
    names = ["south", "north", "east_south", "east_north"]
    by_name = masks.mask_from_parts(F, labels, ["north", "east_north"], part_names=names, rule="min")
    by_index = masks.mask_from_parts(F, labels, [1, 3], rule="min")
    by_vertices = masks.mask_from_vertices(F, n, np.flatnonzero(V[:, 2] > 0), rule="min")
    np.testing.assert_array_equal(by_name, by_index)
    np.testing.assert_array_equal(by_name, by_vertices)
    # a face is in under "min" iff its three vertices are in the northern hemisphere
    np.testing.assert_array_equal(by_name, np.all(V[F][:, :, 2] > 0, axis=1).astype(float))
    soft = masks.mask_from_parts(F, labels, [1, 3])
    assert set(np.round(np.unique(soft), 6)) <= {0.0, 0.333333, 0.666667, 1.0}
    assert (soft > 0).sum() > (by_name > 0).sum()
    with pytest.raises(ValueError, match="unknown part 'tail'"):
        masks.mask_from_parts(F, labels, "tail", part_names=names)
    with pytest.raises(ValueError, match="does not occur"):
        masks.mask_from_parts(F, labels, 7)
    with pytest.raises(ValueError, match="empty"):
        masks.mask_from_vertices(F, n, [])
    with pytest.raises(ValueError, match=r"\[0, 641\]"):
        masks.mask_from_vertices(F, n, [n])


def _mean_edge(V, F):
    return np.linalg.norm(V[F] - V[np.roll(F, 1, axis=1)], axis=2).mean()


def test_exact_geodesic_on_sphere_is_r_times_angle(sphere):
    V, F = sphere(4, R)
    ref = _great_circle(V, 0)
    d = masks.geodesic_distance(V, F, 0, method="exact")
    assert d[0] == 0.0
    sel = ref > 0.1
    # the polyhedron is inscribed in the sphere, so its geodesics are a little shorter
    rel = (ref[sel] - d[sel]) / ref[sel]
    assert rel.max() < 0.005 and rel.min() > -1e-9, (rel.min(), rel.max())


def test_heat_geodesic_on_sphere_is_r_times_angle(sphere):
    V, F = sphere(4, R)
    ref = _great_circle(V, 0)
    d = masks.geodesic_distance(V, F, 0, method="heat")
    far = ref > 1.0
    rel = np.abs(d[far] - ref[far]) / ref[far]
    assert np.median(rel) < 0.015 and rel.max() < 0.03, (np.median(rel), rel.max())
    assert np.max(np.abs(d - ref)) < _mean_edge(V, F)


def test_heat_geodesics_close_to_exact_with_several_sources(sphere):
    V, F = sphere(4, R)
    src = [3, 100, 2000]
    heat = masks.geodesic_distance(V, F, src, method="heat")
    exact = masks.geodesic_distance(V, F, src, method="exact")
    assert np.all(heat[src] == 0) and np.all(exact[src] == 0)
    sel = exact > 1.0
    assert np.max(np.abs(heat[sel] - exact[sel]) / exact[sel]) < 0.03
    assert np.max(np.abs(heat - exact)) < _mean_edge(V, F)
    # distance to a set = min over the set
    singles = [masks.geodesic_distance(V, F, s, method="exact") for s in src]
    np.testing.assert_allclose(exact, np.min(singles, axis=0), atol=1e-9)


def test_geodesic_distance_is_inf_on_other_components(sphere):
    V, F = sphere(3, R)
    V2 = np.concatenate([V, V + [10.0, 0, 0]])
    F2 = np.concatenate([F, F + V.shape[0]])
    for method in ("heat", "exact"):
        d = masks.geodesic_distance(V2, F2, 0, method=method)
        assert np.all(np.isinf(d[V.shape[0]:]))
        assert np.all(np.isfinite(d[: V.shape[0]]))


def test_precomputed_geodesic_distance_matches_exact_and_sphere(sphere):
    import igl
    V, F = sphere(3)
    heat = masks.GeodesicDistance(V, F, "heat")(0)
    exact = igl.exact_geodesic(V, F, VS=np.array([0]), VT=np.arange(len(V)))
    great_circle = np.arccos(np.clip(V @ V[0], -1, 1))         # unit sphere, analytic
    assert np.abs(exact - great_circle).max() < 0.02
    assert np.abs(heat - exact).max() < 0.1 * np.pi
    r = 0.8
    ball_heat, ball_exact = masks.falloff_weights(heat, r), masks.falloff_weights(exact, r)
    assert np.mean(ball_heat != ball_exact) < 0.05
    assert np.allclose(masks.GeodesicDistance(V, F, "exact")(0), exact)
    # the cached, precomputed field is the library's geodesic distance
    assert np.allclose(heat, masks.geodesic_distance(V, F, 0, method="heat"))


def test_falloff_profiles_are_monotone_and_bounded():
    d = np.linspace(0, 5, 501)
    for profile in ("smoothstep", "linear", "cosine"):
        w = masks.falloff_weights(d, 1.0, 2.0, profile)
        assert np.all(np.diff(w) <= 1e-15)
        np.testing.assert_array_equal(w[d <= 1.0], 1.0)
        np.testing.assert_array_equal(w[d >= 3.0], 0.0)
        np.testing.assert_allclose(masks.falloff_weights(np.array([2.0]), 1.0, 2.0, profile), [0.5])
    np.testing.assert_array_equal(masks.falloff_weights(d, 1.0), (d <= 1.0).astype(float))


def test_geodesic_ball_mask(sphere):
    V, F = sphere(4, R)
    d = _great_circle(V, 0)
    rho = 1.2
    soft = masks.geodesic_ball_mask(V, F, 0, radius=rho, falloff=1.0, method="exact")
    assert soft.shape == (F.shape[0],) and soft.min() >= 0 and soft.max() <= 1
    assert 0 < np.sum((soft > 0) & (soft < 1))
    # monotone: faces sorted by the distance of their centroid from the centre never gain weight
    # by more than the mesh resolution allows (compare against face distance bins)
    dface = d[F].mean(axis=1)
    order = np.argsort(dface)
    bins = np.array_split(order, 20)
    means = [soft[b].mean() for b in bins]
    assert np.all(np.diff(means) <= 1e-12)
    # binary ball with rule "min": exactly the faces whose three vertices are within the radius
    dist = masks.geodesic_distance(V, F, 0, method="exact")
    hard = masks.geodesic_ball_mask(V, F, 0, radius=rho, method="exact", rule="min")
    np.testing.assert_array_equal(hard, np.all(dist[F] <= rho, axis=1).astype(float))
    exact = masks.GeodesicDistance(V, F, "exact")           # a precomputed distance gives the same ball
    np.testing.assert_array_equal(masks.geodesic_ball_mask(V, F, 0, radius=rho, method=exact, rule="min"), hard)
    with pytest.raises(ValueError, match="another mesh"):
        masks.geodesic_ball_mask(2 * V, F, 0, radius=rho, method=exact)
    # area of the ball against the spherical cap 2 pi R^2 (1 - cos(rho / R)): the "min" and
    # "max" rules bracket it, "mean" is within a few %
    A = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    cap = 2 * np.pi * R**2 * (1 - np.cos(rho / R))
    for method, tol in (("exact", 0.03), ("heat", 0.08)):
        area = {rule: A @ masks.geodesic_ball_mask(V, F, 0, radius=rho, method=method, rule=rule)
                for rule in ("min", "mean", "max")}
        assert area["min"] < area["mean"] < area["max"]
        assert abs(area["mean"] - cap) / cap < tol, (method, area["mean"] / cap)
    assert area["min"] < cap < area["max"]


@pytest.mark.parametrize("radius, falloff, pattern", [(0.0, 0.0, "radius"), (-1.0, 0.0, "radius"), (1.0, -0.5, "falloff")])
def test_geodesic_ball_bad_parameters(sphere, radius, falloff, pattern):
    V, F = sphere(3, R)
    with pytest.raises(ValueError, match=pattern):
        masks.geodesic_ball_mask(V, F, 0, radius=radius, falloff=falloff)


def test_geodesic_bad_sources(sphere):
    V, F = sphere(3, R)
    with pytest.raises(ValueError, match="sources must lie"):
        masks.geodesic_distance(V, F, [V.shape[0]])
    with pytest.raises(ValueError, match="method"):
        masks.geodesic_distance(V, F, 0, method="dijkstra")


def test_load_mask(tmp_path, sphere):
    V, F = sphere(3, R)
    n, m = V.shape[0], F.shape[0]
    face = np.linspace(0, 1, m)
    np.save(tmp_path / "face.npy", face)
    np.testing.assert_array_equal(masks.load_mask(tmp_path / "face.npy", F, n), face)
    vert = (V[:, 2] > 0).astype(np.float32)
    np.save(tmp_path / "vert.npy", vert)
    np.testing.assert_allclose(masks.load_mask(tmp_path / "vert.npy", F, n), vert[F].mean(axis=1))
    np.save(tmp_path / "short.npy", np.ones(m - 1))
    with pytest.raises(ValueError, match=f"{m - 1} values; the source mesh has {m} faces and {n} vertices"):
        masks.load_mask(tmp_path / "short.npy", F, n)
    np.savez(tmp_path / "arch.npz", a=face)
    with pytest.raises(ValueError, match="not one array|not a plain"):
        masks.load_mask(tmp_path / "arch.npz", F, n)
    with pytest.raises(FileNotFoundError):
        masks.load_mask(tmp_path / "missing.npy", F, n)
