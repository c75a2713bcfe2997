"""The course as a static website (``bash scripts/site.sh`` writes it to ``site/``).

- :mod:`site_src.build`: stage the README, the notebooks, ``docs/`` and the exercise pages, vendor
  the JavaScript, run Sphinx (myst-nb).
- :mod:`site_src.embed`: the widget state of the notebooks' 3D outputs, from the kernel that made
  them (``describe``, ``harvest``, called by ``scripts/make_notebooks.py``) to the page that shows
  them (``merge``).
- :mod:`site_src.exercises`: one exercises page per lesson, from the notebook's "Exercises" section
  and the worked solutions in ``notebooks/solutions/``.
- ``conf.py``, ``_static/``: the Sphinx configuration and the page's own JavaScript and CSS.
"""
