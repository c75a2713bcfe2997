"""The command line: help, delegation, the interpolate command and its input errors."""

import subprocess
import sys

import pytest

from pandas_nb import checkpoint, cli


@pytest.mark.slow
def test_help_lists_commands():
    out = subprocess.run([sys.executable, "-m", "pandas_nb", "--help"], capture_output=True, text=True, check=True)
    assert "interpolate" in out.stdout and "train" in out.stdout


def test_train_is_delegated(monkeypatch):
    import types

    seen = []
    fake = types.ModuleType("pandas_nb.train")
    fake.cli_main = lambda argv: seen.append(list(argv)) or 0
    monkeypatch.setitem(sys.modules, "pandas_nb.train", fake)
    assert cli.main(["train", "--data", "D", "--out", "C.pt", "--steps", "3"]) == 0
    assert seen == [["--data", "D", "--out", "C.pt", "--steps", "3"]]


def test_interpolate_input_errors(tmp_path, capsys, sphere):
    from pandas_nb.mesh import save_mesh

    V, F = sphere(1)
    save_mesh(tmp_path / "s.obj", V, F)
    base = ["interpolate", "--ckpt", str(tmp_path / "missing.pt"), "--source", str(tmp_path / "s.obj"),
            "--target", str(tmp_path / "s.obj"), "--out", str(tmp_path / "out")]
    assert cli.main(base + ["--frames", "1"]) == 2
    assert "--frames must be >= 2" in capsys.readouterr().err
    assert cli.main(base + ["--frames", "3"]) == 2
    assert "missing.pt does not exist" in capsys.readouterr().err
    assert cli.main(base[:2] + ["nosuchname"] + base[3:] + ["--frames", "3"]) == 2
    assert "unknown checkpoint 'nosuchname'; available:" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.fixture()
def checkpoints(monkeypatch, tmp_path):
    """A random tiny model saved with :func:`pandas_nb.checkpoint.save_checkpoint` as the shipped
    checkpoint ``hand`` of a temporary checkpoint folder."""
    from conftest import random_model

    folder = tmp_path / "ckpts"
    model = checkpoint.load_checkpoint(checkpoint.save_checkpoint(folder / "hand.pt", random_model()))
    monkeypatch.setattr(checkpoint, "CHECKPOINT_DIR", folder)
    return model, folder


def test_interpolate_command_writes_sorted_frames(tmp_path, capsys, checkpoints, sphere):
    import json

    import numpy as np

    from pandas_nb.interpolate import Interpolator
    from pandas_nb.masks import mask_from_vertices
    from conftest import deform
    from pandas_nb.mesh import load_mesh, save_mesh

    model, folder = checkpoints
    V, F = sphere(2)
    save_mesh(tmp_path / "S.obj", V, F)
    save_mesh(tmp_path / "T.obj", deform(V, 0), F)
    mask = mask_from_vertices(F, len(V), np.flatnonzero(V[:, 2] > 0))
    np.save(tmp_path / "mask.npy", mask)
    out = tmp_path / "frames"
    argv = ["interpolate", "--ckpt", "hand", "--source", str(tmp_path / "S.obj"), "--target",
            str(tmp_path / "T.obj"), "--mask", str(tmp_path / "mask.npy"), "--frames", "5", "--out", str(out)]
    assert cli.main(argv) == 0
    assert "hand.pt" in json.loads((out / "frames.json").read_text())["ckpt"]
    files = sorted(out.glob("*.obj"))
    assert [f.name for f in files] == [f"frame_00{i}.obj" for i in range(5)]
    meta = json.loads((out / "frames.json").read_text())
    assert meta["t"] == [0.0, 0.25, 0.5, 0.75, 1.0] and meta["files"] == [f.name for f in files]
    assert meta["target_connectivity"] == "same as source"
    first, F0 = load_mesh(files[0])
    np.testing.assert_array_equal(F0, F)
    np.testing.assert_allclose(first, V, rtol=0, atol=1e-8)  # .obj keeps 9 significant digits
    V_file, _ = load_mesh(tmp_path / "S.obj")
    interp = Interpolator(model, (V_file, F), (load_mesh(tmp_path / "T.obj")[0], F), mask=mask)
    for f, t in zip(files, meta["t"]):
        np.testing.assert_allclose(load_mesh(f)[0], interp.frame(t), rtol=0, atol=1e-8)
    assert np.abs(load_mesh(files[-1])[0] - V).max() > 1e-3

    # a mask of the wrong length: exit status 2 and a message naming the problem
    np.save(tmp_path / "bad.npy", np.ones(len(F) + 1))
    bad = argv[:]
    bad[bad.index(str(tmp_path / "mask.npy"))] = str(tmp_path / "bad.npy")
    assert cli.main(bad) == 2
    err = capsys.readouterr().err
    assert f"has {len(F) + 1} values; the source mesh has {len(F)} faces and {len(V)} vertices" in err


@pytest.mark.slow
def test_interpolate_command_with_a_scan_target(tmp_path, checkpoints, sphere):
    import json

    import numpy as np

    from conftest import deform
    from pandas_nb.mesh import load_mesh, save_mesh

    V, F = sphere(2)
    Vs, Fs = sphere(3)
    save_mesh(tmp_path / "S.ply", V, F)
    save_mesh(tmp_path / "scan.obj", deform(Vs, 1), Fs)
    out = tmp_path / "o"
    argv = ["interpolate", "--ckpt", str(checkpoints[1] / "hand.pt"), "--source", str(tmp_path / "S.ply"), "--target",
            str(tmp_path / "scan.obj"), "--frames", "3", "--out", str(out), "--format", "off"]
    assert cli.main(argv) == 0
    files = sorted(out.glob("*.off"))
    assert len(files) == 3
    assert json.loads((out / "frames.json").read_text())["target_connectivity"].startswith("different")
    X, F1 = load_mesh(files[1])
    assert X.shape == V.shape and np.array_equal(F1, F)


def test_interpolate_command_from_a_start_pose_and_a_point_cloud(tmp_path, checkpoints, sphere):
    import json

    import numpy as np
    import trimesh

    from conftest import deform
    from pandas_nb.interpolate import Interpolator
    from pandas_nb.mesh import load_mesh, save_mesh

    model, folder = checkpoints
    V, F = sphere(2)
    save_mesh(tmp_path / "S.obj", V, F)
    save_mesh(tmp_path / "A.obj", deform(V, 1), F)
    save_mesh(tmp_path / "B.obj", deform(V, 0), F)
    out = tmp_path / "ab"
    argv = ["interpolate", "--ckpt", "hand", "--source", str(tmp_path / "S.obj"), "--start", str(tmp_path / "A.obj"),
            "--target", str(tmp_path / "B.obj"), "--frames", "3", "--out", str(out)]
    assert cli.main(argv) == 0
    meta = json.loads((out / "frames.json").read_text())
    assert meta["start"].endswith("A.obj") and meta["start_connectivity"] == "same as source"
    assert meta["alignment"] is None and meta["start_alignment"] is None  # registered poses are not aligned
    S, A, B = (load_mesh(tmp_path / f"{name}.obj")[0] for name in "SAB")
    ref = Interpolator(model, (S, F), (B, F), start=(A, F))
    for name, t in zip(meta["files"], meta["t"]):
        np.testing.assert_allclose(load_mesh(out / name)[0], ref.frame(t), rtol=0, atol=1e-8)
    # frame 0 is A's reconstruction on the source's mesh, not the source
    np.testing.assert_allclose(load_mesh(out / meta["files"][0])[0],
                               Interpolator(model, (S, F), (A, F)).frame(1.0), rtol=0, atol=1e-6)

    # a point cloud target (a .ply without faces), as given (--no-align)
    trimesh.PointCloud(deform(sphere(3)[0], 0)).export(tmp_path / "cloud.ply")
    out2 = tmp_path / "cloud"
    argv2 = ["interpolate", "--ckpt", "hand", "--source", str(tmp_path / "S.obj"), "--target",
             str(tmp_path / "cloud.ply"), "--frames", "2", "--out", str(out2), "--no-align"]
    assert cli.main(argv2) == 0
    meta2 = json.loads((out2 / "frames.json").read_text())
    assert meta2["target_connectivity"].startswith("point cloud") and meta2["alignment"] is None
    X, F1 = load_mesh(out2 / meta2["files"][1])
    assert X.shape == V.shape and np.array_equal(F1, F) and np.abs(X - V).max() > 1e-3
