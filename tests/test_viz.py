"""Tests of pandas_nb.viz: colours by shape, in-place buffer updates, camera fit, masks, static
renderer, linked cameras and the widgets' kernel-side logic (no browser needed)."""
import io

import numpy as np
import pytest

from pandas_nb import masks
from pandas_nb.masks import vertex_mask_from_parts
from pandas_nb.viz import CodeExplorer, InterpolationPlayer, MaskEditor, PoseMixer, pca, plot, plot_row, render, render_row
from pandas_nb.viz.camera import fit_camera, project
from pandas_nb.viz.colors import resolve_colors, scalars_to_rgb


# ---------------------------------------------------------------------------- colours
def test_colors_by_shape(sphere):
    V, F = sphere()
    n, m = len(V), len(F)
    one = resolve_colors("red", n, m)
    assert one.on == "vertices" and one.rgb.shape == (n, 3) and np.allclose(one.rgb, [1, 0, 0])
    assert np.allclose(resolve_colors((0.0, 0.5, 1.0), n, m).rgb, [0, 0.5, 1])
    per_v = np.random.default_rng(0).random((n, 3))
    got = resolve_colors(per_v, n, m)
    assert got.on == "vertices" and np.allclose(got.rgb, per_v, atol=1e-7)
    per_f = np.random.default_rng(1).random((m, 3))
    got = resolve_colors(per_f, n, m)
    assert got.on == "faces" and np.allclose(got.rgb, per_f, atol=1e-7)
    s = V[:, 2]
    got = resolve_colors(s, n, m, cmap="viridis")
    import matplotlib
    ref = matplotlib.colormaps["viridis"]((s - s.min()) / (s.max() - s.min()))[:, :3]
    assert got.on == "vertices" and np.allclose(got.rgb, ref, atol=1e-6)
    got = resolve_colors(np.arange(m, dtype=float), n, m)
    assert got.on == "faces" and np.allclose(got.rgb[0], matplotlib.colormaps["viridis"](0.0)[:3])


def test_colors_errors(sphere):
    V, F = sphere()
    n, m = len(V), len(F)
    with pytest.raises(ValueError, match="does not match"):
        resolve_colors(np.zeros(n + 1), n, m)
    with pytest.raises(ValueError, match="fits neither"):
        resolve_colors(np.zeros((n, 5)), n, m)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        resolve_colors(np.full((n, 3), 2.0), n, m)
    with pytest.raises(ValueError, match="colour matplotlib knows"):
        resolve_colors("notacolour", n, m)
    with pytest.raises(ValueError, match="NaN"):
        scalars_to_rgb(np.array([0.0, np.nan]))
    with pytest.raises(ValueError, match="does not match"):
        plot(V, F, np.zeros(7))


# ---------------------------------------------------------------------------- viewer
def test_update_rewrites_same_buffer(sphere):
    V, F = sphere()
    v = plot(V, F, V[:, 0])
    pos, col = v.position_attribute, v.color_attribute
    assert v.geometry.attributes["index"].array.shape == (3 * len(F),)
    X = V * [1.0, 2.0, 0.5] + 0.1
    v.update(vertices=X)
    assert v.position_attribute is pos
    assert v.position_attribute.array.dtype == np.float32
    assert np.allclose(v.position_attribute.array, X, atol=1e-6)
    v.update(colors=np.ones((len(V), 3)) * 0.25)
    assert v.color_attribute is col and np.allclose(col.array, 0.25)
    with pytest.raises(ValueError, match="shape"):
        v.update(vertices=X[:-1])
    with pytest.raises(ValueError, match="does not match"):
        v.update(colors=np.zeros((len(F), 3)))     # the viewer colours vertices


def test_per_face_viewer_unrolls(sphere):
    V, F = sphere()
    rgb = np.random.default_rng(2).random((len(F), 3))
    v = plot(V, F, rgb, flat=False)
    assert v.colors_on == "faces" and "index" not in v.geometry.attributes
    assert np.allclose(v.position_attribute.array, V[F].reshape(-1, 3), atol=1e-6)
    assert np.allclose(v.color_attribute.array[3:6], rgb[1], atol=1e-6)
    normal = v.geometry.attributes["normal"]
    v.update(vertices=2 * V)
    assert v.geometry.attributes["normal"] is normal
    assert np.allclose(v.position_attribute.array, 2 * V[F].reshape(-1, 3), atol=1e-5)
    import igl
    ref = igl.per_vertex_normals(V, F, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_AREA)
    assert np.allclose(normal.array, ref[F].reshape(-1, 3), atol=1e-5)
    assert np.allclose(normal.array, V[F].reshape(-1, 3), atol=0.1)       # unit sphere: ~positions


def test_camera_sees_bounding_box(sphere):
    V, F = sphere()
    V = V * [3.0, 1.0, 0.5] + [10.0, -2.0, 4.0]
    for aspect in (0.5, 1.0, 2.0):
        for elev, azim in [(0, 0), (15, 30), (80, -120)]:
            cam = fit_camera(V, fov=30, aspect=aspect, elev=elev, azim=azim)
            ndc = project(V, cam)                 # every vertex in the picture and clip range
            assert np.all(np.abs(ndc[:, :2]) <= 1.0) and np.all(ndc[:, 2] > cam.near)
            assert np.all(ndc[:, 2] < cam.far)
            # looking at the bounding-box centre, and the object is not tiny
            assert np.allclose(project(cam.target[None], cam)[0, :2], 0, atol=1e-12)
            assert max(np.ptp(ndc[:, 0]), np.ptp(ndc[:, 1])) > 0.5
    v = plot(V, F)
    # the scene is shifted so that the bounding-box centre is the origin the controls orbit around
    # (three.js' OrbitControls turns the camera to the origin when it is created)
    centre = 0.5 * (V.min(0) + V.max(0))
    assert np.allclose(v.controls.target, 0) and np.allclose(v.offset, centre)
    assert np.allclose(v.mesh.position, -centre) and np.allclose(v.wire.position, -centre)
    # the pythreejs camera looks at the target: its local -z axis, rotated, points there
    from scipy.spatial.transform import Rotation
    fwd = Rotation.from_quat(v.camera.quaternion).apply([0.0, 0.0, -1.0])
    to_target = np.asarray(v.controls.target) - np.asarray(v.camera.position)
    assert np.allclose(fwd, to_target / np.linalg.norm(to_target), atol=1e-9)
    assert np.allclose(Rotation.from_quat(v.camera.quaternion).apply([0.0, 1.0, 0.0]) @ [0, 0, 1], 0,
                       atol=0.5)


def test_linked_cameras_share_camera(sphere):
    V, F = sphere()
    row = plot_row([(V, F), (V + [3, 0, 0], F), (2 * V, F)], titles=["a", "b", "c"])
    cams = {id(v.renderer.camera) for v in row.viewers}
    assert len(cams) == 1 and row.viewers[0].renderer.camera is row.camera
    assert all(np.allclose(v.controls.target, row.viewers[0].controls.target) for v in row.viewers)
    assert all(np.allclose(v.mesh.position, row.viewers[0].mesh.position) for v in row.viewers)
    cam = row.camera._pandas_fit
    allV = np.concatenate([V, V + [3, 0, 0], 2 * V])
    assert np.all(np.abs(project(allV, cam)[:, :2]) <= 1.0)
    unlinked = plot_row([(V, F), (V, F)], link_cameras=False)
    assert unlinked[0].camera is not unlinked[1].camera
    row.wireframe_box.value = True
    assert all(v.wire.visible for v in row.viewers)


# ---------------------------------------------------------------------------- masks
def test_part_mask():
    labels = np.array([0, 0, 1, 2, 1])
    assert vertex_mask_from_parts(labels, [1]).tolist() == [0, 0, 1, 0, 1]
    assert vertex_mask_from_parts(labels, [0, 2]).tolist() == [1, 1, 0, 1, 0]
    F = np.array([[0, 1, 2], [2, 3, 4]])
    assert np.allclose(masks.vertex_to_face_mask(F, vertex_mask_from_parts(labels, [1])),
                       masks.mask_from_parts(F, labels, [1]))
    with pytest.raises(ValueError, match="integer"):
        vertex_mask_from_parts(labels.astype(float), [1])


def test_mask_editor_maths_and_save(tmp_path, sphere):
    V, F = sphere(3)
    labels = (V[:, 1] > 0.3).astype(np.int64) + (V[:, 1] > 0.7)
    ed = MaskEditor(V, F, labels, ["low", "mid", "top"], radius=0.5, falloff=0.0)
    assert ed.mask_vertices.shape == (len(V),) and ed.mask_vertices.max() == 0
    seen = []
    ed.on_change(lambda e: seen.append(e.mask_faces.mean()))
    ed.part_boxes[2].value = True
    assert np.array_equal(ed.mask_vertices, (labels == 2).astype(float))
    assert np.allclose(ed.mask_faces, masks.mask_from_parts(F, labels, "top", ["low", "mid", "top"]))
    ed.select_parts([])
    ed.set_center(5)
    ref = (ed.geodesic(5) <= 0.5).astype(float)
    assert np.array_equal(ed.mask_vertices, ref)
    assert np.allclose(ed.mask_faces, ref[F].mean(1))
    assert np.allclose(ed.mask_faces, masks.geodesic_ball_mask(V, F, 5, 0.5))
    n_binary = ed.mask_vertices.sum()
    ed.falloff_slider.value = 0.3
    assert ed.mask_vertices.sum() > n_binary and ed.mask_vertices.max() == 1.0
    assert np.allclose(ed.mask_faces, masks.geodesic_ball_mask(V, F, 5, 0.5, falloff=0.3))
    # falloff is monotone: along increasing distance the mask never increases
    order = np.argsort(ed.geodesic(5))
    assert np.all(np.diff(ed.mask_vertices[order]) <= 1e-15)
    assert len(seen) >= 3
    # shown as colour: masked vertices are red-ish
    rgb = ed.viewer.color_attribute.array
    assert rgb[5, 0] > 0.8 and rgb[5, 1] < 0.3
    path = ed.save(tmp_path / "mask.npy")
    loaded = np.load(path)
    assert loaded.shape == (len(F),) and loaded.dtype == np.float32
    assert np.allclose(loaded, ed.mask_faces, atol=1e-7)
    assert np.allclose(masks.load_mask(path, F, len(V)), ed.mask_faces, atol=1e-7)   # what the CLI reads
    with pytest.raises(ValueError, match=".npy"):
        ed.save(tmp_path / "mask.txt")
    with pytest.raises(ValueError, match="unknown part"):
        ed.select_parts(["nose"])


def test_mask_editor_pick_sets_nearest_corner(sphere):
    V, F = sphere()
    V = V + [5.0, -3.0, 2.0]
    ed = MaskEditor(V, F)
    face = 7
    p = 0.8 * V[F[face, 1]] + 0.1 * V[F[face, 0]] + 0.1 * V[F[face, 2]]
    ed.picker.faceIndex = face
    ed.picker.point = (p - ed.viewer.offset).tolist()        # the picker reports scene coordinates
    assert ed.center == F[face, 1] and ed.mask_vertices[F[face, 1]] == 1.0


# ---------------------------------------------------------------------------- widgets
def test_player_frames_and_decoder(sphere):
    V, F = sphere()
    K = 5
    frames = np.stack([V * (1 + t) for t in np.linspace(0, 1, K)])
    p = InterpolationPlayer(V, F, frames=frames)
    p.t_slider.value = 0.5
    assert p.play.value == 2
    assert np.allclose(p.viewer.position_attribute.array, frames[2], atol=1e-6)
    p.play.value = 4
    assert np.isclose(p.t_slider.value, 1.0)
    assert np.allclose(p.viewer.position_attribute.array, frames[4], atol=1e-6)

    calls = []

    def decode(t):
        calls.append(t)
        return V * (1 + t)

    q = InterpolationPlayer(V, F, decode=decode, n_steps=11, lookahead=2)
    q.t_slider.value = 0.3
    assert np.allclose(q.viewer.position_attribute.array, V * 1.3, atol=1e-6)
    # decoded ahead in the playing direction: frames 4 and 5 are queued or done
    for fut in list(q._futures.values()):
        fut.result(timeout=10)
    assert {4, 5} <= set(q._cache) | set(q._futures)
    assert np.isclose(q.t_slider.value, 0.3) and q.play.value == 3
    q.precompute(progress=False)
    assert q.n_cached == 11 and len(calls) == len(set(calls)) == 11   # each t decoded once
    q.close()
    with pytest.raises(ValueError, match="exactly one"):
        InterpolationPlayer(V, F)
    with pytest.raises(ValueError, match="returned shape"):
        InterpolationPlayer(V, F, decode=lambda t: V[:-1], lookahead=0)


def test_player_saved_picture_is_a_filmstrip(sphere):
    import base64

    V, F = sphere()
    seen = []

    def decode(t):
        seen.append(round(t, 6))
        return V * (1 + t)

    p = InterpolationPlayer(V, F, decode=decode, n_steps=21, lookahead=0, titles=("S", "learned", "T"))
    assert sorted(set(seen)) == [0.0, 1.0]                 # the first frame and the target view
    bundle = p._repr_mimebundle_()
    assert "application/vnd.jupyter.widget-view+json" in bundle
    assert sorted(set(seen)) == [0.0, 0.25, 0.5, 0.75, 1.0]  # the picture decoded the frames in between
    strip = _png_pixels(base64.b64decode(bundle["image/png"]))
    one = _png_pixels(render(V, F, size=(2.6, 2.6)))
    assert strip.shape[1] == pytest.approx(5 * one.shape[1], abs=5)   # five panels, not source | t=0 | target
    assert p.filmstrip_indices(3).tolist() == [0, 10, 20]
    # a target given apart from the frames gets a panel of its own after the strip
    q = InterpolationPlayer(V, F, decode=decode, n_steps=11, lookahead=0, target=2 * V, static_frames=3)
    assert _png_pixels(q.filmstrip()).shape[1] == pytest.approx(4 * one.shape[1], abs=5)
    with pytest.raises(ValueError, match="static_frames"):
        InterpolationPlayer(V, F, decode=decode, static_frames=1)


def test_player_refresh_follows_a_changed_decoder(sphere):
    V, F = sphere()
    state = {"scale": 1.0}
    p = InterpolationPlayer(V, F, decode=lambda t: V * (1 + state["scale"] * t), n_steps=5, lookahead=2)
    p.t_slider.value = 0.5
    assert np.allclose(p.viewer.position_attribute.array, V * 1.5, atol=1e-6)
    state["scale"] = 2.0
    p.refresh()
    assert np.allclose(p.viewer.position_attribute.array, V * 2.0, atol=1e-6)
    assert np.allclose(p.row[2].position_attribute.array, V * 3.0, atol=1e-6)   # the decoded target too
    assert np.allclose(p.frame(4), V * 3.0)
    p.close()


def test_mask_editor_drives_an_interpolator_and_its_player(sphere):
    V, F = sphere()

    class Masked:                      # what the editor needs of an Interpolator: a settable mask
        mask = None

        def frame(self, t):
            w = np.zeros(len(V))
            np.maximum.at(w, F.ravel(), np.repeat(self.mask, 3))
            return V * (1 + t * w[:, None])

    ip = Masked()
    ed = MaskEditor(V, F, center=0, radius=0.3)
    ed.drive(ip)
    assert np.array_equal(ip.mask, ed.mask_faces)
    player = InterpolationPlayer(V, F, decode=ip.frame, n_steps=3, lookahead=0)
    ed.drive(ip, player)
    player.t_slider.value = 1.0
    before = player.viewer.position_attribute.array.copy()
    ed.set_center(len(V) - 1)
    assert np.array_equal(ip.mask, ed.mask_faces)
    assert not np.allclose(player.viewer.position_attribute.array, before)
    assert np.allclose(player.viewer.position_attribute.array, ip.frame(1.0), atol=1e-6)
    with pytest.raises(ValueError, match="no 'mask'"):
        ed.drive(object())


def test_pose_mixer_calls_mix(sphere):
    V, F = sphere()
    seen = []

    def mix(assignment):
        seen.append(dict(assignment))
        s = 1.0 + 0.5 * (assignment["top"] == "big") + 0.25 * (assignment["bottom"] == "big")
        return V * s

    pm = PoseMixer(V, F, mix, regions=["top", "bottom"], targets=["big", "small"])
    assert seen[-1] == {"top": None, "bottom": None}
    pm.dropdowns["top"].value = "big"
    assert seen[-1] == {"top": "big", "bottom": None}
    assert np.allclose(pm.viewer.position_attribute.array, 1.5 * V, atol=1e-6)
    pm.set(bottom="big", top=None)
    assert np.allclose(pm.vertices, 1.25 * V)
    with pytest.raises(ValueError, match="unknown region"):
        pm.set(nose="big")


def test_pca_and_code_explorer(sphere):
    V, F = sphere()
    rng = np.random.default_rng(3)
    true_dirs = np.linalg.qr(rng.normal(size=(6, 2)))[0].T      # (2, 6) orthonormal
    Z = 4.0 + (rng.normal(size=(400, 2)) * [3.0, 1.0]) @ true_dirs
    mean, D, sd = pca(Z, 2)
    assert np.allclose(np.abs(D @ true_dirs.T), np.eye(2), atol=0.05)
    assert np.allclose(sd, [3.0, 1.0], rtol=0.15) and np.allclose(D @ D.T, np.eye(2))
    basis = rng.normal(size=(6, len(V), 3)) * 0.01
    decode = lambda z: V + np.tensordot(z - mean, basis, axes=1)
    ex = CodeExplorer(V, F, decode, mean, D, sd)
    assert np.allclose(ex.vertices, V)
    ex.sliders[0].value = 2.0
    assert np.allclose(ex.code, mean + 2.0 * sd[0] * D[0])
    assert np.allclose(ex.viewer.position_attribute.array, decode(ex.code), atol=1e-6)
    ex.set(np.zeros(2))
    assert np.allclose(ex.code, mean)


def test_fallback_png_in_bundle(sphere):
    V, F = sphere()
    bundle = plot(V, F)._repr_mimebundle_()
    assert "application/vnd.jupyter.widget-view+json" in bundle and "image/png" in bundle
    assert "image/png" not in plot(V, F, static_fallback=False)._repr_mimebundle_()


# ---------------------------------------------------------------------------- static
def _png_pixels(png):
    import matplotlib.image as mpimg
    return mpimg.imread(io.BytesIO(png), format="png")[..., :3]


def test_static_render_draws(sphere):
    V, F = sphere()
    png = render(V, F, V[:, 1], size=(2, 2), dpi=50)
    img = _png_pixels(png)
    assert img.shape == (100, 100, 3)
    drawn = np.any(np.abs(img - 1.0) > 0.02, axis=2)
    # a sphere filling ~the frame (4% padding): disc of radius ~0.46 * 100 px
    assert 0.45 < drawn.mean() < 0.8
    assert not drawn[0, 0] and drawn[50, 50]
    row = _png_pixels(render_row([(V, F), (V, F, "red")], titles=["a", "b"], size=(2, 2), dpi=50))
    assert row.shape == (100, 200, 3)
    right = row[:, 100:]
    assert np.mean((right[..., 0] > 0.3) & (right[..., 1] < 0.1)) > 0.3      # red disc


def test_static_shading_follows_light(sphere):
    from pandas_nb.viz.static import shade
    V, F = sphere()
    rgb = np.ones((len(V), 3))
    c = shade(V, F, rgb, "vertices", elev=0, azim=0, light=(0, 0, 1), ambient=0.0, diffuse=1.0)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.allclose(c[:, 0], np.abs(n[:, 2]))


def test_static_point_cloud_draws_where_the_points_project(sphere):
    from pandas_nb.viz.static import draw_points

    V, F = sphere(4)
    img = _png_pixels(render_row([(V, None, "blue"), (V[V[:, 0] > 0.5], None)], titles=["cloud", "cap"],
                                 size=(2, 2), dpi=50, point_size=30.0))
    assert img.shape == (100, 200, 3)
    left, right = img[:, :100], img[:, 100:]
    blue = (left[..., 2] > 0.3) & (left[..., 0] < 0.2) & (left[..., 1] < 0.2)
    assert 0.3 < blue.mean() < 0.8 and not blue[0, 0]        # the dense cloud covers the sphere's disc
    drawn = np.any(np.abs(right - 1.0) > 0.02, axis=2)
    assert 0.02 < drawn.mean() < blue.mean()                 # the cap is a smaller, single patch
    near, far = (np.array([[0.0, 0.0, z]]) for z in (1.0, -1.0))
    from matplotlib.figure import Figure

    ax = Figure().add_subplot(1, 1, 1)
    coll = draw_points(ax, np.vstack([far, near]), "white", elev=0, azim=0, depth_shading=0.5)
    shaded = coll.get_facecolors()[:, :3]
    assert np.allclose(shaded[0], 0.5) and np.allclose(shaded[1], 1.0)      # far first, darkened
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        draw_points(ax, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="depth_shading"):
        draw_points(ax, V, depth_shading=1.0)


def test_plot_curves_draws_both_panels_and_checks_input():
    import io

    from matplotlib.image import imread

    from pandas_nb.viz.static import plot_curves

    curves = {"step": list(range(50)), "loss": list(np.exp(-np.arange(50) / 10.0)),
              "val_step": [10, 30, 49], "val_rms_over_diag": [0.05, 0.02, 0.01]}
    img = imread(io.BytesIO(plot_curves(curves)))[..., :3]
    one = imread(io.BytesIO(plot_curves({"step": curves["step"], "loss": curves["loss"]})))[..., :3]
    drawn = (np.abs(img - 1.0).sum(-1) > 0.1).mean()
    assert 0.02 < drawn < 0.6
    # the validation curve (matplotlib's orange) is drawn in the right half, and only with val data
    orange = lambda x: (x[..., 0] > 0.9) & (np.abs(x[..., 1] - 0.5) < 0.1) & (x[..., 2] < 0.2)  # noqa: E731
    half = img.shape[1] // 2
    assert orange(img[:, half:]).sum() > 50 and orange(img[:, :half]).sum() == 0
    assert orange(one).sum() == 0
    with pytest.raises(ValueError, match="need a 'loss' entry"):
        plot_curves({"step": [0]})
    with pytest.raises(ValueError, match="equal length"):
        plot_curves({"step": [0, 1], "loss": [1.0]})


def test_quaternion_from_matrix_matches_scipy():
    from scipy.spatial.transform import Rotation

    from pandas_nb.viz.camera import quaternion_from_matrix

    R = Rotation.random(500, random_state=3)
    mats = np.concatenate([R.as_matrix(), [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]),
                                            np.diag([-1.0, -1, 1])]])
    ours = np.array([quaternion_from_matrix(M) for M in mats])
    ref = Rotation.from_matrix(mats).as_quat()
    assert np.allclose(np.abs(np.sum(ours * ref, axis=1)), 1.0, atol=1e-12)    # same rotation (q ~ -q)
    assert np.all(ours[:, 3] >= 0) and np.allclose(np.linalg.norm(ours, axis=1), 1.0)
    with pytest.raises(ValueError, match="3, 3"):
        quaternion_from_matrix(np.eye(4))


def test_mask_editor_loaded_mask_joins_the_union(sphere):
    V, F = sphere()
    ed = MaskEditor(V, F, center=0, radius=0.4)
    painted, painted_vertices = ed.mask_faces.copy(), ed.mask_vertices.copy()
    loaded = np.zeros(len(F))
    loaded[100:140] = 0.5
    ed.load_mask(loaded, name="saved.npy")
    assert ed.loaded_box.value and ed.loaded_box.description == "saved.npy" and ed.loaded_box.layout.display is None
    assert np.array_equal(ed.mask_faces, np.maximum(painted, loaded))       # exact on the faces
    shown = np.zeros(len(V))
    for j in range(100, 140):
        shown[F[j]] = np.maximum(shown[F[j]], 0.5)
    assert np.array_equal(ed.mask_vertices, np.maximum(painted_vertices, shown))  # a vertex shows its largest face
    ed.loaded_box.value = False
    assert np.array_equal(ed.mask_faces, painted)
    ed.load_mask(np.ones(len(V)))                                              # per vertex: all faces 1
    assert np.all(ed.mask_faces == 1.0)
    with pytest.raises(ValueError, match="faces"):
        ed.load_mask(np.ones(len(F) + 1))


def test_render_fields_colorbars_titles_and_checks(sphere):
    from pandas_nb.viz.static import render_fields

    V, F = sphere()
    one = _png_pixels(render_fields([(V, F, V[:, 0])], titles=["x"], size=(2, 2), dpi=50))
    # a colorbar under the mesh: a strip of many colours in the lower part of the picture
    lower = one[int(0.8 * one.shape[0]):]
    assert len(np.unique((lower * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 20
    grid = _png_pixels(render_fields([(V, F, V[:, k]) for k in range(3)] + [(V, F, V[F].mean(1)[:, 0])],
                                     titles=list("abcd"), ncols=2, symmetric=True, cmap="RdBu_r",
                                     size=(2, 2), dpi=50))
    # two columns and two rows of panels (the picture is cropped to its content, so not exactly)
    assert grid.shape[1] == pytest.approx(2 * one.shape[1], rel=0.1)
    assert grid.shape[0] == pytest.approx(2 * one.shape[0], rel=0.1)
    # one range for all panels: the first panel's colours depend on the second panel's values
    def left_panel(scale, shared):
        img = _png_pixels(render_fields([(V, F, V[:, 0]), (V, F, scale * V[:, 0])], shared=shared,
                                        label="x", size=(2, 2), dpi=50))
        return img[: int(0.7 * img.shape[0]), : img.shape[1] // 2]
    assert np.abs(left_panel(2.0, True) - left_panel(3.0, True)).max() > 0.03
    np.testing.assert_array_equal(left_panel(2.0, False), left_panel(3.0, False))
    with pytest.raises(ValueError, match="values must be"):
        render_fields([(V, F, np.zeros((len(V), 3)))])
    with pytest.raises(ValueError, match="titles"):
        render_fields([(V, F, V[:, 0])], titles=["a", "b"])
    with pytest.raises(ValueError, match="does not match"):
        render_fields([(V, F, np.zeros(5))])


def test_plot_lines_and_bars_draw_and_check_input():
    from matplotlib.image import imread

    from pandas_nb.viz.static import plot_bars, plot_lines

    x = np.linspace(0, 1, 20)
    img = imread(io.BytesIO(plot_lines({"a": (x, x**2), "b": (x, x, "o")}, xlabel="t", title="curves")))
    assert 0.01 < (np.abs(img[..., :3] - 1.0).sum(-1) > 0.1).mean() < 0.5
    bars = imread(io.BytesIO(plot_bars({"mean": 0.04, "max": 0.05, "spectral": 0.2}, title="ratio")))
    grouped = imread(io.BytesIO(plot_bars({"1000 faces": {"a": 1.0, "b": 2.0}, "3000 faces": {"a": 1.5, "b": 0.5}},
                                          log=True)))
    for im in (bars, grouped):
        assert 0.01 < (np.abs(im[..., :3] - 1.0).sum(-1) > 0.1).mean() < 0.6
    # legend="outside": the legend goes to the right of the axes, so the last columns hold its text
    # and patches (some ink) but no bar (much less ink than the bars there with the legend inside)
    many = {g: {f"method {k}": 1.0 + k for k in range(6)} for g in ("a", "b")}
    inside, outside = (imread(io.BytesIO(plot_bars(many, legend=where))) for where in ("best", "outside"))
    assert inside.shape == outside.shape
    right = lambda im: (np.abs(im[:, -im.shape[1] // 6:, :3] - 1.0).sum(-1) > 0.1).mean()  # noqa: E731
    assert 0.005 < right(outside) < 0.5 * right(inside)
    with pytest.raises(ValueError, match="one length"):
        plot_lines({"a": (x, x[:-1])})
    with pytest.raises(ValueError, match="at least one"):
        plot_lines({})
    with pytest.raises(ValueError, match="same labels|labels"):
        plot_bars({"g1": {"a": 1.0}, "g2": {"b": 1.0}})
    with pytest.raises(ValueError, match="positive"):
        plot_bars({"a": 0.0}, log=True)


def test_saved_pictures_of_widgets_are_titled(sphere, monkeypatch):
    import base64

    import pandas_nb.viz.viewer as viewer

    V, F = sphere()
    untitled = _png_pixels(base64.b64decode(plot(V, F)._repr_mimebundle_()["image/png"]))
    titled = _png_pixels(base64.b64decode(plot(V, F, title="a sphere")._repr_mimebundle_()["image/png"]))
    again = _png_pixels(base64.b64decode(plot(V, F)._repr_mimebundle_()["image/png"]))
    top = slice(0, titled.shape[0] // 10)                      # the title's band
    assert untitled.shape == titled.shape and np.array_equal(untitled, again)
    assert np.abs(titled[top] - untitled[top]).max() > 0.5     # dark text where the untitled picture has none
    seen = []
    real = viewer.render_row
    monkeypatch.setattr(viewer, "render_row", lambda *a, **k: seen.append(k["titles"]) or real(*a, **k))
    MaskEditor(V, F, center=0, radius=0.3)._repr_mimebundle_()
    PoseMixer(V, F, lambda a: V, regions=["top"], targets=["big"])._repr_mimebundle_()
    CodeExplorer(V, F, lambda z: V, np.zeros(2), np.eye(2), np.ones(2), title="PC walk")._repr_mimebundle_()
    assert seen == [["painted mask (red: M = 1)"], ["mixed pose"], ["PC walk"]]


def test_options_as_keywords_or_groups(sphere):
    from pandas_nb.viz.options import CameraOptions, Panel, Shading

    V, F = sphere()
    v = plot(V, F, shading=Shading(wireframe=True), panel=Panel(width=200, height=100, title="t"))
    assert v.wire.visible and v.renderer.width == 200 and v.renderer.height == 100 and v.title == "t"
    assert not plot(V, F, shading=Shading(wireframe=True), wireframe=False).wire.visible   # a keyword overrides
    a = plot(V, F, elev=40.0, azim=-20.0)
    b = plot(V, F, view=CameraOptions(elev=40.0, azim=-20.0))
    assert np.allclose(a.camera.position, b.camera.position) and a.view.elev == 40.0
    assert render(V, F, elev=40.0, size=(2, 2), dpi=40) == render(V, F, view=CameraOptions(elev=40.0), size=(2, 2), dpi=40)
    with pytest.raises(TypeError, match="wirefram"):
        plot(V, F, wirefram=True)
    with pytest.raises(TypeError, match="shading must be a Shading"):
        plot(V, F, shading={"wireframe": True})
    with pytest.raises(TypeError, match="width"):
        render(V, F, width=300)              # a widget option is no option of a picture
