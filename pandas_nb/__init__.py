"""pandas_nb: PaNDaS, learned shape interpolation with localized control, as a library and a course.

Modules are small and named after the maths: :mod:`pandas_nb.mesh` (loading and validation),
:mod:`pandas_nb.operators` (Laplacian, mass, gradient, eigenbasis), :mod:`pandas_nb.poisson`
(Jacobians <-> vertices).
"""

__version__ = "0.1.0"
