"""Real-browser test of the classroom demo: ``bash scripts/demo.sh`` served by Voilà, driven by
headless Chromium through Playwright.

The server is started exactly as a user starts it (``scripts/demo.sh --no-browser --port P
--out DIR``, with ``PANDAS_NB_PYTHON`` naming this interpreter and ``PYTHONPATH`` this checkout),
then the tests, in order, check that

- the page loads with no widget error, no console error, no request to another host, and no code;
- every 3D view draws (mask, interpolation, target, mixed pose);
- dragging the t slider and the radius slider changes the pixels of the views;
- a double-click on the mask view moves the geodesic ball (its centre vertex and the colours);
- a file name that leaves the output folder and a malformed upload get a message on the page;
- switching the model redraws every view;
- a page that is left gives its kernel back, and the class's pool fills again.

Screenshots, the console log and the time to the first view go to ``artifacts/demo/``
(gitignored); ``first_view.png`` is the README's ``docs/demo.png``. Without Chromium or
Playwright the tests are skipped with the reason, except under ``CI=true``, where that is a
failure.
"""
from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from urllib.parse import urlparse

import numpy as np
import pytest
from _browser_fixtures import (CHANGED_FRACTION, CONSOLE_NOISE, DRAWN_FRACTION, REPO, WIDGET_ERRORS,
                               border_pixels, changed_fraction, drag_handle, drawn_box_centre, drawn_fraction,
                               free_port, jupyter_env, launch, mesh_pixel, pixels, port_open, require_browser,
                               stop)

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

ARTIFACTS = REPO / "artifacts" / "demo"
VIEWS = ("mask", "interp", "target", "mix")
PAGE_ERRORS = (*WIDGET_ERRORS, "There was an error when executing", "Traceback")


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium, started before the server (a user's browser is open already)."""
    from playwright.sync_api import sync_playwright

    exe = require_browser("voila")
    with sync_playwright() as pw:
        b = launch(pw, exe)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def server(browser, tmp_path_factory):
    """``bash scripts/demo.sh`` on a free port; yields its URL, output folder and start time."""
    home = tmp_path_factory.mktemp("demo")
    env = jupyter_env(home / "jupyter")
    env["PANDAS_NB_PYTHON"] = sys.executable
    out = home / "out"
    port = free_port()
    log = open(home / "server.log", "wb")
    t0 = time.time()
    proc = subprocess.Popen(["bash", str(REPO / "scripts" / "demo.sh"), "--no-browser", "--port", str(port),
                             "--out", str(out)], env=env, stdout=log, stderr=subprocess.STDOUT, cwd=str(home),
                            start_new_session=True)
    try:
        deadline = time.time() + 60
        while not port_open(port):
            if proc.poll() is not None or time.time() > deadline:
                raise RuntimeError("the demo server did not start:\n" + (home / "server.log").read_text()[-3000:])
            time.sleep(0.1)
        yield {"url": f"http://127.0.0.1:{port}/", "out": out, "t0": t0, "listening_s": time.time() - t0,
               "log": home / "server.log"}
    finally:
        stop(proc)
        log.close()
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        (ARTIFACTS / "server.log").write_bytes((home / "server.log").read_bytes())


@pytest.fixture(scope="module")
def page(browser, server):
    """The demo page, loaded; collects console messages and requests."""
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    ctx = browser.new_context(viewport={"width": 1400, "height": 1200})
    p = ctx.new_page()
    p.console, p.requests = [], []
    p.on("console", lambda m: p.console.append((m.type, m.text)))
    p.on("pageerror", lambda e: p.console.append(("pageerror", str(e))))
    p.on("request", lambda r: p.requests.append(r.url))
    try:
        p.goto(server["url"], wait_until="domcontentloaded")
        p.wait_for_selector(".pandas-nb-demo-mix-view canvas", timeout=120_000)
        deadline = time.time() + 30
        while time.time() < deadline and min(drawn_fraction(img) for img in shots(p).values()) <= DRAWN_FRACTION:
            p.wait_for_timeout(200)
        timing = {"listening_s": round(server["listening_s"], 2),
                  "first_view_s": round(time.time() - server["t0"], 2)}
        (ARTIFACTS / "timing.json").write_text(json.dumps(timing, indent=1) + "\n")
        print(f"demo: server listening after {timing['listening_s']} s, first view drawn "
              f"{timing['first_view_s']} s after start")
        p.screenshot(path=str(ARTIFACTS / "page.png"), full_page=True)
        top = p.locator(".pandas-nb-demo").first.bounding_box()
        bottom = p.locator(".pandas-nb-demo-mix-view").first.bounding_box()
        p.screenshot(path=str(ARTIFACTS / "first_view.png"), full_page=True,      # the README's picture
                     clip={"x": top["x"], "y": top["y"], "width": top["width"],
                           "height": bottom["y"] + bottom["height"] - top["y"]})
        yield p
    finally:
        (ARTIFACTS / "console.log").write_text("\n".join(f"[{t}] {m}" for t, m in p.console))
        ctx.close()


def view(page, name):
    return page.locator(f".pandas-nb-demo-{name}-view div.jupyter-widget.jupyter-threejs").first


def shots(page):
    """{view name: screenshot pixels} of the four 3D views."""
    out = {}
    for name in VIEWS:
        el = view(page, name)
        el.scroll_into_view_if_needed()
        out[name] = pixels(el.screenshot())
    return out


def wait_change(page, before, names, timeout=10.0):
    """Poll until one of the views ``names`` changed by CHANGED_FRACTION; {name: change}."""
    deadline = time.time() + timeout
    change = {}
    while time.time() < deadline:
        page.wait_for_timeout(250)
        after = shots(page)
        change = {n: changed_fraction(before[n], after[n]) for n in names}
        if max(change.values()) >= CHANGED_FRACTION:
            break
    return change


def text(page, css):
    return page.locator(css).first.inner_text()


def test_page_loads_without_errors_or_code(page):
    body = page.locator("body").inner_text()
    shown = [e for e in PAGE_ERRORS if e in body]
    assert not shown, f"errors on the page: {shown}"
    assert "app_from_environment" not in body, "the notebook's code is visible"
    assert page.locator(".jp-InputArea, .jp-CodeMirrorEditor, .cm-editor").count() == 0, "code cells on the page"
    assert "hand" in text(page, ".pandas-nb-demo-message")
    foreign = sorted({u for u in page.requests if urlparse(u).hostname not in ("127.0.0.1", None)
                      and not u.startswith("data:")})
    assert not foreign, f"the page asked other hosts for {foreign}"
    errors = [(t, m) for t, m in page.console if t in ("error", "pageerror") and not any(k in m for k in CONSOLE_NOISE)]
    assert not errors, f"console errors: {errors[:5]}"


def test_every_view_draws_the_mesh_in_the_middle(page):
    from PIL import Image

    for name, img in shots(page).items():
        Image.fromarray(img.astype(np.uint8)).save(ARTIFACTS / f"view_{name}.png")
        frac = drawn_fraction(img)
        assert DRAWN_FRACTION < frac < 0.9, f"{name} view: {100 * frac:.1f}% of its pixels drawn"
        assert border_pixels(img) == 0, f"{name} view: the mesh reaches the edge of the view (cut off)"
        x, y = drawn_box_centre(img)       # the camera looks at the middle of the poses
        assert abs(x - 0.5) < 0.15 and abs(y - 0.5) < 0.15, f"{name} view: the mesh is centred at ({x:.2f}, {y:.2f})"


def test_t_slider_changes_the_interpolation(page):
    before = shots(page)
    locality = text(page, ".pandas-nb-demo-locality")
    drag_handle(page, page.locator(".pandas-nb-demo-t .noUi-handle").first, to=0.3)
    change = wait_change(page, before, ["interp"])
    page.screenshot(path=str(ARTIFACTS / "t_slider.png"))
    assert change["interp"] >= CHANGED_FRACTION, f"the t slider changed {100 * change['interp']:.2f}% of the pixels"
    assert text(page, ".pandas-nb-demo-locality") != locality, "the locality number did not follow the frame"


def test_radius_slider_changes_the_mask(page):
    before = shots(page)
    drag_handle(page, page.locator(".pandas-nb-demo-radius .noUi-handle").first)
    change = wait_change(page, before, ["mask", "interp"])
    page.screenshot(path=str(ARTIFACTS / "radius_slider.png"))
    assert change["mask"] >= CHANGED_FRACTION, f"the radius slider changed {100 * change['mask']:.2f}% of the mask view"


def test_double_click_moves_the_ball(page):
    status = text(page, ".pandas-nb-demo-status")
    el = view(page, "mask")
    el.scroll_into_view_if_needed()
    img = pixels(el.screenshot())
    box = el.bounding_box()
    x, y = mesh_pixel(img)
    before = shots(page)
    page.mouse.dblclick(box["x"] + x, box["y"] + y)
    deadline = time.time() + 10
    while time.time() < deadline and text(page, ".pandas-nb-demo-status") == status:
        page.wait_for_timeout(200)
    assert text(page, ".pandas-nb-demo-status") != status, f"the ball did not move ({status})"
    change = wait_change(page, before, ["mask"])
    page.screenshot(path=str(ARTIFACTS / "double_click.png"))
    assert change["mask"] >= CHANGED_FRACTION, "moving the ball did not change the mask colours"


def test_bad_file_name_and_upload_get_a_message(page, server):
    name = page.locator(".pandas-nb-demo-mask-name input").first
    name.fill("../outside.npy")
    name.press("Enter")
    page.locator(".pandas-nb-demo-save-mask").first.click()
    page.wait_for_function("() => document.querySelector('.pandas-nb-demo-message').innerText.includes('leaves')",
                           timeout=10_000)
    assert not (server["out"].parent / "outside.npy").exists()
    name.fill("class/mask.npy")
    name.press("Enter")
    page.locator(".pandas-nb-demo-save-mask").first.click()
    page.wait_for_function("() => document.querySelector('.pandas-nb-demo-message').innerText.includes('saved')",
                           timeout=10_000)
    assert np.load(server["out"] / "class" / "mask.npy").ndim == 1
    buf = io.BytesIO()
    np.save(buf, np.zeros(7))
    with page.expect_file_chooser() as chooser:
        page.locator(".pandas-nb-demo-upload").first.click()
    chooser.value.set_files(files=[{"name": "wrong.npy", "mimeType": "application/octet-stream",
                                     "buffer": buf.getvalue()}])
    page.wait_for_function("() => document.querySelector('.pandas-nb-demo-message').innerText.includes('wrong.npy')",
                           timeout=10_000)
    message = text(page, ".pandas-nb-demo-message")
    page.screenshot(path=str(ARTIFACTS / "bad_upload.png"))
    assert "7 values" in message and "Traceback" not in page.locator("body").inner_text(), message


def test_switching_the_model_redraws(page):
    before = shots(page)
    page.locator(".pandas-nb-demo-model select").first.select_option(label="body")
    page.wait_for_function("() => document.querySelector('.pandas-nb-demo-message').innerText.startsWith('body')",
                           timeout=60_000)
    change = wait_change(page, before, list(VIEWS), timeout=20)
    after = shots(page)
    page.screenshot(path=str(ARTIFACTS / "body.png"), full_page=True)
    for name in VIEWS:
        assert change[name] >= CHANGED_FRACTION or changed_fraction(before[name], after[name]) >= CHANGED_FRACTION, \
            f"the {name} view did not change after switching to body"
        assert drawn_fraction(after[name]) > DRAWN_FRACTION, f"the {name} view of body did not draw"
    errors = [(t, m) for t, m in page.console if t in ("error", "pageerror") and not any(k in m for k in CONSOLE_NOISE)]
    assert not errors, f"console errors: {errors[:5]}"


def test_other_addresses_need_the_printed_token(tmp_path):
    """Served on an address that is not in the loopback list, the page needs the token printed
    on start (here generated, since none is given)."""
    import http.client
    import re

    require_browser("voila")
    env = jupyter_env(tmp_path / "jupyter")
    env["PANDAS_NB_PYTHON"] = sys.executable
    port = free_port()
    log = open(tmp_path / "server.log", "wb")
    proc = subprocess.Popen(["bash", str(REPO / "scripts" / "demo.sh"), "--no-browser", "--host", "127.0.0.2",
                             "--port", str(port), "--models", "hand", "--out", str(tmp_path / "out")],
                            env=env, stdout=log, stderr=subprocess.STDOUT, cwd=str(tmp_path), start_new_session=True)
    try:
        deadline = time.time() + 60
        while not port_open(port, "127.0.0.2"):
            assert proc.poll() is None and time.time() < deadline, (tmp_path / "server.log").read_text()[-2000:]
            time.sleep(0.1)
        printed = re.search(r"open (http://127\.0\.0\.2:\d+/\?token=(\S+))", (tmp_path / "server.log").read_text())
        assert printed, (tmp_path / "server.log").read_text()[-2000:]
        token = printed.group(2)
        assert len(token) >= 32

        def status(path):
            c = http.client.HTTPConnection("127.0.0.2", port, timeout=30)
            c.request("GET", path)
            code = c.getresponse().status
            c.close()
            return code

        assert status("/") in (302, 401, 403)                 # no token: to the login page, no notebook
        assert status("/?token=wrong") in (302, 401, 403)
        assert status(f"/?token={token}") == 200
        assert not port_open(port, "127.0.0.3")               # and only on the address it was given
    finally:
        stop(proc)
        log.close()


def test_leaving_the_page_gives_its_place_back(browser, server, page):
    """A second student opens the page and leaves it: the page's kernel is shut down (Voila's
    beforeunload beacon) and the class's pool is full again."""
    from urllib.request import urlopen

    def seats():
        with urlopen(server["url"] + "pandas-nb/seats", timeout=10) as r:
            return json.loads(r.read())

    before = seats()
    assert before["capacity"] >= 2 and before["in_use"] >= 1, before      # the module's page holds one place
    ctx = browser.new_context(viewport={"width": 1400, "height": 1200})
    try:
        p = ctx.new_page()
        p.goto(server["url"], wait_until="domcontentloaded")
        p.wait_for_selector(".pandas-nb-demo-mix-view canvas", timeout=120_000)
        assert seats()["in_use"] == before["in_use"] + 1
        p.goto("about:blank")
        deadline = time.time() + 30
        while time.time() < deadline and seats()["in_use"] > before["in_use"]:
            time.sleep(0.2)
        assert seats()["in_use"] == before["in_use"], "the page's kernel was not shut down when it was left"
        while time.time() < deadline and seats()["ready"] < before["capacity"] - before["in_use"]:
            time.sleep(0.2)
        assert seats()["ready"] == before["capacity"] - before["in_use"], f"the pool was not refilled: {seats()}"
    finally:
        ctx.close()
