"""pandas_nb: PaNDaS, learned shape interpolation with localized control, as a library and a course.

Modules are small and named after the maths: :mod:`pandas_nb.mesh` (loading and validation),
:mod:`pandas_nb.operators` (Laplacian, mass, gradient, eigenbasis), :mod:`pandas_nb.poisson`
(Jacobians <-> vertices).
"""

__version__ = "0.1.0"

# ``pandas_nb.pretrained(name)`` is the function (DESIGN.md). Its module is reached with
# ``from pandas_nb.pretrained import resolve_checkpoint`` or
# ``importlib.import_module("pandas_nb.pretrained")`` (``import pandas_nb.pretrained as m`` gives
# the function, since the package attribute is the function).
from pandas_nb.pretrained import pretrained  # noqa: E402

__all__ = ["pretrained"]
