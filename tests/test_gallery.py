"""The shipped target galleries of the demo: format, contents against data_synth, errors."""
from __future__ import annotations

import io

import numpy as np
import pytest

from pandas_nb.gallery import GALLERY_DIR, Gallery, demo_models, gallery_names, load_gallery, save_gallery
from tools.make_galleries import RECIPES, build_gallery


def test_shipped_galleries_are_small_and_consistent():
    assert {"hand", "body", "face"} <= set(gallery_names())
    for name in gallery_names():
        assert (GALLERY_DIR / f"{name}.npz").stat().st_size < 1024 * 1024
        g = load_gallery(name)
        n, m = len(g.V), len(g.F)
        assert 4 <= len(g.target_names) <= 6 and g.displacements.shape == (len(g.target_names), n, 3)
        assert g.regions.shape == (len(g.region_names), m) and g.regions.min() >= 0 and g.regions.max() <= 1
        assert all(g.regions[i].max() == 1.0 for i in range(len(g.region_names)))     # each region has faces
        for t, png in zip(g.target_names, g.thumbnails):
            assert png[:8] == b"\x89PNG\r\n\x1a\n"
            assert np.linalg.norm(g.target(t) - g.V, axis=1).max() > 1e-3 * g.diagonal   # a real pose
        c, radius, falloff = g.ball
        assert g.labels[c] == g.part_names.index(RECIPES[name]["ball"][0]) and radius > 0 and falloff >= 0


@pytest.mark.slow
@pytest.mark.parametrize("family", ["hand", "face"])
def test_shipped_gallery_is_what_the_recipe_builds(family):
    import data_synth

    built = build_gallery(family)
    shipped = load_gallery(family)
    assert np.array_equal(shipped.V, built.V) and np.array_equal(shipped.F, built.F)
    assert np.array_equal(shipped.labels, built.labels) and shipped.part_names == built.part_names
    assert shipped.target_names == built.target_names == RECIPES[family]["targets"]
    assert np.array_equal(shipped.displacements, built.displacements.astype(np.float32))
    assert np.array_equal(shipped.regions, built.regions.astype(np.float32))
    assert shipped.ball == built.ball and shipped.view == built.view
    # against the generator: the source is the rest template (stored in float32 by the dataset)
    T = data_synth.make_template(family)
    assert np.allclose(shipped.V, T.V, atol=1e-6) and np.array_equal(shipped.F, T.F)
    assert np.array_equal(shipped.labels, T.labels) and shipped.part_names == list(T.part_names)
    # a target is the generator's motion at its frame farthest from the rest pose
    name = built.target_names[0]
    _, X = data_synth.sequence(T, name, 9)
    k = np.argmax(np.sqrt(((X - T.V) ** 2).sum(2).mean(1)))
    assert np.allclose(shipped.target(name), X[k], atol=1e-5)
    # a region is the mean over each face's vertices of the region's part labels
    region = built.region_names[0]
    parts = [T.part_names.index(p) for p in RECIPES[family]["regions"][region]]
    assert np.allclose(shipped.region(region), np.isin(T.labels, parts)[T.F].mean(1), atol=1e-7)


def _tiny(name="tiny"):
    from pandas_nb.operators import icosphere

    V, F = icosphere(1)
    return Gallery(name=name, V=V, F=F, labels=(V[:, 2] > 0).astype(np.int64), part_names=["low", "top"],
                   region_names=["top"], regions=(V[F, 2].mean(1) > 0).astype(float)[None],
                   target_names=["stretch", "squash"], displacements=np.stack([V * [0, 0, 0.5], V * [0, 0, -0.3]]),
                   thumbnails=[b"\x89PNG\r\n\x1a\nA", b"\x89PNG\r\n\x1a\nBB"], view=(10.0, 20.0), ball=(3, 0.2, 0.05))


def test_gallery_round_trip_and_errors(tmp_path):
    g = _tiny()
    save_gallery(tmp_path / "tiny.npz", g)
    back = load_gallery("tiny", tmp_path)
    assert np.allclose(back.V, g.V) and np.array_equal(back.F, g.F) and back.thumbnails == g.thumbnails
    assert np.allclose(back.target("stretch"), g.V * [1, 1, 1.5], atol=1e-6)
    assert back.ball == (3, 0.2, 0.05) and back.part_names == ["low", "top"]
    with pytest.raises(ValueError, match="unknown target"):
        back.target("jump")
    with pytest.raises(ValueError, match="galleries: tiny"):
        load_gallery("missing", tmp_path)
    with pytest.raises(ValueError, match="bare name"):
        load_gallery("../tiny", tmp_path)
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="junk.npz"):
        load_gallery("junk", tmp_path)
    buf = io.BytesIO()
    np.savez(buf, V=g.V)
    (tmp_path / "partial.npz").write_bytes(buf.getvalue())
    with pytest.raises(ValueError, match="lacks the arrays"):
        load_gallery("partial", tmp_path)
    bad = Gallery(**{**g.__dict__, "displacements": g.displacements[:, :-1]})
    with pytest.raises(ValueError, match="displacements"):
        save_gallery(tmp_path / "bad.npz", bad)


def test_demo_models_need_a_checkpoint_and_a_gallery(tmp_path):
    assert demo_models()[:3] == ["hand", "body", "face"]
    for name in ("face", "hand", "tiny"):
        save_gallery(tmp_path / f"{name}.npz", _tiny(name))
    assert demo_models(tmp_path) == ["hand", "face"]          # no checkpoint named "tiny"


def test_a_gallery_of_a_shipped_mesh_names_it_instead_of_storing_it(tmp_path):
    """The ICT face gallery stores ``mesh = "ict_face"`` instead of the 9409 vertices and 18460
    faces, and loads the same source; a file naming an unknown mesh is refused."""
    from pandas_nb.data import load_ict_face
    from pandas_nb.gallery import save_gallery

    g = load_gallery("ict_face")
    face = load_ict_face()
    assert np.array_equal(g.V, face.neutral) and np.array_equal(g.F, face.faces)
    with np.load(GALLERY_DIR / "ict_face.npz") as z:
        assert "V" not in z.files and str(z["mesh"]) == "ict_face"
    out = save_gallery(tmp_path / "ict_face.npz", g)
    again = load_gallery("ict_face", tmp_path)
    assert np.array_equal(again.V, g.V) and np.array_equal(again.displacements, g.displacements)
    with np.load(out) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["mesh"] = np.array("cat")
    np.savez_compressed(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="unknown shipped mesh 'cat'"):
        load_gallery("bad", tmp_path)
