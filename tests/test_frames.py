"""The frame folder: names that sort by time, and the meshes and frames.json written together."""

import json

import numpy as np
import pytest

from pandas_nb.frames import frame_names, write_frames
from pandas_nb.mesh import load_mesh


def test_frame_names_sort_by_time():
    for k in (2, 10, 1001):
        names = frame_names(k)
        assert len(set(names)) == k and sorted(names) == names


def test_write_frames_writes_every_frame_and_lists_them(tmp_path, sphere):
    V, F = sphere(1)
    frames = np.stack([V * (1 + t) for t in (0.0, 0.5, 1.0)])
    names = write_frames(tmp_path / "out", frames, F, {"t": [0.0, 0.5, 1.0]}, suffix=".ply")
    assert names == ["frame_000.ply", "frame_001.ply", "frame_002.ply"]
    meta = json.loads((tmp_path / "out" / "frames.json").read_text())
    assert meta == {"t": [0.0, 0.5, 1.0], "files": names}
    for name, X in zip(names, frames):
        Y, G = load_mesh(tmp_path / "out" / name)
        np.testing.assert_array_equal(G, F)
        np.testing.assert_allclose(Y, X, atol=1e-6)      # .ply stores float32
    with pytest.raises(ValueError, match="files"):
        write_frames(tmp_path / "again", frames, F, {"files": []})
