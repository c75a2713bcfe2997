"""Command line and shipped-checkpoint names."""

import subprocess
import sys

import pytest

from pandas_nb import cli
from pandas_nb.pretrained import SHIPPED, available, pretrained, resolve_checkpoint


def test_pretrained_names(tmp_path):
    (tmp_path / "hand.pt").write_bytes(b"x")
    (tmp_path / "mine.pt").write_bytes(b"y")
    assert available(tmp_path) == sorted(set(SHIPPED) | {"mine"})
    assert pretrained("hand", tmp_path) == tmp_path / "hand.pt"
    assert pretrained("mine", tmp_path) == tmp_path / "mine.pt"
    with pytest.raises(ValueError, match="unknown checkpoint 'cat'; available: body, face, hand, mine"):
        pretrained("cat", tmp_path)
    with pytest.raises(FileNotFoundError, match="'body' is known but .*body.pt is missing"):
        pretrained("body", tmp_path)
    with pytest.raises(ValueError, match="bare name"):
        pretrained("../hand", tmp_path)


def test_package_level_pretrained_is_the_function():
    import pandas_nb

    assert pandas_nb.pretrained is pretrained


def test_resolve_checkpoint(tmp_path):
    f = tmp_path / "model.pt"
    f.write_bytes(b"x")
    assert resolve_checkpoint(f) == f
    assert resolve_checkpoint(str(f)) == f
    (tmp_path / "face.pt").write_bytes(b"x")
    assert resolve_checkpoint("face", tmp_path) == tmp_path / "face.pt"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        resolve_checkpoint(tmp_path / "nope.pt")
    with pytest.raises(ValueError, match="unknown checkpoint"):
        resolve_checkpoint("nope", tmp_path)


def test_frame_names_sort_by_time():
    for k in (2, 10, 1001):
        names = cli.frame_names(k)
        assert len(set(names)) == k and sorted(names) == names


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


def test_interpolate_input_errors(tmp_path, capsys):
    from pandas_nb.mesh import save_mesh
    from pandas_nb.operators import icosphere

    V, F = icosphere(1)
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
