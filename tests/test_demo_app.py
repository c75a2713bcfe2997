"""The demo's kernel-side logic (no browser): locality numbers, path safety, uploads, the app on
the shipped models (frames, model switching, mixing, saving) and the server's safety settings."""
from __future__ import annotations

import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pandas_nb.demo import server_settings, voila_argv
from pandas_nb.demo.app import DemoApp, output_path, read_mask_upload
from pandas_nb.metrics import displacement_outside


# ----------------------------------------------------------------------------- locality number
def test_output_path_stays_in_the_folder(tmp_path):
    out = tmp_path / "out"
    assert output_path(out, "a.npy", ".npy") == (out / "a.npy").resolve()
    assert output_path(out, "class/b", ".npy") == (out / "class" / "b.npy").resolve()
    assert output_path(out, "frames") == (out / "frames").resolve()
    for bad, match in [("../a.npy", "leaves"), ("sub/../../a.npy", "leaves"), (str(tmp_path / "a.npy"), "absolute"),
                       ("", "give a file name"), ("   ", "give a file name"), (".", "folder itself"),
                       ("a.txt", "must end in .npy"), ("a\x00.npy", "NUL")]:
        with pytest.raises(ValueError, match=match):
            output_path(out, bad, ".npy")
    out.mkdir()
    (out / "link").symlink_to(tmp_path)                      # a link that leads out of the folder
    with pytest.raises(ValueError, match="through a link"):
        output_path(out, "link/a.npy", ".npy")


def _npy(arr, **kw):
    buf = io.BytesIO()
    np.save(buf, arr, **kw)
    return buf.getvalue()


def test_read_mask_upload_messages():
    from pandas_nb.operators import icosphere

    V, F = icosphere(1)
    face = np.linspace(0, 1, len(F))
    assert np.allclose(read_mask_upload("m.npy", _npy(face.astype(np.float32)), F, len(V)), face, atol=1e-7)
    vertex = (V[:, 2] > 0).astype(float)
    assert np.allclose(read_mask_upload("v.npy", _npy(vertex), F, len(V)), vertex[F].mean(1))
    cases = [("m.txt", _npy(face), "a .npy array"),
             ("junk.npy", b"\x93NUMPY garbage", "junk.npy is not a readable .npy array"),
             ("obj.npy", _npy(np.array([{"a": 1}], dtype=object), allow_pickle=True), "obj.npy is not a readable"),
             ("short.npy", _npy(np.zeros(5)), "short.npy: mask has 5 values"),
             ("range.npy", _npy(2 * face), r"range.npy: mask values must lie in \[0, 1\]"),
             ("nan.npy", _npy(np.full(len(F), np.nan)), "nan.npy: mask holds NaN")]
    buf = io.BytesIO()
    np.savez(buf, a=face)
    cases.append(("arch.npy", buf.getvalue(), "archive"))
    for name, content, match in cases:
        with pytest.raises(ValueError, match=match):
            read_mask_upload(name, content, F, len(V))


# ----------------------------------------------------------------------------- the app
@pytest.fixture(scope="module")
def app(tmp_path_factory):
    return DemoApp(["hand", "body"], out_dir=tmp_path_factory.mktemp("demo_out"), n_steps=5)


@pytest.mark.slow
def test_frames_are_the_masked_interpolation(app):
    from pandas_nb.interpolate import Interpolator

    st, g = app.state, app.state.gallery
    assert g.name == "hand" and app.target == g.target_names[0]
    ref = Interpolator(st.model, (g.V, g.F), (g.target(app.target), g.F), mask=app.editor.mask_faces)
    for k, t in enumerate(app.ts):
        assert np.allclose(app.frame(k), ref.frame(t), atol=1e-9)
    app.t_slider.value = 0.5
    assert app.play.value == 2 and np.allclose(app.interp_view.V, ref.frame(0.5), atol=1e-9)
    d = displacement_outside(ref.frame(0.5), g.V, g.F, app.editor.mask_faces)
    assert app.last_locality == pytest.approx(d)
    assert f"{100 * d['mean_outside']:.3f}%" in app.locality.value
    assert f"{d['n_outside']} vertices" in app.locality.value
    assert 0 < d["n_outside"] < len(g.V) and d["mean_outside"] < 0.1 * d["mean_inside"]   # the edit is local
    app.play.value = 4
    assert app.t_slider.value == 1.0 and np.allclose(app.interp_view.V, ref.frame(1.0), atol=1e-9)


def test_mask_and_target_changes_redecode(app):
    from pandas_nb.interpolate import Interpolator

    g = app.state.gallery
    before = app.interp_view.V.copy()
    app.editor.radius_slider.value = 0.5 * app.editor.radius_slider.value
    ref = Interpolator(app.state.model, (g.V, g.F), (g.target(app.target), g.F), mask=app.editor.mask_faces)
    assert np.allclose(app.interp_view.V, ref.frame(app.t_slider.value), atol=1e-9)
    assert not np.allclose(app.interp_view.V, before)
    other = g.target_names[1]
    app.select_target(other)
    assert app.target_buttons[other].button_style == "info" and app.target_buttons[g.target_names[0]].button_style == ""
    assert np.allclose(app.target_view.V, g.target(other))
    ref = Interpolator(app.state.model, (g.V, g.F), (g.target(other), g.F), mask=app.editor.mask_faces)
    assert np.allclose(app.interp_view.V, ref.frame(app.t_slider.value), atol=1e-9)


def test_mixing_sums_the_region_codes(app):
    from pandas_nb.interpolate import encode

    st, g = app.state, app.state.gallery
    app.mixer.set(**{r: None for r in g.region_names})
    assert np.allclose(app.mixer.vertices, g.V, atol=1e-9)
    a, b = g.region_names[:2]
    ta, tb = g.target_names[2], g.target_names[3]
    app.mixer.set(**{a: ta, b: tb})
    za, zb = encode(st.model, (g.V, g.F), np.stack([g.target(ta), g.target(tb)]))
    Z = g.region(a)[:, None] * za + g.region(b)[:, None] * zb          # z_j = sum_i M_ij z_i
    assert np.allclose(app.mixer.vertices, st.interpolator.decode(Z), atol=1e-9)
    d = displacement_outside(app.mixer.vertices, g.V, g.F, np.clip(g.region(a) + g.region(b), 0, 1))
    assert f"{100 * d['mean_outside']:.3f}%" in app.mix_locality.value and "2 targets" in app.mix_locality.value


def test_save_mask_and_frames_for_the_command_line(app, tmp_path):
    from pandas_nb import cli
    from pandas_nb.frames import frame_names
    from pandas_nb.mesh import load_mesh

    path = app.save_mask("masks/index")
    assert path == app.out_dir / "masks" / "index.npy"
    assert np.array_equal(np.load(path), app.editor.mask_faces.astype(np.float32))
    assert app._guarded(app.save_mask, "../escape.npy") is False
    assert "leaves the output folder" in app.message.value and not (app.out_dir.parent / "escape.npy").exists()
    folder = app.save_frames("run1")
    meta = json.loads((folder / "frames.json").read_text())
    assert meta["files"] == frame_names(len(app.ts)) and meta["model"] == "hand"
    # the saved command decodes the same frames from the saved files
    cwd = os.getcwd()
    try:
        os.chdir(folder)
        assert cli.main(meta["command"].split()[3:]) == 0
    finally:
        os.chdir(cwd)
    for name in meta["files"]:
        X, _ = load_mesh(folder / name)
        Y, _ = load_mesh(folder / "frames_cli" / name)
        assert np.allclose(X, Y, atol=1e-5)


def test_upload_messages_on_the_page(app):
    g = app.state.gallery
    app._on_upload({"new": ({"name": "bad.npy", "content": memoryview(b"nope")},)})
    assert "bad.npy is not a readable .npy array" in app.message.value and app.editor.loaded is None
    assert app.upload.value == ()
    mask = np.zeros(len(g.F))
    mask[:50] = 1.0
    app._on_upload({"new": ({"name": "good.npy", "content": memoryview(_npy(mask))},)})
    assert app.editor.loaded_box.value and np.all(app.editor.mask_faces[:50] == 1.0)
    app.editor.loaded_box.value = False


@pytest.mark.slow
def test_switching_the_model(app):
    hand_state, hand_editor = app.state, app.editor
    app.model_dropdown.value = "body"
    g = app.state.gallery
    assert g.name == "body" and app.interp_view.V.shape == (len(g.V), 3)
    assert list(app.target_buttons) == g.target_names
    assert [b.description for b in app.editor.part_boxes] == g.part_names
    assert hand_editor.widget.comm is None                       # the old model's widgets are closed
    assert app.message.value.count("body: 2502 vertices")
    app.t_slider.value = 0.0
    assert np.allclose(app.interp_view.V, g.V, atol=1e-9)
    app.model_dropdown.value = "hand"
    assert app.state is hand_state                                # loaded once, kept
    from ipywidgets.widgets.widget import _instances

    app.model_dropdown.value = "body"
    live = len(_instances)
    app.model_dropdown.value = "hand"
    app.model_dropdown.value = "body"
    assert len(_instances) == live                                # a switch leaves no widgets behind
    with pytest.raises(ValueError, match="unknown model"):
        app.select_model("dragon")


def test_unknown_models_are_refused(tmp_path):
    with pytest.raises(ValueError, match="no model to show"):
        DemoApp([], out_dir=tmp_path)
    with pytest.raises(ValueError, match=r"no demo for \['dragon'\]: .* hand, body, face"):
        DemoApp(["dragon"], out_dir=tmp_path)


@pytest.mark.slow
def test_the_demo_does_not_need_data_synth(tmp_path):
    code = ("import sys; from pandas_nb.demo import app_from_environment; app = app_from_environment(); "
            "assert 'data_synth' not in sys.modules, 'data_synth imported'; print(app.models)")
    env = {**os.environ, "PANDAS_NB_DEMO_MODELS": "hand,face", "PANDAS_NB_DEMO_OUT": str(tmp_path),
           "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "['hand', 'face']"


# ----------------------------------------------------------------------------- the server
def test_server_listens_locally_and_needs_a_token_elsewhere():
    assert server_settings() == ("127.0.0.1", "")
    assert server_settings(token="abc") == ("127.0.0.1", "abc")
    host, token = server_settings(network=True)
    assert host == "0.0.0.0" and len(token) >= 32 and server_settings(network=True)[1] != token
    assert server_settings(host="192.168.1.5", token="secret") == ("192.168.1.5", "secret")
    assert len(server_settings(host="192.168.1.5")[1]) >= 32
    for kwargs, match in [({"network": True, "token": ""}, "needs a token"), ({"host": "10.0.0.2", "token": ""},
                          "needs a token"), ({"network": True, "host": "10.0.0.2"}, "cannot be combined"),
                          ({"token": "a b"}, "spaces")]:
        with pytest.raises(ValueError, match=match):
            server_settings(**kwargs)
    argv = voila_argv("127.0.0.1", 8866, "")
    assert "--Voila.ip=127.0.0.1" in argv and "--Voila.token=" in argv and "--Voila.port_retries=0" in argv
    assert "--template=pandas-nb" in argv and "--no-browser" in argv and argv[0].endswith("demo.ipynb")
    assert "--Voila.token=xyz" in voila_argv("0.0.0.0", 9000, "xyz", open_browser=True)
    with pytest.raises(ValueError, match="port"):
        voila_argv("127.0.0.1", 0, "")


def test_demo_command_errors(capsys, tmp_path):
    from pandas_nb import cli

    assert cli.main(["demo", "--models", "dragon", "--no-browser"]) == 2
    assert "no demo for ['dragon']" in capsys.readouterr().err
    assert cli.main(["demo", "--network", "--token", "", "--no-browser"]) == 2
    assert "needs a token" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert cli.main(["demo", "--out", str(tmp_path / "file"), "--no-browser"]) == 2
    assert "is not a folder" in capsys.readouterr().err
