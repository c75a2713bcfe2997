"""The ICT FaceKit face as a dataset: blendshape poses, true left/right partial poses, determinism."""

import os

import numpy as np
import pytest
from conftest import data_synth_cli, tree_bytes

import data_synth
from data_synth.ict import (
    DEPENDENT,
    EXCLUSIVE,
    blendshape_controls,
    sample_blendshape_weights,
    side_masks,
)
from pandas_nb.data import load_ict_face
from pandas_nb.dataset import load_dataset
from pandas_nb.mesh import face_areas

N = 8


@pytest.fixture(scope="module")
def face():
    return load_ict_face()


@pytest.fixture(scope="module")
def ict(tmp_path_factory):
    out = tmp_path_factory.mktemp("ict")
    data_synth.make_dataset("ict_face", N, 3, str(out), progress=False)
    return load_dataset(out)


def test_controls_pairs_and_exclusions(face):
    controls, excluded = blendshape_controls(face)
    pairs = [c for c in controls if len(c.shapes) == 2]
    names = [str(x) for x in face.names]
    assert excluded == ["PupilDilate_L", "PupilDilate_R"]  # the pupils are not in the skin mesh
    assert len(pairs) == 21 and len(controls) == 21 + 13
    for c in pairs:
        assert (names[c.shapes[0]], names[c.shapes[1]]) == (c.name + "_L", c.name + "_R")
    assert sum(len(c.shapes) for c in controls) == 57 - 2


def test_poses_are_neutral_plus_weighted_deltas(ict, face):
    assert ict.V.shape == (N + 21, 9409, 3) and ict.params.shape == (N + 21, 57)
    np.testing.assert_array_equal(ict.F, face.faces)
    assert ict.dof_names == [str(x) for x in face.names]
    np.testing.assert_array_equal(ict.source, face.neutral.astype(np.float32))
    for j in range(len(ict)):
        w = {str(n): float(x) for n, x in zip(face.names, ict.params[j]) if x != 0}
        np.testing.assert_allclose(ict.V[j], face.expression(w), atol=1e-5)
    # the symmetric targets: both sides of a pair at weight 1, in test
    targets = ict.meta["generator"]["symmetric_targets"]
    assert sorted(targets.values()) == list(range(N, N + 21))
    assert set(targets.values()) <= set(ict.split("test").tolist())
    names = ict.dof_names
    for stem, j in targets.items():
        expect = np.zeros(57)
        expect[[names.index(stem + "_L"), names.index(stem + "_R")]] = 1
        np.testing.assert_array_equal(ict.params[j], expect)
    # no degenerate face in any pose (the Poisson solver and the operators need none)
    assert min(face_areas(v, ict.F).min() for v in ict.V) > 1e-9 * np.ptp(face.neutral, axis=0).max() ** 2
    assert ict.sequences == {} and ict.scans == []
    assert os.path.exists(os.path.join(ict.path, "LICENSE-ICT-FaceKit-MIT.txt"))


def test_sampled_weights_are_sparse_and_plausible(face):
    W = sample_blendshape_weights(face, 400, np.random.default_rng(1))
    names = [str(x) for x in face.names]
    k = (W > 0).sum(1)
    assert k.min() >= 2 and k.max() <= 6 and set(np.unique(k)) == {2, 3, 4, 5, 6}
    assert W.max() <= 1 and W.min() >= 0
    assert (W[:, [names.index("PupilDilate_L"), names.index("PupilDilate_R")]] == 0).all()
    col = {n: i for i, n in enumerate(names)}

    def active(stem):
        idx = [col[s] for s in (stem, stem + "_L", stem + "_R") if s in col]
        return (W[:, idx] > 0).any(1)

    for group in EXCLUSIVE:
        assert (sum(active(s).astype(int) for s in group) <= 1).all(), group
    for child, parent in DEPENDENT.items():
        on = W[:, col[child]] > 0
        assert on.any() and (W[on, col[parent]] >= W[on, col[child]]).all()
    # pairs: both sides with one weight sometimes, one side alone other times
    L, R = W[:, col["mouthSmile_L"]], W[:, col["mouthSmile_R"]]
    both, one = (L > 0) & (R > 0), (L > 0) ^ (R > 0)
    assert both.sum() >= 5 and one.sum() >= 5 and np.array_equal(L[both], R[both])
    with pytest.raises(ValueError, match="active"):
        sample_blendshape_weights(face, 2, np.random.default_rng(0), active=(3, 2))
    with pytest.raises(ValueError, match="weight_range"):
        sample_blendshape_weights(face, 2, np.random.default_rng(0), weight_range=(0.0, 1.5))


def test_partial_poses_are_one_sided_blendshapes(ict, face):
    names = ict.dof_names
    diag = np.linalg.norm(np.ptp(face.neutral, axis=0))
    assert len(ict.partials) == 42
    for p in ict.partials:
        k = names.index(p["name"])
        assert p["name"] == p["pair"] + "_" + p["side"]
        # the partial is exactly the neutral face plus that one delta (float32 storage)
        np.testing.assert_array_equal(p["V"], (face.neutral + face.deltas[k]).astype(np.float32))
        expect = np.zeros(57)
        expect[k] = 1
        np.testing.assert_array_equal(p["params"], expect)
        # it points at the symmetric target of its pair
        full = ict.V[p["pose_index"]]
        kl, kr = names.index(p["pair"] + "_L"), names.index(p["pair"] + "_R")
        np.testing.assert_allclose(full, face.neutral + face.deltas[kl] + face.deltas[kr], atol=1e-5)
        # the mask covers every vertex the partial moves; outside it the motion is below the tolerance
        disp = np.linalg.norm(p["V"] - face.neutral, axis=1)
        both = np.linalg.norm(face.deltas[kl], axis=1) + np.linalg.norm(face.deltas[kr], axis=1)
        m = p["mask"]
        assert (m >= 0).all() and (m <= 1 + 1e-6).all()
        assert (m[disp > 1e-3 * both.max()] > 0).all()
        assert disp[m == 0].max(initial=0) <= 1e-3 * both.max() + 1e-6
        assert disp.max() > 1e-3 * diag
        # a left half moves mostly the subject's left (x > 0): at least 84% of its squared
        # displacement (measured minimum, mouthLowerDown; the halves overlap across the midline)
        side = face.neutral[:, 0] > 0 if p["side"] == "L" else face.neutral[:, 0] < 0
        assert (disp[side] ** 2).sum() > 0.8 * (disp**2).sum()
        assert (m[side] * disp[side]).sum() > 0.8 * (m * disp).sum()
    # the two masks of a pair share the region and sum to 1 on it
    by = {(p["pair"], p["side"]): p["mask"] for p in ict.partials}
    for pair in {p["pair"] for p in ict.partials}:
        s = by[pair, "L"] + by[pair, "R"]
        np.testing.assert_allclose(s[s > 0], 1, atol=1e-6)


def test_soft_mask_of_the_symmetric_offset_gives_the_one_sided_pose(face):
    """Where the two halves are parallel (most pairs), mask_L * (delta_L + delta_R) is delta_L."""
    names = [str(x) for x in face.names]
    for stem in ("mouthSmile", "browInnerUp", "cheekPuff"):
        dL, dR = face.deltas[names.index(stem + "_L")], face.deltas[names.index(stem + "_R")]
        mL, mR = side_masks(dL, dR)
        err = np.linalg.norm(mL[:, None] * (dL + dR) - dL, axis=1).max()
        assert err < 2e-3 * np.linalg.norm(dL, axis=1).max(), stem
    # on two vertices with known offsets: a region vertex, a vertex below the tolerance
    dL = np.array([[3.0, 0, 0], [1e-9, 0, 0]])
    dR = np.array([[1.0, 0, 0], [0, 0, 0]])
    mL, mR = side_masks(dL, dR)
    np.testing.assert_allclose(mL, [0.75, 0])
    np.testing.assert_allclose(mR, [0.25, 0])


@pytest.mark.slow
def test_cli_same_seed_same_bytes(tmp_path):
    for name, seed in (("a", "2"), ("b", "2"), ("c", "3")):
        r = data_synth_cli("make", "--family", "ict_face", "--n", "4", "--seed", seed, "--out", str(tmp_path / name), "--quiet")
        assert r.returncode == 0, r.stderr
    a, b, c = (tree_bytes(tmp_path / n) for n in "abc")
    assert set(a) == {"dataset.json", "shapes.npz", "partials/partials.npz", "LICENSE-ICT-FaceKit-MIT.txt"}
    assert a == b
    assert a["shapes.npz"] != c["shapes.npz"] and a["partials/partials.npz"] == c["partials/partials.npz"]
    r = data_synth_cli("make", "--family", "ict_face", "--n", "4", "--faces", "1000", "--scans", "2", "--out", str(tmp_path / "d"))
    assert r.returncode == 2 and "options --faces, --scans do not apply to --family ict_face" in r.stderr


def test_python_api_refuses_procedural_options(tmp_path):
    with pytest.raises(ValueError, match="identities do not apply"):
        data_synth.make_dataset("ict_face", 5, 0, str(tmp_path), identities=2)
    with pytest.raises(ValueError, match="seed must be an integer >= 0"):
        data_synth.make_dataset("ict_face", 5, -1, str(tmp_path))
    with pytest.raises(ValueError, match="n must be >= 3"):
        data_synth.make_dataset("ict_face", 2, 0, str(tmp_path))
