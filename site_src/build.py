"""Build the course website: ``python -m site_src.build [--out site] [--cache .cache/site]``
(what ``bash scripts/site.sh`` runs).

1. **Vendor** the JavaScript the pages need, so that they load nothing from a CDN: the HTML
   widget manager (``@jupyter-widgets/html-manager``), require.js and MathJax are fetched once from
   the npm registry (``npm pack``) into the cache folder and checked against their SHA-512; pythreejs'
   front end comes from the installed ``pythreejs`` package. A second build needs no network.
2. **Stage** a source tree in a temporary folder: the README as ``index.md`` (with the book's
   tables of contents), the notebooks as saved (never run) with their widget sidecars merged
   (:mod:`site_src.embed`), one exercises page per lesson (:mod:`site_src.exercises`), and
   ``docs/``.
3. **Run Sphinx** (myst-nb, the Furo theme, ``site_src/conf.py``) with warnings as errors, into
   ``--out``. The folder it replaces must be an earlier build (it carries a marker file).

The reader opens ``site/index.html`` from the disk, or serves the folder with
``python -m http.server -d site``.
"""
from __future__ import annotations

import argparse
import base64
import hashlib
import importlib.util
import json
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from . import embed, exercises

REPO = Path(__file__).resolve().parents[1]
SRC = Path(__file__).resolve().parent
NOTEBOOKS = REPO / "notebooks"
DOCS = REPO / "docs"
#: the documentation pages in the order of the book (other docs/*.md follow in name order)
DOCS_ORDER = ("design", "results", "measured", "data_synth", "large_meshes", "reference")
MARKER = ".pandas-nb-site"
#: npm packages vendored into the site: name -> (package, version, integrity as npm gives it)
NPM = {
    "html-manager": ("@jupyter-widgets/html-manager", "1.0.15",
                     "sha512-5thBIV6ymNgmPVOHvzx+gGy8ZSKmSazhtGw4/c4xJDVzRhG9PTeQsRjF3FUTopvFi//SABeNz1yp47bCrJ3CQA=="),
    "requirejs": ("requirejs", "2.3.7",
                  "sha512-DouTG8T1WanGok6Qjg2SXuCMzszOo0eHeH9hDZ5Y4x8Je+9JB38HdTLT4/VA8OaUhBa0JPVHJ0pyBkM1z+pDsw=="),
    "mathjax": ("mathjax", "3.2.2",
                "sha512-Bt+SSVU8eBG27zChVewOicYs7Xsdt40qm4+UpHyX7k0/O9NliPc+x77k1/FEsPsjKPZGJvtRZM1vO+geW0OhGw=="),
}
#: members of each tarball that the site uses (prefix in the tarball -> folder under _static/vendor/)
VENDORED = {
    # (Font Awesome as woff2 and woff: what browsers of today take; the site draws Play's icons as text)
    "html-manager": [(r"package/dist/(libembed-amd\.js|[0-9a-f]{20}\.woff2?)$", "html-manager"),
                     (r"package/(LICENSE)$", "html-manager")],
    "requirejs": [(r"package/(require\.js|LICENSE)$", "requirejs")],
    "mathjax": [(r"package/es5/(tex-svg\.js|(?:input/tex/extensions|ui|a11y|sre)/.+)$", "mathjax"),
                (r"package/(LICENSE)$", "mathjax")],
}


class SiteError(RuntimeError):
    """The site cannot be built; the message says what to do."""


def _make_notebooks():
    """``scripts/make_notebooks.py`` as a module: the sidecar format and the picture text are its
    (scripts/ is not a package, so it is loaded by path)."""
    spec = importlib.util.spec_from_file_location("make_notebooks", REPO / "scripts" / "make_notebooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------------------- vendor
def integrity(path: Path) -> str:
    """npm's integrity string of a file: ``sha512-`` and the base64 of its SHA-512."""
    return "sha512-" + base64.b64encode(hashlib.sha512(path.read_bytes()).digest()).decode("ascii")


def tarball_name(package: str, version: str) -> str:
    """The file name ``npm pack`` gives a package's tarball (``@scope/name`` -> ``scope-name``)."""
    return f"{package.lstrip('@').replace('/', '-')}-{version}.tgz"


def fetch(cache: Path, npm: str = "npm") -> dict:
    """The vendored npm tarballs (name -> path), fetched into ``cache/npm`` with ``npm pack`` when
    missing and checked against :data:`NPM`'s integrity (a file that does not match is removed).

    Raises:
        SiteError: npm missing or failing (no registry), or a tarball that does not match.
    """
    folder = cache / "npm"
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, (package, version, expected) in NPM.items():
        path = folder / tarball_name(package, version)
        if not path.is_file():
            exe = shutil.which(npm)
            if exe is None:
                raise SiteError(f"{package}@{version} is not in {folder} and npm is not installed: install node and npm "
                                f"(the site fetches it once from the npm registry), or put {path.name} there")
            done = subprocess.run([exe, "pack", f"{package}@{version}", "--pack-destination", str(folder), "--silent"],
                                  capture_output=True, text=True, timeout=300)
            if done.returncode != 0 or not path.is_file():
                raise SiteError(f"npm could not fetch {package}@{version} from the registry (is it reachable?):\n"
                                f"{done.stderr.strip()[-2000:]}")
        got = integrity(path)
        if got != expected:
            path.unlink()
            raise SiteError(f"{path.name} does not match its known SHA-512 ({got[:30]}... against {expected[:30]}...); "
                            "it was removed, the next build fetches it again")
        out[name] = path
    return out


def threejs_front_end() -> Path:
    """The folder of pythreejs' AMD front end (``index.js``, ``three.js``), installed with the package."""
    import pythreejs

    folder = Path(pythreejs.__file__).resolve().parent / "static"
    for f in ("index.js", "three.js"):
        if not (folder / f).is_file():
            raise SiteError(f"pythreejs' front end is missing ({folder / f}): reinstall pythreejs")
    return folder


def vendor(tarballs: dict, static: Path) -> dict:
    """Unpack what the site uses of the ``tarballs`` (:func:`fetch`) and pythreejs' front end into
    ``static/vendor/``; return the number of files per package."""
    counts = {}
    for name, path in tarballs.items():
        rules = [(re.compile(pattern), sub) for pattern, sub in VENDORED[name]]
        n = 0
        with tarfile.open(path, "r:gz") as tar:
            for member in tar.getmembers():
                if not member.isfile():
                    continue
                for pattern, sub in rules:
                    m = pattern.match(member.name)
                    if m:
                        target = static / "vendor" / sub / m.group(1)
                        target.parent.mkdir(parents=True, exist_ok=True)
                        target.write_bytes(tar.extractfile(member).read())
                        n += 1
                        break
        counts[name] = n
    three = static / "vendor" / "jupyter-threejs"
    three.mkdir(parents=True, exist_ok=True)
    front = threejs_front_end()
    for f in ("index.js", "three.js", "index.js.LICENSE.txt"):
        if (front / f).is_file():
            shutil.copy2(front / f, three / f)
    counts["jupyter-threejs"] = len(list(three.iterdir()))
    return counts


# ---------------------------------------------------------------------------- stage
README_LINK = re.compile(r"\]\(((?:\.\./)*)README\.md(#[^)\s]*)?\)")


def link_readme_to_index(text: str) -> str:
    """Markdown ``text`` whose links to the README point to the site's home page instead.

    >>> link_readme_to_index("see [the README](../README.md#set-up) and [x](x.md)")
    'see [the README](../index.md#set-up) and [x](x.md)'
    """
    return README_LINK.sub(lambda m: f"]({m.group(1)}index.md{m.group(2) or ''})", text)


def doc_pages(docs: Path = DOCS) -> list:
    """The ``docs/*.md`` pages in the book's order (:data:`DOCS_ORDER`, then the rest by name)."""
    found = {p.stem: p for p in docs.glob("*.md")}
    order = [found.pop(s) for s in DOCS_ORDER if s in found]
    return order + [found[s] for s in sorted(found)]


def _toctree(caption: str, entries: list) -> str:
    return "\n".join(["```{toctree}", ":hidden:", f":caption: {caption}", "", *entries, "```", ""])


def _link_exercises(nb, page: str) -> None:
    """Add a link to the exercises page under the notebook's ``## Exercises`` heading."""
    for cell in nb["cells"]:
        if cell["cell_type"] != "markdown":
            continue
        src = cell["source"] if isinstance(cell["source"], str) else "".join(cell["source"])
        rows = src.split("\n")
        for i, row in enumerate(rows):
            if exercises.EXERCISES.match(row):
                rows[i + 1:i + 1] = ["", f"Each exercise with its worked solution: [the exercises page]({page})."]
                cell["source"] = "\n".join(rows)
                return


def stage(dest: Path, notebooks=None, repo: Path = REPO) -> dict:
    """Write the site's source tree into ``dest`` (see the module doc).

    Args:
        dest: an empty or missing folder.
        notebooks: the notebook paths to include (default: every ``notebooks/*.ipynb``, in name order).
        repo: the repository root (README.md, docs/, notebooks/solutions/).

    Returns:
        dict: ``lessons`` (notebook stems), ``exercises`` (stems with an exercises page), ``docs``
        (doc stems), ``widgets`` (stem -> the :func:`site_src.embed.merge` report).
    """
    mk = _make_notebooks()
    notebooks = sorted((repo / "notebooks").glob("*.ipynb")) if notebooks is None else list(notebooks)
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "notebooks").mkdir(exist_ok=True)
    (dest / "exercises").mkdir(exist_ok=True)
    report = {"lessons": [], "exercises": [], "docs": [], "widgets": {}}
    for path in notebooks:
        nb = json.loads(path.read_text(encoding="utf-8"))
        side_path = mk.sidecar_path(path)
        side = json.loads(side_path.read_text(encoding="utf-8")) if side_path.is_file() else None
        report["widgets"][path.stem] = embed.merge(nb, side, picture_text=mk.WIDGET_TEXT,
                                                   source_hash=mk.source_hash, sidecar_format=mk.SIDECAR_FORMAT)
        md, _ = exercises.page(nb, path.stem, repo, f"../notebooks/{path.name}")
        if md is not None:
            (dest / "exercises" / f"{path.stem}.md").write_text(md + "\n", encoding="utf-8")
            report["exercises"].append(path.stem)
            _link_exercises(nb, f"../exercises/{path.stem}.md")
        (dest / "notebooks" / path.name).write_text(json.dumps(nb), encoding="utf-8")
        report["lessons"].append(path.stem)
    shutil.copytree(repo / "docs", dest / "docs", dirs_exist_ok=True)
    for page in doc_pages(dest / "docs"):
        page.write_text(link_readme_to_index(page.read_text(encoding="utf-8")), encoding="utf-8")
        report["docs"].append(page.stem)
    home = (repo / "README.md").read_text(encoding="utf-8").rstrip() + "\n\n"
    home += _toctree("Course", [f"notebooks/{s}" for s in report["lessons"]])
    home += _toctree("Exercises", [f"exercises/{s}" for s in report["exercises"]])
    home += _toctree("Documentation", [f"docs/{s}" for s in report["docs"]])
    (dest / "index.md").write_text(home, encoding="utf-8")
    return report


# ---------------------------------------------------------------------------- build
def sphinx(srcdir: Path, out: Path, doctrees: Path, static: Path, jobs: int = 2) -> None:
    """Run Sphinx's HTML builder on ``srcdir`` with ``site_src/conf.py``, warnings as errors.

    Raises:
        SiteError: Sphinx failed (its output is in the message).
    """
    import warnings

    from sphinx.cmd.build import build_main

    args = ["-b", "html", "-c", str(SRC), "-d", str(doctrees), "-W", "--keep-going", "-q", "-j", str(jobs),
            "-D", f"html_static_path=_static,{static}", str(srcdir), str(out)]
    with warnings.catch_warnings():
        # myst-parser 5 still reads Sphinx's deprecated ``.app`` attributes (its own concern, not the site's)
        warnings.filterwarnings("ignore", message=r".*\.app' is deprecated", module="myst_parser")
        code = build_main(args)
    if code != 0:
        raise SiteError(f"sphinx-build failed (exit {code}); its warnings are above")


def replace_folder_check(out: Path) -> None:
    """Check that ``out`` may be replaced: missing, empty, or an earlier build (it has the
    :data:`MARKER` file).

    Raises:
        SiteError: ``out`` exists and is something else.
    """
    if not out.exists() or (out.is_dir() and ((out / MARKER).is_file() or not any(out.iterdir()))):
        return
    raise SiteError(f"{out} exists and is not a site built by this script (no {MARKER}): remove it or choose --out")


def replace_folder(out: Path) -> None:
    """Remove ``out`` after :func:`replace_folder_check` (nothing when it is missing)."""
    replace_folder_check(out)
    if out.exists():
        shutil.rmtree(out)


def page_sizes(out: Path) -> dict:
    """Bytes of every HTML page of a built site (path relative to ``out`` -> size)."""
    return {p.relative_to(out).as_posix(): p.stat().st_size for p in sorted(out.rglob("*.html"))}


def build(out: Path, cache: Path, notebooks=None, jobs: int = 2, npm: str = "npm") -> dict:
    """Build the site into ``out`` (see the module doc); return the :func:`stage` report with
    ``pages`` (:func:`page_sizes`), ``vendored`` (files per package) and ``seconds``.

    Sphinx writes into a temporary folder (myst-nb puts its ``jupyter_execute`` folder beside its
    output), which replaces ``out`` when the build succeeded."""
    t0 = time.perf_counter()
    out = Path(out).resolve()
    replace_folder_check(out)                  # before the work: refuse early
    tarballs = fetch(Path(cache).resolve(), npm)
    with tempfile.TemporaryDirectory(prefix="pandas-nb-site-") as tmp:
        tmp = Path(tmp)
        report = stage(tmp / "src", notebooks)
        report["vendored"] = vendor(tarballs, tmp / "static")
        sphinx(tmp / "src", tmp / "html", tmp / "doctrees", tmp / "static", jobs)
        (tmp / "html" / MARKER).write_text("built by python -m site_src.build; replaced by the next build\n",
                                           encoding="utf-8")
        replace_folder(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(tmp / "html"), str(out))
    report["pages"] = page_sizes(out)
    report["seconds"] = time.perf_counter() - t0
    return report


def summary(report: dict) -> str:
    """A few lines on a build: pages, the largest, what shows live and what as a picture."""
    pages = report["pages"]
    largest = max(pages, key=pages.get)
    shown = [(stem, r["shown"], r["why"]) for stem, rows in report["widgets"].items() for r in rows]
    count = {k: sum(1 for _, s, _ in shown if s == k) for k in ("view", "player", "picture")}
    lines = [f"{len(pages)} pages in {report['seconds']:.0f} s; largest {largest} ({pages[largest] / 1e6:.2f} MB)",
             f"3D outputs: {count['view']} live views, {count['player']} players, {count['picture']} pictures"]
    missing = sorted({stem for stem, s, why in shown if s == "picture" and "notebooks/widgets" in why})
    if missing:
        lines.append("without widget state (run scripts/make_notebooks.py for them): " + ", ".join(missing))
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=REPO / "site", help="output folder (default: site/)")
    parser.add_argument("--cache", type=Path, default=REPO / ".cache" / "site",
                        help="where the npm tarballs are kept between builds (default: .cache/site/)")
    parser.add_argument("--jobs", type=int, default=2, help="Sphinx processes (default 2)")
    args = parser.parse_args(argv)
    try:
        report = build(args.out, args.cache, jobs=args.jobs)
    except SiteError as err:
        print(f"site: {err}", file=sys.stderr)
        return 1
    print(summary(report))
    print(f"open {args.out / 'index.html'}, or serve it: python -m http.server -d {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
