"""Real-browser test of the notebooks: JupyterLab + headless Chromium through Playwright.

Every saved notebook under ``notebooks/`` is first opened *trusted* (signed with ``jupyter trust`` in
the test's Jupyter data dir) and *without running it*: the saved pictures must show (every
``image/png`` output as a loaded image) and no widget error may appear ("Error displaying widget:
model not found" is what a trusted notebook with widget views but no widget state shows).

Then, for every notebook that displays 3D widgets (a code cell calls an interactive
viewer, ``viz.plot(...)``, ``viz.MaskEditor(...)``, ...) the test opens it in JupyterLab, runs all
cells and asserts that

- no cell raised and no output shows a widget error ("Click to show javascript error", "Error
  displaying widget"), and the browser console has no error from our code (widgets, three.js),
- every visible 3D canvas draws: a sizeable fraction of its pixels differ from the background,
  and none at its edge (the camera fit keeps the whole mesh in view),
- dragging each slider handle changes the drawn pixels of a 3D view of the same output,
- setting each slider's value from the kernel changes the drawn pixels of some 3D view,
- orbiting the first view of a row with linked cameras turns the other views of the row,
- double-clicking the mesh of each mask editor (a pythreejs Picker) moves its ball and the colours.

Screenshots go to ``artifacts/browser/`` (gitignored). The browser is Debian's ``chromium``
(``/usr/bin/chromium``); where it or the Python ``playwright`` package is missing the test is
skipped with the reason, except under CI (``CI=true``), where that is a failure.

Notes on the set-up (see shared BROWSER notes): Jupyter's config/data/runtime/IPython dirs live in
a temporary folder; the server runs with ``--allow-root`` on a free port, no token, the notebook's
windowing off (so every output is laid out), and ``PYTHONPATH`` starting with the repository root
so the kernel imports this checkout whether or not the package is pip-installed.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
from _browser_fixtures import (CHANGED_FRACTION, CONSOLE_NOISE, DRAWN_FRACTION, REPO, WIDGET_ERRORS,
                               border_pixels, changed_fraction, drag_handle, drawn_fraction, free_port, http,
                               jupyter_env, launch, mesh_pixel, pixels, require_browser)

pytestmark = [pytest.mark.browser, pytest.mark.timeout(600)]

ARTIFACTS = REPO / "artifacts" / "browser"


#: the interactive viewers of pandas_nb.viz (static PNG renderers do not count)
WIDGET_FACTORIES = ("plot", "plot_row", "Viewer", "Row", "InterpolationPlayer", "MaskEditor", "PoseMixer",
                    "CodeExplorer")
_WIDGET_CALL = re.compile(r"\bviz\.(?:%s)\(" % "|".join(WIDGET_FACTORIES))


def widget_notebooks():
    """Notebooks under notebooks/ that display 3D widgets: a code cell calls one of the interactive
    viewers as ``viz.<name>(`` (the course imports ``from pandas_nb import viz``). Other widget
    outputs, such as tqdm progress bars, do not make a notebook a widget notebook."""
    found = []
    for path in sorted((REPO / "notebooks").glob("*.ipynb")):
        nb = json.loads(path.read_text(encoding="utf-8"))
        code = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
        if _WIDGET_CALL.search(code):
            found.append(path)
    return found


def saved_notebooks():
    """Every notebook of the course (``notebooks/*.ipynb``)."""
    return sorted((REPO / "notebooks").glob("*.ipynb"))


def saved_pictures(path):
    """Number of outputs of the saved notebook at ``path`` that carry an ``image/png``."""
    nb = json.loads(path.read_text(encoding="utf-8"))
    return sum("image/png" in out.get("data", {}) for cell in nb["cells"] if cell["cell_type"] == "code"
               for out in cell.get("outputs", []))


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A JupyterLab server on a free localhost port rooted at the repository; yields its URL."""
    exe = require_browser("jupyterlab")
    home = tmp_path_factory.mktemp("jupyter")
    env = jupyter_env(home)
    # lay out every cell (no windowing), never autosave (the committed notebooks keep their
    # outputs), no news pop-up over the page
    for plugin, values in [("notebook-extension/tracker", {"windowingMode": "none"}),
                           ("docmanager-extension/plugin", {"autosave": False}),
                           ("apputils-extension/notification", {"fetchNews": "false"})]:
        folder, name = plugin.split("/")
        path = home / "settings" / "@jupyterlab" / folder
        path.mkdir(parents=True, exist_ok=True)
        (path / f"{name}.jupyterlab-settings").write_text(json.dumps(values))
    env.setdefault("PANDAS_NB_FAST", "1")
    port = free_port()
    cmd = [sys.executable, "-m", "jupyter", "lab", "--no-browser", f"--port={port}",
           "--ServerApp.ip=127.0.0.1", "--ServerApp.token=", "--ServerApp.password=",
           "--ServerApp.disable_check_xsrf=True", "--LabApp.expose_app_in_browser=True",
           f"--ServerApp.root_dir={REPO}", "--ServerApp.open_browser=False"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        cmd.append("--allow-root")
    # sign every notebook in this server's data dir: they open trusted, as after a teacher's run
    subprocess.run([sys.executable, "-m", "jupyter", "trust", *map(str, saved_notebooks())], env=env, check=True,
                   capture_output=True)
    log = open(home / "server.log", "wb")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=str(REPO))
    url = f"http://127.0.0.1:{port}"
    deadline = time.time() + 60
    while True:
        try:
            http(url + "/api/status")
            break
        except OSError:
            if proc.poll() is not None or time.time() > deadline:
                proc.kill()
                log.close()
                raise RuntimeError("JupyterLab did not start:\n" + (home / "server.log").read_text()[-3000:])
            time.sleep(0.5)
    try:
        yield {"url": url, "chromium": exe, "log": home / "server.log"}
    finally:
        try:
            for s in http(url + "/api/sessions") or []:
                http(f"{url}/api/sessions/{s['id']}", method="DELETE")
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
            log.close()
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            shutil.copy(home / "server.log", ARTIFACTS / "jupyter-server.log")


@pytest.fixture(scope="module")
def browser(lab):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = launch(pw, lab["chromium"])
        try:
            yield b
        finally:
            b.close()


# ---------------------------------------------------------------------------- JupyterLab helpers
JS_READY = """() => {
  const app = window.jupyterapp; if (!app) return false;
  const w = app.shell.currentWidget;
  if (!w || !w.sessionContext || !w.sessionContext.session || !w.sessionContext.session.kernel) return false;
  return w.sessionContext.session.kernel.connectionStatus === 'connected' && w.content && w.content.widgets.length > 0;
}"""
JS_DONE = """() => {
  const w = window.jupyterapp.shell.currentWidget;
  const k = w.sessionContext.session.kernel;
  const code = w.content.widgets.filter(c => c.model.type === 'code');
  return k.status === 'idle' && code.every(c => c.model.executionCount !== null && !c.hasClass('jp-mod-pending'));
}"""
JS_ERRORS = """() => {
  const w = window.jupyterapp.shell.currentWidget;
  const errs = [];
  w.content.widgets.forEach((c, i) => {
    if (c.model.type !== 'code') return;
    const outs = c.model.outputs.toJSON();
    outs.forEach(o => { if (o.output_type === 'error') errs.push(`cell ${i}: ${o.ename}: ${o.evalue}`); });
  });
  return errs;
}"""
JS_EXEC = """async (code) => {
  const k = window.jupyterapp.shell.currentWidget.sessionContext.session.kernel;
  const fut = k.requestExecute({code: code, silent: false, store_history: false});
  let text = '';
  fut.onIOPub = (msg) => {
    if (msg.header.msg_type === 'stream' && msg.content.name === 'stdout') text += msg.content.text;
    if (msg.header.msg_type === 'error') text += 'ERROR ' + msg.content.ename + ': ' + msg.content.evalue;
  };
  await fut.done;
  return text;
}"""
PY_SLIDERS = """
import ipywidgets as _w, json as _j
from ipywidgets.widgets.widget import _instances as _inst
_sl = sorted((x for x in list(_inst.values()) if isinstance(x, (_w.FloatSlider, _w.IntSlider))
              and x.comm is not None), key=lambda x: x.model_id)
print(_j.dumps([x.model_id for x in _sl]))
"""
PY_RENDERERS = """
import pythreejs as _p3
from ipywidgets.widgets.widget import _instances as _inst
print(sum(isinstance(x, _p3.Renderer) and x.comm is not None for x in list(_inst.values())))
"""
PY_EDITORS = """
import json as _j
from pandas_nb.viz import MaskEditor as _ME
print(_j.dumps([[k, -1 if v.center is None else int(v.center)] for k, v in list(globals().items())
                if isinstance(v, _ME) and not k.startswith("_")]))
"""
PY_SET = """
from ipywidgets.widgets.widget import _instances as _inst
_x = _inst[{mid!r}]
_x.value = type(_x.value)(_x.min + (0.8 if (_x.value - _x.min) < 0.5 * (_x.max - _x.min) else 0.2) * (_x.max - _x.min))
print(_x.value)
"""


def _canvases(page):
    return page.locator("div.jupyter-widget.jupyter-threejs canvas >> visible=true")


def _views(page):
    # one element per 3D view; pythreejs keeps at most 8 live WebGL canvases and shows the
    # others as a frozen image until they draw again, so screenshot the view, not the canvas
    return page.locator("div.jupyter-widget.jupyter-threejs >> visible=true")


def _shots(page, scope=None):
    loc = (scope or page).locator("div.jupyter-widget.jupyter-threejs >> visible=true")
    shots = []
    for i in range(loc.count()):
        el = loc.nth(i)
        el.scroll_into_view_if_needed()
        shots.append(pixels(el.screenshot()))
    return shots


def _wait_change(page, before, scope=None, timeout=8.0):
    """Poll the views (of ``scope``, default the page) until one changed by CHANGED_FRACTION;
    return the largest change."""
    deadline = time.time() + timeout
    best = 0.0
    while time.time() < deadline:
        page.wait_for_timeout(300)
        after = _shots(page, scope)
        best = max(changed_fraction(a, b) for a, b in zip(before, after)) if after else 0.0
        if best >= CHANGED_FRACTION:
            break
    return best


JS_OPENED = """() => {
  const app = window.jupyterapp; if (!app) return false;
  const w = app.shell.currentWidget;
  return !!(w && w.content && w.content.widgets && w.content.widgets.length > 0 && w.context && w.context.isReady);
}"""
JS_IMAGES = """() => {
  const imgs = Array.from(document.querySelectorAll('.jp-Notebook .jp-OutputArea-output img'));
  return {total: imgs.length, loaded: imgs.filter(i => i.complete && i.naturalWidth > 0).length};
}"""
JS_TRUSTED = """() => {
  const w = window.jupyterapp.shell.currentWidget;
  return w.content.widgets.filter(c => c.model.type === 'code').every(c => c.model.trusted);
}"""


def _close(page, ctx) -> None:
    """Shut the notebook's kernel down from the page, then close the browser context."""
    try:
        page.evaluate("() => window.jupyterapp && window.jupyterapp.shell.currentWidget && "
                      "window.jupyterapp.shell.currentWidget.sessionContext.shutdown()")
    except Exception as err:  # the page may already be gone; the server fixture deletes sessions
        print(f"kernel shutdown from the page failed: {err}")
    ctx.close()


@pytest.mark.parametrize("notebook", saved_notebooks(), ids=lambda p: p.name)
def test_saved_notebook_opens_clean(lab, browser, notebook):
    """Opened trusted and not run, a saved notebook shows all its pictures and no widget error."""
    name = notebook.stem
    expected = saved_pictures(notebook)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = ctx.new_page()
    try:
        page.goto(f"{lab['url']}/lab/tree/{notebook.relative_to(REPO).as_posix()}?reset", wait_until="domcontentloaded")
        page.wait_for_function(JS_OPENED, timeout=60_000, polling=250)
        assert page.evaluate(JS_TRUSTED), "the notebook did not open trusted (jupyter trust in the test's data dir)"
        deadline, seen = time.time() + 30, {}
        while time.time() < deadline:
            seen = page.evaluate(JS_IMAGES)
            if seen["loaded"] >= expected:
                break
            page.wait_for_timeout(250)
        page.screenshot(path=str(ARTIFACTS / f"{name}_saved.png"), full_page=True)
        body = page.locator(".jp-Notebook").inner_text()
        shown = {e: body.count(e) for e in WIDGET_ERRORS if e in body}
        assert not shown, f"widget errors in the saved outputs (times shown): {shown}"
        assert seen["total"] == expected and seen["loaded"] == expected, \
            f"{seen['loaded']} of {seen['total']} pictures loaded, the saved notebook has {expected}"
    finally:
        _close(page, ctx)


@pytest.mark.parametrize("notebook", widget_notebooks(), ids=lambda p: p.name)
def test_notebook_widgets_render_and_respond(lab, browser, notebook):
    name = notebook.stem
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = ctx.new_page()
    console = []
    report = {"drawn": [], "drag_changed": [], "kernel_set_changed": []}
    page.on("console", lambda m: console.append((m.type, m.text)))
    page.on("pageerror", lambda e: console.append(("pageerror", str(e))))
    try:
        rel = notebook.relative_to(REPO).as_posix()
        page.goto(f"{lab['url']}/lab/tree/{rel}?reset", wait_until="domcontentloaded")
        page.wait_for_function(JS_READY, timeout=90_000, polling=500)
        page.evaluate("() => window.jupyterapp.commands.execute('notebook:clear-all-cell-outputs')")
        page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
        page.wait_for_timeout(1000)
        page.wait_for_function(JS_DONE, timeout=240_000, polling=500)
        page.wait_for_timeout(2500)           # let the widget views render
        page.screenshot(path=str(ARTIFACTS / f"{name}_full.png"), full_page=True)

        errors = page.evaluate(JS_ERRORS)
        assert not errors, f"cells raised: {errors}"
        body = page.locator(".jp-Notebook").inner_text()
        shown = [e for e in WIDGET_ERRORS if e in body]
        assert not shown, f"widget errors in the outputs: {shown}"

        assert _canvases(page).count() > 0, "no visible 3D canvas"
        n_views = _views(page).count()
        expected = int(page.evaluate(JS_EXEC, PY_RENDERERS).strip().splitlines()[-1])
        assert n_views >= expected, f"{n_views} 3D views on the page, the kernel made {expected} renderers"
        shots = _shots(page)
        for i, img in enumerate(shots):
            from PIL import Image

            Image.fromarray(img.astype(np.uint8)).save(ARTIFACTS / f"{name}_view{i}.png")
            frac = drawn_fraction(img)
            report["drawn"].append(round(frac, 4))
            assert DRAWN_FRACTION < frac < 0.9, \
                f"3D view {i}: {100 * frac:.1f}% non-background pixels (a mesh on a plain background expected)"
            assert border_pixels(img) == 0, f"3D view {i}: the mesh reaches the edge of the view (cut off)"

        # drag every slider handle
        handles = page.locator(".noUi-handle >> visible=true")
        n_handles = handles.count()
        assert n_handles > 0, "no slider in a widget notebook"
        for i in range(n_handles):
            h = handles.nth(i)
            # the views of the same output (the widget this slider belongs to)
            scope = h.locator("xpath=ancestor::div[contains(@class,'jp-OutputArea-output')][1]")
            assert scope.locator("div.jupyter-widget.jupyter-threejs").count() > 0, \
                f"slider {i} is not in an output with a 3D view"
            before = _shots(page, scope)           # (scrolls the page: measure the handle after)
            drag_handle(page, h)
            change = _wait_change(page, before, scope)
            report["drag_changed"].append(round(change, 4))
            page.screenshot(path=str(ARTIFACTS / f"{name}_drag{i}.png"))
            assert change >= CHANGED_FRACTION, \
                f"dragging slider {i} changed only {100 * change:.2f}% of the pixels of any 3D view"

        # set every slider from the kernel
        out = page.evaluate(JS_EXEC, PY_SLIDERS)
        ids = json.loads(out.strip().splitlines()[-1])
        assert len(ids) >= n_handles, f"kernel knows {len(ids)} sliders, page shows {n_handles}"
        for i, mid in enumerate(ids):
            before = _shots(page)
            res = page.evaluate(JS_EXEC, PY_SET.format(mid=mid))
            assert "ERROR" not in res, res
            change = _wait_change(page, before)
            report["kernel_set_changed"].append(round(change, 4))
            page.screenshot(path=str(ARTIFACTS / f"{name}_kernel{i}.png"))
            assert change >= CHANGED_FRACTION, \
                f"setting slider {mid} from the kernel changed only {100 * change:.2f}% of the pixels"

        # linked cameras: orbiting the first view of a row turns the others too
        rows = page.locator(".pandas-nb-linked")
        for i in range(rows.count()):
            row = rows.nth(i)
            views = row.locator("div.jupyter-widget.jupyter-threejs")
            if views.count() < 2:
                continue
            before = _shots(page, row)
            first = views.nth(0)
            first.scroll_into_view_if_needed()
            box = first.bounding_box()
            cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            page.mouse.move(cx, cy)
            page.mouse.down()
            page.mouse.move(cx + 0.3 * box["width"], cy, steps=8)
            page.mouse.up()
            deadline, others = time.time() + 8, 0.0
            while time.time() < deadline:
                page.wait_for_timeout(300)
                after = _shots(page, row)
                others = min(changed_fraction(a, b) for a, b in zip(before[1:], after[1:]))
                if others >= CHANGED_FRACTION:
                    break
            report["orbit_linked_changed"] = report.get("orbit_linked_changed", []) + [round(others, 4)]
            page.screenshot(path=str(ARTIFACTS / f"{name}_orbit{i}.png"))
            assert others >= CHANGED_FRACTION, \
                f"orbiting view 0 of linked row {i} changed the other views by only {100 * others:.2f}%"

        # mask editors: a double-click on the mesh (pythreejs Picker) moves the ball's centre
        editors = json.loads(page.evaluate(JS_EXEC, PY_EDITORS).strip().splitlines()[-1])
        views = page.locator(".pandas-nb-mask-editor div.jupyter-widget.jupyter-threejs >> visible=true")
        assert views.count() == len(editors), f"{views.count()} mask editor views, {len(editors)} editors"
        for i, (var, centre) in enumerate(editors):
            view = views.nth(i)
            before = _shots(page, view.locator("xpath=.."))
            view.scroll_into_view_if_needed()
            x, y = mesh_pixel(before[0])                    # a pixel on the mesh near its middle
            box = view.bounding_box()
            page.mouse.dblclick(box["x"] + x, box["y"] + y)
            new = centre
            for _ in range(20):
                page.wait_for_timeout(300)
                new = int(page.evaluate(JS_EXEC, f"print({var}.center if {var}.center is not None else -1)")
                          .strip().splitlines()[-1])
                if new != centre:
                    break
            assert new != centre, f"double-clicking the mesh of {var} did not move the ball (centre {centre})"
            change = _wait_change(page, before, view.locator("xpath=.."))
            report["pick_changed"] = report.get("pick_changed", []) + [round(change, 4)]
            page.screenshot(path=str(ARTIFACTS / f"{name}_pick{i}.png"))
            assert change >= CHANGED_FRACTION, f"picking on {var} changed only {100 * change:.2f}% of the pixels"

        ours = [(t, m) for t, m in console if t in ("error", "pageerror")
                and not any(k in m for k in CONSOLE_NOISE)]
        assert not ours, f"console errors: {ours[:5]}"
    finally:
        (ARTIFACTS / f"{name}_pixels.json").write_text(json.dumps(report, indent=1))
        (ARTIFACTS / f"{name}_console.log").write_text("\n".join(f"[{t}] {m}" for t, m in console))
        _close(page, ctx)
