"""The course website (``bash scripts/site.sh``, ``python -m site_src.build``).

Quick tests (no browser, no build): the exercises pages from a notebook's "Exercises" section and
its solutions module, the sidecar of widget state (written by ``scripts/make_notebooks.py``, merged
back by ``site_src.embed.merge``), the vendoring's checks and the README links.

The full lane (``@pytest.mark.slow``, ``@pytest.mark.browser``) builds the site once per session
into a temporary folder (the npm tarballs are cached in ``.cache/site/``, fetched on the first
build), within 3 minutes, and opens every page in headless Chromium (Debian's ``/usr/bin/chromium``
through Playwright) served from 127.0.0.1, with every other host blocked:

- no console error, no failed request, no request off the machine;
- every ``<img>`` loads (``naturalWidth > 0``);
- the maths is typeset by MathJax: no ``$...$`` left in the text, no MathJax error;
- every 3D view of the page's widget state draws (a sizeable fraction of non-background pixels)
  and its pixels change when dragged with the mouse (orbit, without a kernel);
- every player's slider changes the middle view;
- the pages show as many live views and saved pictures with their line as the build reported;
- every internal link, image and script resolves to a file of the site (and its ``#anchor``).

The widget notebooks need their sidecars (``notebooks/widgets/NAME.json``); ``python
scripts/make_notebooks.py`` writes them with the notebooks. A screenshot of a lesson page whose 3D
view the test turned goes to ``artifacts/site/lesson.png``, the build's numbers to
``artifacts/site/build.json``. Without chromium or playwright the browser tests skip, except under
``CI=true``, where they fail.
"""
from __future__ import annotations

import base64
import functools
import html.parser
import http.server
import json
import re
import threading
import time
import urllib.parse
from pathlib import Path

import numpy as np
import pytest
from _browser_fixtures import (CHANGED_FRACTION, DRAWN_FRACTION, REPO, changed_fraction, drag_handle, drawn_fraction,
                               launch, missing, pixels, require_browser)

from site_src import build, embed, exercises

ARTIFACTS = REPO / "artifacts" / "site"
BUILD_SECONDS = 180          # the bound, on 2 cores
PAGE_BYTES = 4_000_000       # "a few MB": no HTML page above this
SCREENSHOT_PAGE = "notebooks/00_overview.html"


def _mk():
    return build._make_notebooks()


# ---------------------------------------------------------------------------- exercises
def _md(text):
    return {"cell_type": "markdown", "metadata": {}, "source": text}


def _code(text):
    return {"cell_type": "code", "metadata": {}, "source": text, "outputs": [], "execution_count": None}


LESSON = [
    _md("# Bend a hand\n\nIntro."),
    _code("x = 1"),
    _md("## Summary\n\n- a point\n\n## Exercises\n\n1. **First one.** Compute $a + b$\n   for `a`, `b`.\n"
        "2. **Second one.** Explain why.\n\n   A second paragraph.\n\nSolutions: `sol/lesson99.py`.\n"),
    _code("my_sum = None   # exercise 1: the sum\nchecks.sum(my_sum)"),
    _md("## Further reading\n\n- a paper"),
]
SOLUTIONS = '''"""Solutions."""
from __future__ import annotations

import numpy as np

SCALE = 2.0


def _helper(a):
    return SCALE * a


def add(a, b):
    """Exercise 1: the sum."""
    return _helper(a) / SCALE + b


def unrelated():
    return 0
'''


def _repo(tmp_path, solutions=SOLUTIONS, written=None):
    (tmp_path / "sol").mkdir()
    (tmp_path / "sol" / "lesson99.py").write_text(solutions)
    if written is not None:
        (tmp_path / "sol" / "lesson99.md").write_text(written)
    return tmp_path


def test_exercise_section_splits_items_checks_and_module():
    prose, exs, module = exercises.exercise_section({"cells": LESSON})
    assert module == "sol/lesson99.py" and prose == []
    assert [(e.number, e.title) for e in exs] == [(1, "First one"), (2, "Second one")]
    assert exs[0].statement == "Compute $a + b$\nfor `a`, `b`."
    assert exs[1].statement == "Explain why.\n\nA second paragraph."
    assert exs[0].checks == ["my_sum = None   # exercise 1: the sum\nchecks.sum(my_sum)"] and exs[1].checks == []
    assert exercises.exercise_section({"cells": LESSON[:2]}) == ([], [], None)
    bad = LESSON[:3] + [_code("my = None   # exercise 7: nothing")]
    with pytest.raises(ValueError, match="exercise 7"):
        exercises.exercise_section({"cells": bad})


def test_exercises_page_folds_solutions_with_their_helpers_and_written_answers(tmp_path):
    repo = _repo(tmp_path, written="# Lesson 99: written answers\n\nIntro of the answers.\n\n## Exercise 2\n\n"
                                   "### In short\n\nBecause of $x$.\n")
    md, exs = exercises.page({"cells": LESSON}, "99_bend", repo, "../notebooks/99_bend.ipynb")
    assert md.startswith("# Exercises of lesson 99: Bend a hand")
    assert "[lesson 99](../notebooks/99_bend.ipynb)" in md
    assert md.count("<summary>show solution</summary>") == 3          # the written intro, 1 and 2
    first = md.index("## 1. First one")
    second = md.index("## 2. Second one")
    sol = md[first:second]
    assert sol.index("SCALE = 2.0") < sol.index("def _helper") < sol.index("def add")   # helpers first
    assert "unrelated" not in md and "import numpy as np" in md and "__future__" not in md
    assert "Because of $x$." in md[second:] and "Intro of the answers." in md[:first]
    assert exs[0].solutions and exs[1].written == ["**In short**\n\nBecause of $x$."]
    # inside a fold no line may be a heading: it would open a section and break the <details>
    assert "Lesson 99: written answers" not in md
    for fold in md.split("<details")[1:]:
        assert not any(row.startswith("#") for row in fold.split("</details>")[0].splitlines()), fold


def test_exercises_page_refuses_solutions_of_exercises_that_do_not_exist(tmp_path):
    repo = _repo(tmp_path, SOLUTIONS + '\n\ndef ghost():\n    """Exercise 5: none."""\n')
    with pytest.raises(ValueError, match=r"exercises \[5\]"):
        exercises.page({"cells": LESSON}, "99_bend", repo, "x")
    with pytest.raises(ValueError, match="does not exist"):
        exercises.page({"cells": LESSON}, "99_bend", tmp_path / "nowhere", "x")


def test_every_lesson_has_an_exercises_page_with_a_solution_for_every_exercise():
    pages = 0
    for path in sorted((REPO / "notebooks").glob("*.ipynb")):
        md, exs = exercises.page(json.loads(path.read_text()), path.stem, REPO, f"../notebooks/{path.name}")
        assert md is not None and exs, f"{path.name} has no Exercises section"
        unsolved = [e.number for e in exs if not (e.solutions or e.written)]
        assert not unsolved, f"{path.name}: exercises {unsolved} have no worked solution in notebooks/solutions/"
        pages += 1
    assert pages >= 12


# ---------------------------------------------------------------------------- sidecars
def _picture(mk, count):
    return {"output_type": "execute_result", "execution_count": count, "metadata": {},
            "data": {"image/png": "iVBO", "text/plain": mk.WIDGET_TEXT}}


def _view_output(count, model_id, png=True):
    from nbformat.v4 import new_output

    data = {embed.WIDGET_VIEW: {"model_id": model_id, "version_major": 2, "version_minor": 0}, "text/plain": "VBox()"}
    if png:
        data["image/png"] = "iVBO"
    if count is None:
        return new_output("display_data", data=data)
    return new_output("execute_result", data=data, execution_count=count)


def test_make_notebooks_sidecar_keys_entries_by_saved_output():
    import nbformat

    mk = _mk()
    cells = [nbformat.v4.new_code_cell("progress()\nviz.plot(V, F)", execution_count=1),
             nbformat.v4.new_code_cell("editor", execution_count=2)]
    cells[0].outputs = [_view_output(None, "bar", png=False), _view_output(1, "v1")]   # the bar: dropped by clean()
    cells[1].outputs = [_view_output(2, "other")]
    nb = nbformat.v4.new_notebook(cells=cells)
    described = {"1": {"kind": "view", "object": "Viewer", "model_id": "v1", "state": {"v1": {}}},
                 "2": {"kind": "view", "object": "Viewer", "model_id": "not-other", "state": {}}}
    side = mk.sidecar(nb, described, "x.ipynb")
    assert side["format"] == mk.SIDECAR_FORMAT and side["notebook"] == "x.ipynb"
    first, second = side["outputs"]
    assert (first["cell"], first["output"], first["kind"]) == (0, 0, "view")     # index after clean()
    assert first["source"] == mk.source_hash(cells[0]) and first["state"] == {"v1": {}}
    assert (second["cell"], second["kind"]) == (1, "picture")                    # another widget than Out[2]
    mk.clean(nb)
    assert nb.cells[0].outputs[first["output"]]["data"]["text/plain"] == mk.WIDGET_TEXT
    assert mk.sidecar(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("1")]), {}, "y") is None
    assert mk.sidecar_path(REPO / "notebooks" / "A1_widgets_tour.ipynb") == REPO / "notebooks" / "widgets" / "A1_widgets_tour.json"


@pytest.mark.slow
def test_make_notebooks_harvests_the_widgets_in_the_kernel(tmp_path):
    """A real kernel: a view, a player and a mask editor give a view, a player with its frames and a
    picture, keyed by the saved outputs."""
    import nbformat

    from pandas_nb.viz.embed import HARVEST_MIME

    mk = _mk()
    assert mk.HARVEST_MIME == HARVEST_MIME
    setup = ("import numpy as np\nfrom pandas_nb import viz\nfrom pandas_nb.operators import icosphere\n"
             "V, F = icosphere(1)")
    cells = [setup, "viz.plot(V, F)", "viz.InterpolationPlayer(V, F, frames=np.stack([V, 1.5 * V, 2 * V]))",
             "viz.MaskEditor(V, F, radius=0.5)", "x = 1"]
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(c) for c in cells],
                                  metadata={"kernelspec": {"name": "python3", "display_name": "Python 3"}})
    path = tmp_path / "tiny.ipynb"
    nbformat.write(nb, path)
    saved, side = mk.execute(path, timeout=300)
    assert mk.problems(saved) == []
    assert [(e["cell"], e["output"], e["kind"]) for e in side["outputs"]] == [(1, 0, "view"), (2, 0, "player"),
                                                                             (3, 0, "picture")]
    assert all(e["source"] == mk.source_hash(saved.cells[e["cell"]]) for e in side["outputs"])
    player = side["outputs"][1]["player"]
    assert player["shape"][0] == 3 and player["t"] == [0.0, 0.5, 1.0]
    assert player["slider"] in side["outputs"][1]["state"]
    json.dumps(side, allow_nan=False)
    report = embed.merge(json.loads(nbformat.writes(saved)), side, picture_text=mk.WIDGET_TEXT,
                         source_hash=mk.source_hash, sidecar_format=mk.SIDECAR_FORMAT)
    assert [r["shown"] for r in report] == ["view", "player", "picture"]


def _notebook(mk):
    cells = [_code("viz.plot(V, F)"), _code("player"), _code("editor"), _code("row"), _code("new")]
    for i, cell in enumerate(cells):
        cell["outputs"] = [_picture(mk, i + 1)]
    return {"cells": [_md("# t")] + cells, "metadata": {}}


def test_merge_puts_views_back_and_explains_every_picture():
    mk = _mk()
    nb = _notebook(mk)
    frames = {"slider": "s", "play": "p", "attribute": "a", "t": [0, 1], "shape": [2, 1],
              "frames": base64.b64encode(np.zeros(6, "<f4").tobytes()).decode(), "faces": None}
    side = {"format": mk.SIDECAR_FORMAT, "outputs": [
        {"cell": 1, "output": 0, "source": mk.source_hash(nb["cells"][1]), "kind": "view", "model_id": "v",
         "state": {"v": {"model_name": "VBoxModel"}}},
        {"cell": 2, "output": 0, "source": mk.source_hash(nb["cells"][2]), "kind": "player", "model_id": "pl",
         "state": {"pl": {"model_name": "VBoxModel"}, "s": {"model_name": "FloatSliderModel"}}, "player": frames},
        {"cell": 3, "output": 0, "source": mk.source_hash(nb["cells"][3]), "kind": "picture",
         "reason": "the mask editor computes the mask in Python"},
        {"cell": 4, "output": 0, "source": "0123456789abcdef", "kind": "view", "model_id": "r", "state": {}},
    ]}
    report = embed.merge(nb, side, picture_text=mk.WIDGET_TEXT, source_hash=mk.source_hash,
                         sidecar_format=mk.SIDECAR_FORMAT)
    assert [(r["cell"], r["shown"]) for r in report] == [(1, "view"), (2, "player"), (3, "picture"), (4, "picture"),
                                                        (5, "picture")]
    assert nb["cells"][1]["outputs"][0]["data"][embed.WIDGET_VIEW]["model_id"] == "v"
    assert "image/png" not in nb["cells"][1]["outputs"][0]["data"]
    script = nb["cells"][2]["outputs"][1]["data"]["text/html"]
    assert script.startswith('<script type="application/json" class="pandas-nb-player-frames">')
    assert json.loads(script[script.index(">") + 1:-len("</script>")]) == frames
    notes = {i: nb["cells"][i]["outputs"][1]["data"]["text/html"] for i in (3, 4, 5)}
    assert "mask editor" in notes[3] and "needs a running kernel" in notes[3]
    assert "older than this cell" in notes[4] and "built without" in notes[5]
    assert all(n.startswith('<p class="pandas-nb-note">Saved picture: ') for n in notes.values())
    assert nb["cells"][3]["outputs"][0]["data"]["image/png"] == "iVBO"
    state = nb["metadata"]["widgets"][embed.WIDGET_STATE]["state"]
    assert sorted(state) == ["pl", "s", "v"]


def test_merge_without_sidecar_keeps_pictures_and_refuses_other_formats():
    mk = _mk()
    nb = _notebook(mk)
    report = embed.merge(nb, None, picture_text=mk.WIDGET_TEXT, source_hash=mk.source_hash, sidecar_format=1)
    assert [r["shown"] for r in report] == ["picture"] * 5 and "widgets" not in nb["metadata"]
    with pytest.raises(ValueError, match="format"):
        embed.merge(_notebook(mk), {"format": 99, "outputs": []}, picture_text=mk.WIDGET_TEXT,
                    source_hash=mk.source_hash, sidecar_format=1)


# ---------------------------------------------------------------------------- build helpers
def test_build_doctests():
    import doctest

    for module in (build, embed, exercises):
        assert doctest.testmod(module).failed == 0


def test_fetch_refuses_a_tarball_that_does_not_match_and_says_what_npm_needs(tmp_path, monkeypatch):
    monkeypatch.setattr(build, "NPM", {"requirejs": build.NPM["requirejs"]})
    package, version, _ = build.NPM["requirejs"]
    bad = tmp_path / "npm" / build.tarball_name(package, version)
    bad.parent.mkdir()
    bad.write_bytes(b"not the package")
    with pytest.raises(build.SiteError, match="does not match its known SHA-512"):
        build.fetch(tmp_path, npm="no-such-npm-here")
    assert not bad.exists()
    with pytest.raises(build.SiteError, match="npm is not installed"):
        build.fetch(tmp_path, npm="no-such-npm-here")
    assert build.tarball_name("@jupyter-widgets/html-manager", "1.0.15") == "jupyter-widgets-html-manager-1.0.15.tgz"


def test_replace_folder_only_replaces_a_built_site(tmp_path):
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(build.SiteError, match="not a site built"):
        build.replace_folder(other)
    assert (other / "notes.txt").exists()
    (other / build.MARKER).write_text("")
    build.replace_folder(other)
    assert not other.exists()


def test_doc_pages_in_book_order(tmp_path):
    for name in ("zeta", "results", "design", "alpha"):
        (tmp_path / f"{name}.md").write_text("# x")
    assert [p.stem for p in build.doc_pages(tmp_path)] == ["design", "results", "alpha", "zeta"]


# ---------------------------------------------------------------------------- the built site
def expected_pages():
    """The pages the site must have: home, search, index, one per notebook, per exercises page, per doc."""
    pages = ["index.html", "search.html", "genindex.html"]
    for path in sorted((REPO / "notebooks").glob("*.ipynb")):
        pages.append(f"notebooks/{path.stem}.html")
        if exercises.exercise_section(json.loads(path.read_text()))[1]:
            pages.append(f"exercises/{path.stem}.html")
    pages += [f"docs/{p.stem}.html" for p in build.doc_pages()]
    return pages


@pytest.fixture(scope="session")
def built_site(tmp_path_factory):
    """The site, built once per session into a temporary folder; yields the build's report with
    ``out`` (the folder)."""
    for name in ("sphinx", "myst_nb", "furo"):
        pytest.importorskip(name, reason=f"{name} is not installed (pip install -e '.[site]')")
    out = tmp_path_factory.mktemp("site") / "site"
    try:
        report = build.build(out, REPO / ".cache" / "site", jobs=2)
    except build.SiteError as err:
        if "npm" in str(err) and "not installed" in str(err):
            missing(str(err))
        raise
    report["out"] = out
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    (ARTIFACTS / "build.json").write_text(json.dumps(
        {"seconds": round(report["seconds"], 1), "pages": report["pages"], "vendored": report["vendored"],
         "widgets": report["widgets"]}, indent=1))
    return report


class _Links(html.parser.HTMLParser):
    """The ``href`` / ``src`` of a page's links, images, scripts and style sheets, and its ids."""

    def __init__(self):
        super().__init__()
        self.refs, self.ids = [], set()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if attrs.get("id"):
            self.ids.add(attrs["id"])
        for key in ("href", "src"):
            if attrs.get(key) and tag in ("a", "img", "script", "link", "iframe", "source"):
                self.refs.append((tag, attrs[key]))


@functools.lru_cache(maxsize=None)
def _parsed(path: Path):
    p = _Links()
    p.feed(path.read_text(encoding="utf-8"))
    return p


@pytest.mark.slow
@pytest.mark.browser
def test_site_builds_in_time_with_every_page(built_site):
    pages = built_site["pages"]
    print(build.summary(built_site))
    assert built_site["seconds"] <= BUILD_SECONDS, f"the build took {built_site['seconds']:.0f} s"
    absent = [p for p in expected_pages() if p not in pages]
    assert not absent, f"pages missing from the site: {absent}"
    largest = max(pages, key=pages.get)
    assert pages[largest] <= PAGE_BYTES, f"{largest} is {pages[largest] / 1e6:.1f} MB"
    assert (built_site["out"] / build.MARKER).is_file()
    # a second build needs no network: the tarballs are in the cache, npm is not called
    assert sorted(build.fetch(REPO / ".cache" / "site", npm="no-such-npm-here")) == sorted(build.NPM)


@pytest.mark.slow
@pytest.mark.browser
def test_site_links_resolve_inside_the_site(built_site):
    out = built_site["out"]
    broken, external = [], []
    for page in sorted(out.rglob("*.html")):
        for tag, ref in _parsed(page).refs:
            url = urllib.parse.urlsplit(ref)
            if url.scheme in ("http", "https") or ref.startswith("//"):
                if tag != "a":                      # a link to read elsewhere is fine; a resource is not
                    external.append(f"{page.relative_to(out)}: {tag} {ref}")
                continue
            if url.scheme in ("mailto", "data", "javascript") or (not url.path and not url.fragment):
                continue
            target = (page.parent / urllib.parse.unquote(url.path)).resolve() if url.path else page
            if target.is_dir():
                target = target / "index.html"
            if not target.is_file() or out.resolve() not in target.parents:
                broken.append(f"{page.relative_to(out)}: {ref} (no file)")
            elif url.fragment and target.suffix == ".html" and url.fragment not in _parsed(target).ids:
                broken.append(f"{page.relative_to(out)}: {ref} (no #{url.fragment} in {target.relative_to(out.resolve())})")
    assert not external, f"resources from outside the site: {external[:10]}"
    assert not broken, f"{len(broken)} broken internal links: {broken[:15]}"


# ---------------------------------------------------------------------------- in the browser
class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.fixture(scope="session")
def served(built_site):
    """The built site served on a free 127.0.0.1 port (a thread of this process); yields the base URL."""
    handler = functools.partial(_Quiet, directory=str(built_site["out"]))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()
        server.server_close()


@pytest.fixture(scope="session")
def site_browser(tmp_path_factory):
    exe = require_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = launch(p, exe)
        yield browser
        browser.close()


class _Watch:
    """Console errors, page errors, failed requests and requests off the machine of one page."""

    def __init__(self, ctx, page, base):
        self.problems, self.offsite = [], []
        local = urllib.parse.urlsplit(base).netloc if base.startswith("http") else None

        def route(r):
            url = urllib.parse.urlsplit(r.request.url)
            if url.scheme in ("http", "https") and url.netloc != local:
                self.offsite.append(r.request.url)
                r.abort()
            else:
                r.continue_()

        ctx.route("**/*", route)
        page.on("console", lambda m: self.problems.append(f"console {m.text} at {m.location.get('url')}")
                if m.type == "error" and not m.location.get("url", "").endswith("/favicon.ico") else None)
        page.on("pageerror", lambda e: self.problems.append(f"page error {e}"))
        page.on("requestfailed", lambda r: self.problems.append(f"request failed {r.url} ({r.failure})")
                if not r.url.endswith("/favicon.ico") else None)
        page.on("response", lambda r: self.problems.append(f"HTTP {r.status} {r.url}")
                if r.status >= 400 and not r.url.endswith("/favicon.ico") else None)


JS_IMAGES = """async () => {
  const imgs = Array.from(document.querySelectorAll('img'));
  imgs.forEach(i => { i.loading = 'eager'; });
  await Promise.all(imgs.map(i => i.complete ? null : new Promise(r => { i.onload = i.onerror = r; })));
  return imgs.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src.slice(0, 120));
}"""
JS_MATH = """async () => {
  if (window.MathJax && MathJax.startup) await MathJax.startup.promise;
  const maths = Array.from(document.querySelectorAll('span.math, div.math'));
  const article = document.querySelector('article') || document.body;
  const copy = article.cloneNode(true);
  copy.querySelectorAll('pre, code, script, style, mjx-container, .highlight, textarea').forEach(e => e.remove());
  return {
    maths: maths.length,
    typeset: maths.filter(e => e.querySelector('mjx-container')).length,
    errors: document.querySelectorAll('mjx-merror, [data-mjx-error]').length,
    text: copy.innerText,
  };
}"""
JS_RENDERERS = """() => Array.from(document.querySelectorAll(
    'script[type="application/vnd.jupyter.widget-state+json"]'))
  .map(t => Object.values(JSON.parse(t.textContent).state).filter(m => m.model_name === 'RendererModel').length)
  .reduce((a, b) => a + b, 0)"""
RAW_DOLLARS = re.compile(r"\$[^$\s][^$\n]*\$")


def _shot(page, el):
    el.scroll_into_view_if_needed()
    el.hover()                        # pythreejs draws a view again when the mouse enters it
    page.wait_for_timeout(250)
    return pixels(el.screenshot())


def _wait_change(page, el, before, timeout=8.0):
    deadline, best = time.time() + timeout, 0.0
    while time.time() < deadline and best < CHANGED_FRACTION:
        page.wait_for_timeout(250)
        best = changed_fraction(before, pixels(el.screenshot()))
    return best


def _orbit(page, el):
    box = el.bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 0.3 * box["width"], cy + 0.05 * box["height"], steps=8)
    page.mouse.up()


def _open(site_browser, url):
    ctx = site_browser.new_context(viewport={"width": 1400, "height": 1000})
    page = ctx.new_page()
    watch = _Watch(ctx, page, url)
    page.goto(url, wait_until="load")
    return ctx, page, watch


def _check_widgets(page, counts, name):
    """Every 3D view of the page's state draws and turns when dragged; every player's slider
    changes its middle view. Returns the measured fractions."""
    report = {"drawn": [], "orbit": [], "slider": []}
    renderers = page.evaluate(JS_RENDERERS)
    if renderers == 0:
        assert page.locator(".pandas-nb-live").count() == 0
        return report
    page.wait_for_function("() => document.body.dataset.pandasNbWidgets", timeout=60_000)
    assert page.evaluate("() => document.body.dataset.pandasNbWidgets") == "ready", \
        page.locator(".pandas-nb-widget-error").all_inner_texts()
    page.wait_for_function(f"() => document.querySelectorAll('div.jupyter-widget.jupyter-threejs canvas, "
                           f"div.jupyter-widget.jupyter-threejs img').length >= {renderers}", timeout=60_000)
    assert page.locator(".pandas-nb-live").count() == counts["view"] + counts["player"]
    views = page.locator("div.jupyter-widget.jupyter-threejs")
    assert views.count() == renderers, f"{views.count()} 3D views drawn, the page's state has {renderers} renderers"
    for i in range(views.count()):
        view = views.nth(i)
        before = _shot(page, view)
        frac = drawn_fraction(before)
        report["drawn"].append(round(frac, 4))
        assert DRAWN_FRACTION < frac < 0.9, f"3D view {i}: {100 * frac:.1f}% non-background pixels"
        _orbit(page, view)
        change = _wait_change(page, view, before)
        report["orbit"].append(round(change, 4))
        assert change >= CHANGED_FRACTION, f"dragging 3D view {i} changed {100 * change:.2f}% of its pixels"
    players = page.locator(".pandas-nb-player")
    assert players.count() == counts["player"]
    for i in range(players.count()):
        player = players.nth(i)
        middle = player.locator("div.jupyter-widget.jupyter-threejs").nth(1)
        readout = player.locator(".widget-readout").first.inner_text()
        before = _shot(page, middle)
        drag_handle(page, player.locator(".noUi-handle").first, to=0.75)
        change = _wait_change(page, middle, before)
        report["slider"].append(round(change, 4))
        moved = player.locator(".widget-readout").first.inner_text()
        assert moved != readout, "the t readout did not move"
        assert change >= CHANGED_FRACTION, f"player {i}: moving t changed {100 * change:.2f}% of the middle view"
        # Play steps the slider (through the page's script: the kernel linked them)
        before = _shot(page, middle)
        player.locator("button:has(.fa-play)").first.click()
        page.wait_for_function("([el, old]) => el.innerText !== old",
                               arg=[player.locator(".widget-readout").first.element_handle(), moved], timeout=10_000)
        change = _wait_change(page, middle, before)
        report["play"] = report.get("play", []) + [round(change, 4)]
        assert change >= CHANGED_FRACTION, f"player {i}: Play changed {100 * change:.2f}% of the middle view"
    return report


def _counts(built_site, page_name):
    stem = Path(page_name).stem
    rows = built_site["widgets"].get(stem, []) if page_name.startswith("notebooks/") else []
    return {k: sum(r["shown"] == k for r in rows) for k in ("view", "player", "picture")}


@pytest.mark.slow
@pytest.mark.browser
@pytest.mark.timeout(300)
@pytest.mark.parametrize("page_name", expected_pages())
def test_site_page_in_the_browser(built_site, served, site_browser, page_name):
    from test_browser import widget_notebooks

    widget_stems = {p.stem for p in widget_notebooks()}
    stem = Path(page_name).stem
    if page_name.startswith("notebooks/") and stem in widget_stems:
        side = _mk().sidecar_path(REPO / "notebooks" / f"{stem}.ipynb")
        assert side.is_file(), (f"{side.relative_to(REPO)} is missing: run `python scripts/make_notebooks.py {stem}` "
                                "(it writes the notebook and its widget sidecar)")
        stale = [r for r in built_site["widgets"][stem] if r["why"] and "notebooks/widgets" in r["why"]]
        assert not stale, (f"{side.relative_to(REPO)} does not fit the notebook ({stale[0]['why']}): "
                           f"run `python scripts/make_notebooks.py {stem}`")
    counts = _counts(built_site, page_name)
    ctx, page, watch = _open(site_browser, served + page_name)
    try:
        broken = page.evaluate(JS_IMAGES)
        assert not broken, f"pictures that did not load: {broken}"
        maths = page.evaluate(JS_MATH)
        assert maths["errors"] == 0, f"{maths['errors']} MathJax errors"
        assert maths["typeset"] == maths["maths"], f"{maths['maths'] - maths['typeset']} formulas not typeset"
        raw = RAW_DOLLARS.findall(maths["text"])
        assert not raw, f"raw maths left in the text: {raw[:5]}"
        assert page.locator("p.pandas-nb-note").count() == counts["picture"]
        if page_name.startswith("exercises/"):
            folds = page.locator("details.pandas-nb-solution")
            assert folds.count() > 0 and folds.first.locator("summary").inner_text() == "show solution"
            # a fold holds code, a written answer, or both: its first element after the summary
            body = folds.first.locator("xpath=./*[not(self::summary)]").first
            assert body.count() == 1, "a solution fold with nothing in it"
            assert not body.is_visible(), "a solution shows before its toggle is opened"
            folds.first.locator("summary").click()
            assert body.is_visible(), "a solution stays hidden after its toggle is opened"
        measured = _check_widgets(page, counts, stem)
        if page_name == SCREENSHOT_PAGE:
            view = page.locator("div.jupyter-widget.jupyter-threejs").first
            assert view.count() == 1, f"{SCREENSHOT_PAGE} has no live 3D view to show"
            view.scroll_into_view_if_needed()
            page.evaluate("() => window.scrollBy(0, -250)")
            ARTIFACTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(ARTIFACTS / "lesson.png"))
        if any(measured.values()):
            (ARTIFACTS / f"{stem}_pixels.json").write_text(json.dumps(measured, indent=1))
        page.wait_for_timeout(300)
        assert not watch.offsite, f"requests off the machine: {watch.offsite[:5]}"
        assert not watch.problems, f"console errors / failed requests: {watch.problems[:8]}"
    finally:
        ctx.close()


@pytest.mark.slow
@pytest.mark.browser
@pytest.mark.timeout(300)
def test_site_works_from_the_disk(built_site, site_browser):
    """Opened as file://, as a reader who downloaded the folder would: the widgets draw and turn,
    with no console error."""
    page_name = "notebooks/A1_widgets_tour.html"
    counts = _counts(built_site, page_name)
    if counts["view"] + counts["player"] == 0:
        pytest.fail("A1_widgets_tour has no live view: run `python scripts/make_notebooks.py A1_widgets_tour`")
    ctx, page, watch = _open(site_browser, (built_site["out"] / page_name).as_uri())
    try:
        assert page.evaluate(JS_IMAGES) == []
        _check_widgets(page, counts, "A1_widgets_tour")
        page.wait_for_timeout(300)
        assert not watch.problems and not watch.offsite, watch.problems[:8] + watch.offsite[:5]
    finally:
        ctx.close()
