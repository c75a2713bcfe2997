"""pandas_nb.viz.embed: what a page without a kernel needs to show a viewer (widget state, links,
a player's frames), checked against the viewers' own buffers (no kernel, no browser)."""
import base64
import json

import numpy as np
import pytest

from pandas_nb.viz import CodeExplorer, InterpolationPlayer, MaskEditor, plot, plot_row
from pandas_nb.viz.embed import FRAME_BUDGET, describe, harvest, json_safe, player_frames


def _floats(b64, shape):
    return np.frombuffer(base64.b64decode(b64), dtype="<f4").reshape(shape)


def _closed(state):
    """Every ``IPY_MODEL_`` reference of the state names a model that the state holds."""
    text = json.dumps(state)
    ids = {part[:32] for part in text.split("IPY_MODEL_")[1:]}
    return ids <= set(state)


def _links(state):
    return [m["state"] for m in state.values() if m["model_name"] == "LinkModel"]


def test_view_state_is_closed_valid_json_and_links_the_wireframe(sphere):
    V, F = sphere()
    v = plot(V, F, V[:, 2])
    d = describe(v)
    assert d["kind"] == "view" and d["object"] == "Viewer" and d["model_id"] == v.widget.model_id
    state = d["state"]
    assert v.widget.model_id in state and v.position_attribute.model_id in state and v.camera.model_id in state
    assert _closed(state)
    json.dumps(state, allow_nan=False)          # OrbitControls' infinite limits are sent as "inf"
    links = _links(state)
    assert links == [{"source": [f"IPY_MODEL_{v.wireframe_box.model_id}", "value"],
                      "target": [f"IPY_MODEL_{v.wire.model_id}", "visible"]}]
    # the buffer in the state is the one the view draws
    pos = state[v.position_attribute.model_id]
    assert pos["state"]["array"]["shape"] == [len(V), 3]
    np.testing.assert_array_equal(_floats(pos["buffers"][0]["data"], (len(V), 3)), V.astype(np.float32))


def test_row_links_one_checkbox_to_every_view(sphere):
    V, F = sphere()
    row = plot_row([(V, F), (V + 1, F)], titles=["a", "b"])
    d = describe(row)
    assert d["kind"] == "view" and d["model_id"] == row.widget.model_id and _closed(d["state"])
    targets = sorted(link["target"][0] for link in _links(d["state"]))
    assert targets == sorted(f"IPY_MODEL_{v.wire.model_id}" for v in row.viewers)
    assert row.camera.model_id in d["state"]


def test_player_frames_are_the_players_frames(sphere):
    V, F = sphere()
    frames = np.stack([V * (1 + 0.1 * k) for k in range(7)])
    p = InterpolationPlayer(V, F, frames=frames)
    d = describe(p)
    assert d["kind"] == "player" and d["model_id"] == p.widget.model_id and _closed(d["state"])
    spec = d["player"]
    assert spec["slider"] == p.t_slider.model_id and spec["play"] == p.play.model_id
    assert spec["attribute"] == p.viewer.position_attribute.model_id and spec["faces"] is None
    assert spec["shape"] == [7, len(V)] and spec["t"] == pytest.approx(np.linspace(0, 1, 7).tolist())
    np.testing.assert_array_equal(_floats(spec["frames"], (7, len(V), 3)), frames.astype(np.float32))
    for name in ("slider", "play", "attribute"):
        assert spec[name] in d["state"]


def test_player_frames_fit_the_budget_and_keep_both_ends(sphere):
    V, F = sphere()
    calls = []

    def decode(t):
        calls.append(t)
        return V * (1 + t)

    p = InterpolationPlayer(V, F, decode=decode, n_steps=21, lookahead=0)
    spec = player_frames(p, budget=5 * V.size * 4)                 # room for 5 frames of 21
    assert spec["shape"] == [5, len(V)] and spec["t"] == pytest.approx([0, 0.25, 0.5, 0.75, 1])
    got = _floats(spec["frames"], (5, len(V), 3))
    np.testing.assert_allclose(got, np.stack([V * (1 + t) for t in spec["t"]]), rtol=1e-6)
    assert player_frames(p, budget=1)["t"] == [0.0, 1.0]           # never fewer than the two ends
    assert len(player_frames(p, budget=FRAME_BUDGET)["t"]) == 21
    with pytest.raises(ValueError, match="budget"):
        player_frames(p, budget=0)


def test_player_with_face_colours_embeds_its_faces(sphere):
    V, F = sphere()
    p = InterpolationPlayer(V, F, frames=np.stack([V, 2 * V]), c=np.random.default_rng(0).random((len(F), 3)))
    spec = describe(p)["player"]
    faces = np.frombuffer(base64.b64decode(spec["faces"]), dtype="<i4").reshape(-1, 3)
    np.testing.assert_array_equal(faces, F)
    # the page writes frame k's vertices V[F] into the unrolled buffer: the layout the view uses
    np.testing.assert_array_equal(p.viewer.position_attribute.array, V[faces].reshape(-1, 3).astype(np.float32))


def test_smooth_player_and_kernel_widgets_are_pictures(sphere):
    V, F = sphere()
    smooth = InterpolationPlayer(V, F, frames=np.stack([V, 2 * V]), flat=False)
    assert describe(smooth)["kind"] == "picture"
    with pytest.raises(ValueError, match="smooth-shaded"):
        player_frames(smooth)
    editor = MaskEditor(V, F, radius=0.5)
    d = describe(editor)
    assert d == {"kind": "picture", "object": "MaskEditor", "reason": "the mask editor computes the mask in Python"}
    explorer = CodeExplorer(V, F, lambda z: V + z[0], np.zeros(2), np.eye(2), np.ones(2), n_sliders=1)
    assert describe(explorer)["reason"].startswith("the code explorer")
    assert describe(object())["kind"] == "picture"


def test_harvest_describes_the_widgets_among_the_cells_values(sphere, monkeypatch):
    V, F = sphere()
    shown = []
    monkeypatch.setattr("IPython.display.display", lambda obj, raw=False: shown.append((obj, raw)))
    v = plot(V, F)
    harvest({1: 3.5, 2: v, 4: "text", 5: MaskEditor(V, F, radius=0.5)})
    (bundle, raw), = shown
    found = bundle["application/vnd.pandas-nb.embed+json"]
    assert raw and sorted(found) == ["2", "5"]
    assert found["2"]["model_id"] == v.widget.model_id and found["5"]["kind"] == "picture"


def test_json_safe_replaces_infinite_floats_only():
    assert json_safe({"a": [1.0, float("nan"), {"b": -float("inf")}], "c": "inf", "d": 2}) == \
        {"a": [1.0, "nan", {"b": "-inf"}], "c": "inf", "d": 2}
