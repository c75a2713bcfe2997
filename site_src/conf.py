"""Sphinx configuration of the course website (built by ``python -m site_src.build``, which stages
the sources and passes the vendored JavaScript folder as ``html_static_path``)."""

project = "pandas-nb"
author = "pandas-nb contributors"
copyright = "pandas-nb contributors (MIT)"
html_title = "pandas-nb: the course"

extensions = ["myst_nb"]
root_doc = "index"
source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints"]

# the notebooks are shown as scripts/make_notebooks.py saved them: never run here
nb_execution_mode = "off"
nb_merge_streams = True
myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 4              # GitHub-style anchors (#the-ict-face-...), as the docs link them
myst_dmath_double_inline = True

html_theme = "furo"
html_static_path = ["_static"]        # + the vendored JavaScript (site_src.build)
html_css_files = ["pandas-nb-site.css"]
html_copy_source = False
html_show_sourcelink = False
html_last_updated_fmt = None

# offline: every script from the site's own _static folder (vendored by site_src.build), none from a CDN
mathjax_path = "vendor/mathjax/tex-svg.js"
nb_ipywidgets_js = {
    "vendor/requirejs/require.js": {},
    "vendor/html-manager/libembed-amd.js": {},
    "pandas-nb-widgets.js": {},
}


def setup(app):
    # some lesson titles carry maths ($u$), and the sidebar lists them on every page: load MathJax
    # on every page, not only on those whose body has a formula
    app.set_html_assets_policy("always")
