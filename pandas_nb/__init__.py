"""pandas_nb: PaNDaS, learned shape interpolation with localized control, as a library and a course.

The design, the path of a mesh through the method and the interfaces kept stable are in
``docs/design.md``. Modules are small and named after what they compute:

- geometry: :mod:`~pandas_nb.mesh` (arrays, loading and saving, validation, normals, areas,
  components), :mod:`~pandas_nb.operators` (Laplacian, mass, gradient, eigenbasis, DiffusionNet
  operators), :mod:`~pandas_nb.cache` (the content-hash disk cache), :mod:`~pandas_nb.poisson`
  (Jacobians <-> vertices), :mod:`~pandas_nb.spectral` (spectral aggregation),
  :mod:`~pandas_nb.resolution` (decimation and barycentric maps between two resolutions),
  :mod:`~pandas_nb.metrics`, :mod:`~pandas_nb.align` (rigid alignment), :mod:`~pandas_nb.course`
  (the notebooks' run sizes and checks);
- the model: :mod:`~pandas_nb.config` (architecture and training settings), :mod:`pandas_nb.nn`
  (the ``JacobianModel`` base and its contexts, DiffusionNet, encoders, Jacobian generator, the
  ``PaNDaS`` module, the NJF-style model), :mod:`~pandas_nb.losses`;
- data and training: :mod:`~pandas_nb.dataset` (the dataset folder), :mod:`~pandas_nb.checkpoint`
  (file format, shipped names), :mod:`~pandas_nb.coarse` (large meshes: train coarse, decode fine),
  :mod:`~pandas_nb.sampler` (what a training step draws), :mod:`~pandas_nb.distributed` (DDP),
  :mod:`~pandas_nb.augment` (other triangulations of a pose), :mod:`~pandas_nb.gallery` (the demo's
  targets), :mod:`~pandas_nb.frames` (the frame folder), :mod:`pandas_nb.data` (real meshes shipped
  with the package);
- using a model: :mod:`~pandas_nb.masks` (per-face masks, geodesics), :mod:`~pandas_nb.interpolate`
  (interpolation, pose mixing, code statistics), :mod:`~pandas_nb.baselines` (what PaNDaS is
  compared with), :mod:`pandas_nb.evaluate` (the registry of experiments);
- training: :mod:`~pandas_nb.train` (the loop and its parts, the ``train`` command);
- :mod:`pandas_nb.viz` (widgets and static pictures), :mod:`pandas_nb.demo` (the classroom page),
  :mod:`~pandas_nb.cli` (``python -m pandas_nb``).

``pandas_nb.pretrained(name)`` is the path of a shipped checkpoint (:func:`pandas_nb.checkpoint.pretrained`).
The tooling that rebuilds the checkpoints, the galleries and the results page is in ``tools/`` of
the repository, not in the package.
"""

__version__ = "0.1.0"

from pandas_nb.checkpoint import pretrained  # noqa: E402

__all__ = ["pretrained"]
