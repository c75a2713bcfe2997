"""Datasets with several sources: one rest pose per identity, held-out identities, remeshed variants."""

import json
import os
import shutil

import igl
import numpy as np
import pytest
from conftest import SMALL_FACES, data_synth_cli, tree_bytes

import data_synth
from pandas_nb.dataset import Dataset, load_dataset, save_dataset, save_npz

FACES = SMALL_FACES["hand"]
K, H, M, N = 3, 1, 2, 15
REMESHED = 1200


@pytest.fixture(scope="module")
def multi(tmp_path_factory):
    out = tmp_path_factory.mktemp("multi")
    data_synth.make_dataset("hand", N, 4, str(out), faces=FACES, frames=2, n_scans=1, n_partial_targets=1,
                            identities=K, holdout_identities=H, holdout_poses=M, remeshed_faces=(REMESHED,),
                            progress=False)
    return load_dataset(out)


@pytest.fixture(scope="module")
def templates(multi):
    """The identity templates rebuilt from what dataset.json records (not from the generator's state)."""
    T = data_synth.make_template("hand", faces=FACES)
    return [T if i == 0 else data_synth.with_identity(T, e["identity"]) for i, e in enumerate(multi.meta["identities"])]


@pytest.mark.slow
def test_sources_and_source_of_are_consistent(multi):
    n_all = N + H * (M + 1)
    assert len(multi) == n_all
    np.testing.assert_array_equal(multi.sources, [0, 1, 2, N])
    assert multi.source_index == 0 and multi.n_identities == K + H and multi.holdout_identities == [K]
    np.testing.assert_array_equal(multi.source_of[multi.sources], multi.sources)
    np.testing.assert_array_equal(multi.source_of, multi.sources[multi.identity_index])
    assert [multi.identity_of(i) for i in range(n_all)] == multi.identity_index.tolist()
    # poses are spread evenly over the training identities
    counts = np.bincount(multi.identity_index[:N], minlength=K)
    assert counts.max() - counts.min() <= 1
    assert [e["source"] for e in multi.meta["identities"]] == multi.sources.tolist()


def test_every_shape_is_its_identity_posed_with_its_params(multi, templates):
    for j in range(len(multi)):
        U = templates[multi.identity_of(j)]
        np.testing.assert_allclose(multi.V[j], U.pose(multi.params[j]), atol=1e-5)
    for i, s in enumerate(multi.sources):
        np.testing.assert_allclose(multi.V[s], templates[i].V, atol=1e-6)
        assert np.all(multi.params[s] == 0)
    # the identities differ (not one template repeated)
    assert np.abs(multi.V[1] - multi.V[0]).max() > 0.01


def test_splits_by_identity(multi):
    train, val, test, held = (set(multi.split(s).tolist()) for s in ("train", "val", "test", "test_identities"))
    assert set(multi.sources[:K].tolist()) <= train
    assert train | val | test == set(range(N)) and not (train & val or train & test or val & test)
    for s in (val, test):
        assert set(multi.identity_index[sorted(s)].tolist()) == set(range(K))
    assert held == set(range(N, len(multi)))
    assert set(multi.identity_index[sorted(held)].tolist()) == {K}
    np.testing.assert_array_equal(multi.split_sources("train"), [0, 1, 2])
    np.testing.assert_array_equal(multi.split_sources("test_identities"), [N])


def test_per_identity_sequences_partials_scans(multi, templates):
    for i, U in enumerate(templates):
        seqs = multi.sequences_of(i)
        P, S = data_synth.sequence(U, "fist", 2)
        np.testing.assert_allclose(seqs["fist"], S, atol=1e-5)
        np.testing.assert_allclose(multi.sequence_params_of(i)["fist"], P, atol=1e-6)
        parts = multi.partials_of(i)
        assert len(parts) == len(data_synth.dataset.PARTIAL_GROUPS["hand"])
        for p in parts:
            assert multi.identity_of(p["pose_index"]) == i and p["source"] == multi.sources[i]
            q, X, m = data_synth.partial_pose(U, multi.params[p["pose_index"]], p["parts"])
            np.testing.assert_allclose(p["V"], X, atol=1e-5)
            np.testing.assert_allclose(p["mask"], m, atol=1e-6)
        (sc,) = multi.scans_of(i)
        assert multi.identity_of(sc.pose_index) == i and sc.info["source"] == multi.sources[i]
        # the aligned scan lies on its identity's posed surface (noise 0.002 of the diagonal)
        X = multi.V[sc.pose_index]
        d = np.sqrt(igl.point_mesh_squared_distance(sc.aligned(), X, multi.F)[0])
        assert d.mean() < 3 * 0.002 * sc.info["diag"]
    # identity 0's files keep the single-source names; the top-level entries are identity 0's
    assert multi.meta["sequences"]["fist"]["file"] == "sequences/fist.npz"
    assert multi.meta["identities"][2]["sequences"]["fist"]["file"] == "sequences/fist_id2.npz"
    assert multi.meta["identities"][2]["partials"]["file"] == "partials/partials_id2.npz"
    assert multi.meta["identities"][K]["scans"][0]["file"] == f"scans/scan_id{K}_000.ply"
    assert multi.partials == multi.partials_of(0)
    with pytest.raises(ValueError, match="identity 9 outside"):
        multi.partials_of(9)


def test_remeshed_variant_is_the_same_surface_in_the_same_pose(multi, templates):
    r = multi.remeshed[REMESHED]
    assert abs(len(r.F) - REMESHED) <= 2 and r.V.shape[1] != multi.V.shape[1]
    # every identity's rest pose, the test poses of the training identities, the held-out poses
    assert len(r.V) == K + H + len(multi.split("test")) + H * M
    R0 = data_synth.make_template("hand", faces=REMESHED)
    gap = np.zeros(len(r.V))
    for row in range(len(r.V)):
        j, i = r.pose_index[row], r.identity_index[row]
        assert multi.identity_of(j) == i and r.pose_index[r.source_row[row]] == multi.sources[i]
        U = R0 if i == 0 else data_synth.with_identity(R0, multi.meta["identities"][i]["identity"])
        np.testing.assert_allclose(r.V[row], U.pose(multi.params[j]), atol=1e-5)
        gap[row] = np.sqrt(igl.point_mesh_squared_distance(r.V[row], multi.V[j], multi.F)[0]).mean()
    # registered in parameters: both meshes discretise the same surface. At rest the gap is the
    # chord error of the coarser mesh (7% of its mean edge, measured); posing the two meshes with
    # the same parameters keeps it within 1.4x (measured; the skinning blends differ in the creases)
    rest = r.source_row == np.arange(len(r.V))
    edge = np.linalg.norm(multi.V[0][multi.F[:, 0]] - multi.V[0][multi.F[:, 1]], axis=1).mean()
    assert (gap[rest] < 0.1 * edge).all()
    assert (gap < 1.6 * gap[r.source_row]).all()


def test_held_out_identities_do_not_change_the_first_shapes(multi, tmp_path):
    data_synth.make_dataset("hand", N, 4, str(tmp_path), faces=FACES, frames=2, n_scans=0, n_partial_targets=0,
                            identities=K, progress=False)
    d = load_dataset(tmp_path)
    np.testing.assert_array_equal(d.V, multi.V[:N])
    assert d.meta["splits"] == {k: v for k, v in multi.meta["splits"].items() if k != "test_identities"}


def test_one_identity_with_held_out_identities(tmp_path):
    data_synth.make_dataset("hand", 6, 1, str(tmp_path), faces=FACES, frames=2, n_scans=0, n_partial_targets=0,
                            holdout_identities=2, progress=False)
    d = load_dataset(tmp_path)
    np.testing.assert_array_equal(d.split_sources("train"), [0])
    assert d.holdout_identities == [1, 2] and len(d) == 6 + 2 * (1 + 1)
    np.testing.assert_array_equal(d.split_sources("test_identities"), d.sources[1:])


def test_single_source_dataset_reads_as_one_source(tmp_path):
    data_synth.make_dataset("hand", 5, 2, str(tmp_path), faces=FACES, frames=2, n_scans=0, progress=False)
    meta = json.loads((tmp_path / "dataset.json").read_text())
    assert not {"sources", "identities", "holdout_identities", "remeshed"} & set(meta)
    with np.load(tmp_path / "shapes.npz") as z:
        assert not {"source_of", "identity_index", "identity"} & set(z.files)
    d = load_dataset(tmp_path)
    np.testing.assert_array_equal(d.sources, [0])
    np.testing.assert_array_equal(d.source_of, np.zeros(5))
    assert d.identity_index is None and d.n_identities == 1 and d.holdout_identities == [] and d.remeshed == {}
    assert d.partials_of(0) == d.partials and len(d.partials) == 3  # 3 groups x 1 test pose
    assert d.sequences_of(0).keys() == d.sequences.keys()
    # a mesh folder is one source too
    folder = tmp_path / "meshes"
    folder.mkdir()
    from pandas_nb.mesh import write_ply

    for i in range(2):
        write_ply(folder / f"s{i}.ply", d.V[i], d.F)
    f = load_dataset(folder)
    np.testing.assert_array_equal(f.sources, [0])
    np.testing.assert_array_equal(f.source_of, [0, 0])


def test_reader_refuses_inconsistent_sources(multi, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(multi.path, bad)
    meta = json.loads((bad / "dataset.json").read_text())
    with np.load(bad / "shapes.npz") as z:
        arrays = {k: z[k] for k in z.files}

    def write(meta_, arrays_):
        (bad / "dataset.json").write_text(json.dumps(meta_))
        save_npz(bad / "shapes.npz", arrays_)

    so = arrays["source_of"].copy()
    so[5] = 4  # not a source
    write(meta, {**arrays, "source_of": so})
    with pytest.raises(ValueError, match="is not one of the sources"):
        load_dataset(bad)
    write(meta, {k: v for k, v in arrays.items() if k != "source_of"})
    with pytest.raises(ValueError, match="no source_of"):
        load_dataset(bad)
    write({**meta, "source_index": 1}, arrays)
    with pytest.raises(ValueError, match="must be the first of sources"):
        load_dataset(bad)
    ii = arrays["identity_index"].copy()
    ii[5] = (ii[5] + 1) % K
    write(meta, {**arrays, "identity_index": ii})
    with pytest.raises(ValueError, match="identity_index disagrees"):
        load_dataset(bad)


def test_save_dataset_and_from_arrays_with_sources(tmp_path):
    """A user's own multi-source collection: two rest poses, each with two poses."""
    rng = np.random.default_rng(0)
    V = rng.normal(size=(6, 4, 3))
    F = np.array([[0, 1, 2], [0, 2, 3]])
    source_of = np.array([0, 0, 0, 3, 3, 3], np.int32)
    kw = dict(splits={"train": [0, 1, 3, 4], "val": [], "test": [2, 5]}, meta_extra={"sources": [0, 3]})
    d = Dataset.from_arrays(V, F, extra_arrays={"source_of": source_of}, **kw)
    np.testing.assert_array_equal(d.sources, [0, 3])
    np.testing.assert_array_equal(d.split_sources("test"), [0, 3])
    assert [d.identity_of(i) for i in range(6)] == [0, 0, 0, 1, 1, 1]
    e = load_dataset(save_dataset(tmp_path / "own", V, F, extra_arrays={"source_of": source_of}, **kw))
    np.testing.assert_array_equal(e.source_of, d.source_of)
    assert e.fingerprint == d.fingerprint
    with pytest.raises(ValueError, match="save_dataset: every source must be its own source"):
        save_dataset(tmp_path / "bad", V, F, extra_arrays={"source_of": np.full(6, 3, np.int32)}, **kw)
    with pytest.raises(ValueError, match="no source_of"):
        save_dataset(tmp_path / "bad", V, F, **kw)


def test_bad_arguments(tmp_path):
    kw = dict(faces=FACES, frames=2, n_scans=0, progress=False)
    with pytest.raises(ValueError, match=r"n must be >= 9 = 3 x 3 identities"):
        data_synth.make_dataset("hand", 8, 0, str(tmp_path), identities=3, **kw)
    with pytest.raises(ValueError, match="identities must be an integer >= 1"):
        data_synth.make_dataset("hand", 8, 0, str(tmp_path), identities=0, **kw)
    with pytest.raises(ValueError, match="holdout_identities must be an integer >= 0"):
        data_synth.make_dataset("hand", 8, 0, str(tmp_path), holdout_identities=-1, **kw)
    with pytest.raises(ValueError, match="holdout_poses must be an integer >= 1"):
        data_synth.make_dataset("hand", 8, 0, str(tmp_path), holdout_identities=1, holdout_poses=0, **kw)
    with pytest.raises(ValueError, match="must differ from the dataset's own"):
        data_synth.make_dataset("hand", 8, 0, str(tmp_path), remeshed_faces=(FACES,), **kw)
    with pytest.raises(ValueError, match="too small"):
        data_synth.make_dataset("hand", 8, 0, str(tmp_path), remeshed_faces=(300,), **kw)
    with pytest.raises(ValueError, match="unknown family 'tail'"):
        data_synth.make_dataset("tail", 8, 0, str(tmp_path))
    assert not os.listdir(tmp_path), "a refused dataset writes nothing"


@pytest.mark.slow
def test_cli_several_sources_same_seed_same_bytes(tmp_path):
    args = ["make", "--family", "hand", "--n", "7", "--faces", str(FACES), "--frames", "2", "--scans", "1",
            "--identities", "2", "--holdout-identities", "1", "--remeshed-faces", "1200", "--quiet"]
    for name in "ab":
        r = data_synth_cli(*args, "--seed", "3", "--out", str(tmp_path / name))
        assert r.returncode == 0, r.stderr
    a, b = tree_bytes(tmp_path / "a"), tree_bytes(tmp_path / "b")
    assert a == b
    assert {"sequences/fist_id1.npz", "sequences/fist_id2.npz", "partials/partials_id2.npz", "scans/scan_id1_000.ply",
            "remeshed/faces_1200.npz"} <= set(a)
    r = data_synth_cli("make", "--family", "hand", "--n", "5", "--identities", "2", "--out", str(tmp_path / "c"))
    assert r.returncode == 2 and "n must be >= 6 = 3 x 2 identities" in r.stderr
    r = data_synth_cli("make", "--family", "ict_face", "--n", "5", "--identities", "2", "--out", str(tmp_path / "d"))
    assert r.returncode == 2 and "--identities do not apply to --family ict_face" in r.stderr


def test_free_track_items_leave_out_every_rest_pose(multi):
    """The correspondence-free reconstruction scores test poses and held-out identities' poses, never an
    identity's rest pose (its own source: exact by construction for ``identity``)."""
    from pandas_nb.evaluate import EvalSettings
    from pandas_nb.evaluate.context import Context
    from pandas_nb.evaluate.free import _free_test_items

    held = [int(i) for i in multi.split("test_identities")]
    sources = set(multi.sources.tolist())
    assert sources & set(held), "the held-out identity's split holds its rest pose (what the test guards)"
    items = _free_test_items(Context(multi, {}, ["identity"], EvalSettings()))
    scored = [i for _, _, i in items]
    assert not sources & set(scored)
    want = sorted((set(int(i) for i in multi.split("test")) | set(held)) - sources)
    assert sorted(scored) == want
    assert all(src == int(multi.source_of[i]) for _, src, i in items)
