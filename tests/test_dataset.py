"""pandas_nb.dataset: reading generated folders and mesh folders, deterministic npz, clear errors."""

import json
import os

import numpy as np
import pytest

import data_synth
from pandas_nb.dataset import Dataset, array_fingerprint, load_dataset, save_dataset, save_npz
from pandas_nb.masks import vertex_mask_from_parts
from pandas_nb.mesh import load_mesh, write_ply
from conftest import SMALL_FACES


@pytest.fixture(scope="module")
def hand_ds(tmp_path_factory):
    out = tmp_path_factory.mktemp("hand_ds")
    data_synth.make_dataset("hand", 12, 3, str(out), faces=SMALL_FACES["hand"], frames=4, n_scans=1, progress=False)
    return str(out)


def test_load_generated_dataset(hand_ds):
    d = load_dataset(hand_ds)
    T = data_synth.make_template("hand", faces=SMALL_FACES["hand"])
    assert d.V.dtype == np.float64 and d.F.dtype == np.int64
    assert d.V.shape == (12, len(T.V), 3)
    np.testing.assert_array_equal(d.F, T.F)
    # shape 0 is the rest template (float32 storage)
    np.testing.assert_allclose(d.source, T.V, atol=1e-6)
    # every stored pose is the template posed by its stored params
    np.testing.assert_allclose(d.V[5], T.pose(d.params[5]), atol=1e-5)
    splits = [d.split(s) for s in ("train", "val", "test")]
    allidx = np.sort(np.concatenate(splits))
    np.testing.assert_array_equal(allidx, np.arange(12))
    assert 0 in splits[0]
    assert d.part_names == T.part_names and d.labels.shape == (len(T.V),)
    np.testing.assert_allclose(d.weights.sum(1), 1.0, atol=1e-5)
    assert set(d.sequences) == set(T.motions) and d.sequences["fist"].shape == (4, len(T.V), 3)
    np.testing.assert_allclose(d.sequences["fist"][0], T.V, atol=1e-6)
    assert len(d.partials) == 3 and d.partials[0]["V"].shape == (len(T.V), 3)
    assert len(d.scans) == 1 and d.scans[0].pose_index in set(d.split("test").tolist())
    assert len(d.fingerprint) == 64
    np.testing.assert_array_equal(vertex_mask_from_parts(d.labels, ["index_1", 2], d.part_names),
                                  np.isin(T.labels, [T.part_names.index("index_1"), 2]))
    with pytest.raises(ValueError, match="unknown part"):
        vertex_mask_from_parts(d.labels, "tail", d.part_names)
    # partial poses: stored rows are the generator's partial poses of the stored target
    p0 = d.partials[0]
    q, X, m = data_synth.partial_pose(T, d.params[p0["pose_index"]], p0["parts"])
    np.testing.assert_allclose(p0["V"], X, atol=1e-5)
    np.testing.assert_allclose(p0["mask"], m, atol=1e-6)
    # each item's own target is its test pose with the parts' ancestors at rest: inside the moved
    # region (weight 1 on the affected parts) it is the partial pose exactly, unlike the test pose
    for it in d.partials:
        anc = [T.part_names.index(a) for a in it["ancestors_at_rest"]]
        assert anc == T.ancestor_parts(it["parts"]) and T.part_names.index("palm") in anc
        full = np.where(np.isin([dof.part for dof in T.dofs], anc), 0.0, d.params[it["pose_index"]])
        np.testing.assert_allclose(it["target"], T.pose(full), atol=1e-5)
        inside = it["mask"] > 1 - 1e-6
        assert inside.sum() > 10
        np.testing.assert_allclose(it["target"][inside], it["V"][inside], atol=1e-5)
        assert np.abs(d.V[it["pose_index"]][inside] - it["V"][inside]).max() > 1e-3   # the wrist moved it
    with pytest.raises(ValueError, match="unknown split"):
        d.split("holdout")


def test_fingerprint_tracks_content():
    a = {"V": np.zeros((2, 3, 3), np.float32), "F": np.array([[0, 1, 2]], np.int32)}
    b = {"V": a["V"].copy(), "F": a["F"].copy()}
    assert array_fingerprint(a) == array_fingerprint(b)
    b["V"][1, 0, 0] = 1e-3
    assert array_fingerprint(a) != array_fingerprint(b)


def test_save_npz_deterministic_and_readable(tmp_path):
    arrs = {"x": np.arange(10.0), "y": np.eye(3, dtype=np.float32)}
    save_npz(tmp_path / "a.npz", arrs)
    save_npz(tmp_path / "b.npz", dict(reversed(list(arrs.items()))))
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with np.load(tmp_path / "a.npz") as z:
        np.testing.assert_array_equal(z["y"], arrs["y"])
    with pytest.raises(ValueError, match="dtype object"):
        save_npz(tmp_path / "c.npz", {"o": np.array([None])})


def test_save_dataset_and_from_arrays_are_the_same_dataset(tmp_path):
    from conftest import bent_family, finger

    ds = bent_family(8, seed=2, level=1)
    args = dict(source_index=0, family="finger", params=ds.params)
    splits = {"train": [0, 1, 2, 3, 4], "val": [5], "test": [6, 7]}
    out = save_dataset(tmp_path / "a", ds.V, ds.F, splits, meta_extra={"seed": 2}, **args)
    save_dataset(tmp_path / "b", ds.V, ds.F, splits, meta_extra={"seed": 2}, **args)
    for name in ("dataset.json", "shapes.npz"):  # byte-deterministic
        assert (out / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    loaded = load_dataset(out)
    mem = Dataset.from_arrays(ds.V, ds.F, splits, meta_extra={"seed": 2}, **args)
    assert mem.fingerprint == loaded.fingerprint and mem.meta == loaded.meta and mem.path == ""
    np.testing.assert_array_equal(mem.V, loaded.V)
    np.testing.assert_array_equal(mem.params, loaded.params)
    np.testing.assert_array_equal(mem.split("test"), [6, 7])
    assert loaded.meta["seed"] == 2 and loaded.family == "finger"
    # the stored precision: float32 coordinates
    np.testing.assert_array_equal(mem.V, ds.V.astype(np.float32).astype(np.float64))
    V0, F0 = finger(1)
    one = Dataset.from_arrays(V0[None], F0)
    assert one.split("train").tolist() == [0] and one.split("val").size == 0
    with pytest.raises(ValueError, match="split 'test'"):
        save_dataset(tmp_path / "c", ds.V, ds.F, {"train": [0], "test": [8]})
    with pytest.raises(ValueError, match="source_index"):
        Dataset.from_arrays(ds.V, ds.F, splits, source_index=8)
    with pytest.raises(ValueError, match="may not set"):
        Dataset.from_arrays(ds.V, ds.F, splits, meta_extra={"splits": {}})
    with pytest.raises(ValueError, match="params have"):
        Dataset.from_arrays(ds.V, ds.F, splits, params=ds.params[:3])


def test_mesh_folder_dataset(tmp_path):
    T = data_synth.make_template("hand", faces=SMALL_FACES["hand"])
    P = data_synth.sample_poses(T, 2, np.random.default_rng(0))
    X = T.pose(P)
    for i, x in enumerate([T.V, X[0], X[1]]):
        write_ply(tmp_path / f"s{i}.ply", x, T.F)
    d = load_dataset(tmp_path)
    assert d.V.shape == (3, len(T.V), 3)
    np.testing.assert_array_equal(d.F, T.F)
    np.testing.assert_allclose(d.V[2], X[1], atol=1e-5)
    # a mesh with other connectivity is refused
    write_ply(tmp_path / "s3.ply", T.V, T.F[:, [0, 2, 1]])
    with pytest.raises(ValueError, match="connectivity differs"):
        load_dataset(tmp_path)


def test_read_mesh_roundtrip(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    write_ply(tmp_path / "t.ply", V, F)
    V2, F2 = load_mesh(tmp_path / "t.ply")
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


def test_load_errors(tmp_path, hand_ds):
    with pytest.raises(ValueError, match="not a folder"):
        load_dataset(tmp_path / "nope")
    with pytest.raises(ValueError, match="no dataset.json"):
        load_dataset(tmp_path)
    bad = tmp_path / "bad"
    bad.mkdir()
    meta = json.load(open(os.path.join(hand_ds, "dataset.json")))
    meta["version"] = 99
    json.dump(meta, open(bad / "dataset.json", "w"))
    with pytest.raises(ValueError, match="version"):
        load_dataset(bad)
    meta["version"] = 1
    json.dump(meta, open(bad / "dataset.json", "w"))
    with pytest.raises(ValueError, match="shapes.npz missing"):
        load_dataset(bad)
    save_npz(bad / "shapes.npz", {"V": np.zeros((2, 3, 3), np.float32), "F": np.array([[0, 1, 5]], np.int32)})
    with pytest.raises(ValueError, match="face indices"):
        load_dataset(bad)


def _mesh_folder(path, n=10, suffix=".obj", names=None, seed=0):
    """``n`` bent fingers (shape 0 straight) written as mesh files; returns (V (n, k, 3), F)."""
    from conftest import bend, finger

    V0, F = finger(1)
    rng = np.random.default_rng(seed)
    V = np.stack([V0] + [bend(V0, *rng.uniform([-0.9, -0.5], [0.9, 0.5])) for _ in range(n - 1)])
    names = names or [f"pose_{i:02d}{suffix}" for i in range(n)]
    path.mkdir(parents=True, exist_ok=True)
    from pandas_nb.mesh import save_mesh

    for name, x in zip(names, V):
        save_mesh(path / name, x, F)
    return V, F


def test_mesh_folder_splits_with_a_seed(tmp_path):
    V, F = _mesh_folder(tmp_path / "walk", n=30)
    d = load_dataset(tmp_path / "walk")
    tr, va, te = (d.split(s).tolist() for s in ("train", "val", "test"))
    assert len(va) == 3 and len(te) == 3 and len(tr) == 24 and 0 in tr
    assert sorted(tr + va + te) == list(range(30))
    np.testing.assert_allclose(d.V, V, atol=1e-8)
    assert d.meta["val_fraction"] == 0.1 and d.meta["split_seed"] == 0
    assert load_dataset(tmp_path / "walk").meta["splits"] == d.meta["splits"]  # same seed, same split
    other = load_dataset(tmp_path / "walk", split_seed=1)
    assert other.split("val").tolist() != va
    none = load_dataset(tmp_path / "walk", val_fraction=0, test_fraction=0)
    assert none.split("train").tolist() == list(range(30)) and none.split("val").size == 0
    assert none.fingerprint == array_fingerprint({"V": none.V, "F": none.F})
    # at least one each from 5 meshes on, none below
    _mesh_folder(tmp_path / "five", n=5)
    five = load_dataset(tmp_path / "five")
    assert len(five.split("val")) == 1 and len(five.split("test")) == 1 and len(five.split("train")) == 3
    _mesh_folder(tmp_path / "four", n=4)
    assert load_dataset(tmp_path / "four").split("train").tolist() == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="val_fraction must be a number in"):
        load_dataset(tmp_path / "walk", val_fraction=1.5)
    with pytest.raises(ValueError, match="must be < 1"):
        load_dataset(tmp_path / "walk", val_fraction=0.5, test_fraction=0.5)


def test_mesh_folder_source_by_name(tmp_path):
    V, F = _mesh_folder(tmp_path / "m", n=6, names=["a.obj", "b.obj", "c.obj", "rest.obj", "d.obj", "e.obj"])
    d = load_dataset(tmp_path / "m", source_name="rest.obj")
    assert d.meta["files"][d.source_index] == "rest.obj" and d.source_index in d.split("train")
    np.testing.assert_allclose(d.source, V[3], atol=1e-8)
    assert (d.source_of == d.source_index).all()
    with pytest.raises(ValueError, match="no mesh file named 'nope.obj'"):
        load_dataset(tmp_path / "m", source_name="nope.obj")


def test_mesh_folder_with_several_sources(tmp_path):
    names = [f"alice_{i}.obj" for i in range(6)] + [f"bob_{i}.ply" for i in range(6)] + ["carol_0.obj", "carol_1.obj"]
    V, F = _mesh_folder(tmp_path / "m", n=len(names), names=names)
    man = {"sources": {"alice_0.obj": ["alice_*"], "bob_3.ply": ["bob_*.ply"], "carol_0.obj": ["carol_1.obj"]},
           "held_out": ["carol_0.obj"]}
    (tmp_path / "m" / "sources.json").write_text(json.dumps(man))
    d = load_dataset(tmp_path / "m")
    files = d.meta["files"]
    assert [files[s] for s in d.sources] == ["alice_0.obj", "bob_3.ply", "carol_0.obj"]
    assert d.source_index == d.sources[0] and d.holdout_identities == [2]
    for i, f in enumerate(files):
        assert files[d.source_of[i]] == {"a": "alice_0.obj", "b": "bob_3.ply", "c": "carol_0.obj"}[f[0]]
        assert d.identity_of(i) == "abc".index(f[0])
    assert sorted(files[i] for i in d.split("test_identities")) == ["carol_0.obj", "carol_1.obj"]
    for s in d.sources[:2]:  # per source: 6 meshes -> 1 val, 1 test, the source in train
        rows = set(np.flatnonzero(d.source_of == s).tolist())
        assert s in d.split("train")
        assert len(rows & set(d.split("val").tolist())) == 1 and len(rows & set(d.split("test").tolist())) == 1
    assert "source_of" not in load_dataset(tmp_path / "m").meta  # stored as an array, not in the json
    with pytest.raises(ValueError, match="sources.json names the sources"):
        load_dataset(tmp_path / "m", source_name="alice_0.obj")


@pytest.mark.parametrize("manifest, match", [
    ({"sources": {"a_0.obj": ["a_*"]}}, r"b_0.obj matches no source"),
    ({"sources": {"a_0.obj": ["*"], "b_0.obj": ["b_*"]}}, r"b_1.obj matches the shapes of several sources"),
    ({"sources": {"z.obj": ["*"]}}, r"source 'z.obj' is not a mesh file"),
    ({"sources": {"a_0.obj": ["a_*"], "b_0.obj": ["b_*"]}, "held_out": ["a_0.obj", "b_0.obj"]}, "every source is held out"),
    ({"sources": ["a_0.obj"]}, "expected"),
])
def test_mesh_folder_manifest_errors_name_the_problem(tmp_path, manifest, match):
    _mesh_folder(tmp_path, n=4, names=["a_0.obj", "a_1.obj", "b_0.obj", "b_1.obj"])
    (tmp_path / "sources.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=match):
        load_dataset(tmp_path)
    (tmp_path / "sources.json").write_text("{not json")
    with pytest.raises(ValueError, match="sources.json: not valid JSON"):
        load_dataset(tmp_path)


def test_mesh_folder_errors_name_the_file(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no meshes here")
    with pytest.raises(ValueError, match="empty folder"):
        load_dataset(empty)
    V, F = _mesh_folder(tmp_path / "one", n=1)
    with pytest.raises(ValueError, match=r"a folder of one mesh \(pose_00.obj\)"):
        load_dataset(tmp_path / "one")
    # a mesh that fails validation: its file and the problem, and what --clean would do
    V, F = _mesh_folder(tmp_path / "bad", n=6)
    from pandas_nb.mesh import save_mesh

    Fz = np.vstack([F, [[0, 1, 1]]])
    with open(tmp_path / "bad" / "pose_03.obj", "a") as fh:
        fh.write("f 1 2 2\n")
    with pytest.raises(ValueError, match=r"bad/pose_03.obj: connectivity differs from pose_00.obj"):
        load_dataset(tmp_path / "bad")  # pose_03 has one face more than the first file
    for i in range(6):
        save_mesh(tmp_path / "bad" / f"pose_{i:02d}.obj", V[i], Fz)
    with pytest.raises(ValueError, match=r"bad/pose_00.obj: 1 faces repeat a vertex index .*pass --clean"):
        load_dataset(tmp_path / "bad")
    # the folder options do not apply to a dataset folder (it has its own splits)
    from conftest import bent_family

    ds = bent_family(6, seed=0, level=1)
    save_dataset(tmp_path / "gen", ds.V, ds.F, ds.meta["splits"])
    for kw in ({"val_fraction": 0.2}, {"source_name": "a.obj"}, {"clean": True}):
        with pytest.raises(ValueError, match="apply to mesh folders"):
            load_dataset(tmp_path / "gen", **kw)


def test_mesh_folder_clean_drops_the_same_faces_and_vertices_everywhere(tmp_path):
    from pandas_nb.mesh import save_mesh

    V, F = _mesh_folder(tmp_path / "m", n=6)
    n = V.shape[1]
    # faces degenerate in one mesh only (two vertices moved together), and one unused vertex
    j = 7
    a, b, _ = F[j]
    V2 = np.concatenate([V, np.full((6, 1, 3), 5.0)], axis=1)
    V2[2, b] = V2[2, a]
    for i in range(6):
        save_mesh(tmp_path / "m" / f"pose_{i:02d}.obj", V2[i], F)
    with pytest.raises(ValueError, match="not referenced by any face"):
        load_dataset(tmp_path / "m")
    d = load_dataset(tmp_path / "m", clean=True)
    flat = (F == a).any(1) & (F == b).any(1)  # the two faces of edge ab have no area in mesh 2
    assert flat.sum() == 2 and d.V.shape[1] == n  # the unused vertex went, the others stay
    assert d.meta["cleaned"] == {"dropped_faces": 2, "dropped_vertices": 1, "kept_vertices": list(range(n))}
    np.testing.assert_array_equal(d.F, F[~flat])
    np.testing.assert_allclose(d.V, V2[:, :n], atol=1e-8)
    # a problem clean-up cannot fix: non-manifold edges
    Fn = np.vstack([F, [[F[0, 0], F[0, 1], n]]])
    for i in range(6):
        save_mesh(tmp_path / "m" / f"pose_{i:02d}.obj", V2[i], Fn)
    with pytest.raises(ValueError, match="non-manifold edges .*repair this mesh"):
        load_dataset(tmp_path / "m", clean=True)


def test_rigid_datasets_keep_the_files_of_the_generator_before_soft_tissue(tmp_path):
    """``rigid=True``: no keyframes, no stored local targets, no soft-tissue fields in dataset.json, and
    the partial poses are those of the test poses themselves; the default stores all three."""
    import json

    from data_synth.dataset import make_dataset

    for rigid in (True, False):
        out = tmp_path / f"r{int(rigid)}"
        make_dataset("hand", 10, 0, str(out), faces=SMALL_FACES["hand"], frames=3, n_scans=0, n_partial_targets=1,
                     rigid=rigid, progress=False)
        meta = json.loads((out / "dataset.json").read_text())
        d = load_dataset(str(out))
        assert ("stagger" in meta["generator"]) is not rigid
        assert bool(d.sequence_keyframes_of(0)) is not rigid
        assert all((p["target"] is None) is rigid for p in d.partials)
        if rigid:
            T = data_synth.make_template("hand", faces=SMALL_FACES["hand"], rigid=True)
            for p in d.partials:
                np.testing.assert_allclose(p["V"], data_synth.partial_pose(T, d.params[p["pose_index"]], p["parts"])[1],
                                           atol=1e-5)
    with pytest.raises(ValueError, match="rigid must be True or False"):
        make_dataset("hand", 10, 0, str(tmp_path / "bad"), rigid="yes", progress=False)
