"""Configurations: the models' settings in parts (:class:`PaNDaSConfig`, :data:`PRESETS`; the
NJF-style baseline's :class:`NJFConfig`, :data:`NJF_PRESETS`) and the optimisation
(:class:`TrainConfig`).

A model configuration is composed of parts, each a plain dataclass with its own validation:

* ``arch``: the networks (:class:`PaNDaSArchitecture`, :class:`NJFArchitecture`), including the
  length unit ``coord_scale`` in which they see coordinates;
* ``loss``: the weights of the loss terms (:class:`LossConfig`, the same part for both models);
* ``resolution``: PaNDaS only, the resolution at which large meshes are encoded
  (:class:`ResolutionConfig`).

Every setting has a name that is unique across the parts, so a setting can also be given and
read by its name on the whole configuration: ``PaNDaSConfig(code_dim=16)``,
``PaNDaSConfig.preset("tiny", lambda_n=0.0)``, ``dataclasses.replace(config, coord_scale=2.0)``
and ``config.code_dim`` (which is ``config.arch.code_dim``; assigning ``config.code_dim`` sets
the part's field). The presets are such named settings.

All of them round-trip through JSON (``to_dict`` / ``from_dict``; a model configuration's dict
holds one dict per part); every checkpoint stores both the model's and the optimisation's
(:mod:`pandas_nb.checkpoint`, which also reads the flat dicts written before the parts existed).

>>> PaNDaSConfig.preset("tiny").code_dim
8
>>> cfg = PaNDaSConfig.preset("tiny", lambda_n=0.0)
>>> cfg.loss.lambda_n, sorted(cfg.to_dict())
(0.0, ['arch', 'loss', 'resolution'])
>>> PaNDaSConfig.from_dict(cfg.to_dict()) == cfg
True
>>> TrainConfig.from_dict(TrainConfig(steps=10).to_dict()).steps
10
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = ["Plateau", "PaNDaSArchitecture", "NJFArchitecture", "LossConfig", "ResolutionConfig", "ComposedConfig",
           "PaNDaSConfig", "PRESETS", "NJFConfig", "NJF_PRESETS", "TrainConfig"]


def _check_positive_ints(obj, names) -> None:
    for name in names:
        v = getattr(obj, name)
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise ValueError(f"{type(obj).__name__}.{name} must be a positive integer, got {v!r}")


def _check_known(cls, d: dict, where: str) -> None:
    unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise ValueError(f"{where}: unknown settings {unknown}")


@dataclass
class PaNDaSArchitecture:
    """The networks of PaNDaS (defaults: the authors' settings).

    Attributes:
        width: DiffusionNet ``C_width`` (both networks).
        n_blocks: DiffusionNet blocks (both networks).
        k_eig: eigenpairs used for spectral diffusion.
        local_dim: ``l``, local feature size per face.
        encoder_channels: ``C``, per-face features of the global encoder before aggregation.
        n_spectral: ``s``, eigenvectors the spectral aggregator projects on.
        code_dim: ``r``, size of the code z.
        gen_width, gen_layers, gen_groups: generator MLP ``gen_layers x (Linear(gen_width),
            GroupNorm(gen_groups), ReLU)``.
        aggregator: ``"spectral"`` (PaNDaS), ``"mean"`` or ``"max"`` (ablations).
        spectral_descriptor: ``"magnitude"`` (per-coefficient group RMS), ``"gram"`` (per-group
            channel Gram matrix, keeps relative signs), ``"bands"`` (channel Gram matrices over
            smooth windows of the spectrum) or ``"signed"`` (the paper's plain coefficients with
            canonical signs, for ablations): one class each, :data:`pandas_nb.spectral.DESCRIPTORS`.
        spectral_bands: number of windows of the ``"bands"`` descriptor.
        spectral_band_max: centre of its last window, in sphere-equivalent degree (``None``: the
            widest that ``n_spectral`` eigenvectors hold, :func:`pandas_nb.spectral.default_band_max`).
        spectral_scaling: ``"sqrt"`` (signed square root) or ``"rms"`` (Lipschitz) rescaling of
            the Gram entries of ``"gram"`` and ``"bands"`` (:func:`pandas_nb.spectral.gram_scaling`).
        degenerate_rtol: relative eigenvalue gap under which eigenvectors are pooled as one
            eigenspace by the ``"magnitude"`` and ``"gram"`` descriptors (see :mod:`pandas_nb.spectral`).
        dropout: dropout probability inside DiffusionNet blocks.
        coord_scale: length unit of the network inputs and of the loss (training sets it to the
            source's bounding-box diagonal; 1.0 means raw coordinates).
    """

    width: int = 128
    n_blocks: int = 4
    k_eig: int = 64
    local_dim: int = 64
    encoder_channels: int = 32
    n_spectral: int = 32
    code_dim: int = 64
    gen_width: int = 128
    gen_layers: int = 4
    gen_groups: int = 4
    aggregator: str = "spectral"
    spectral_descriptor: str = "magnitude"
    spectral_bands: int = 6
    spectral_band_max: float | None = None
    spectral_scaling: str = "sqrt"
    degenerate_rtol: float = 1e-3
    dropout: float = 0.0
    coord_scale: float = 1.0

    def __post_init__(self):
        from .spectral import AGGREGATORS, DESCRIPTORS, SCALINGS  # torch only when a config is built

        _check_positive_ints(self, ("width", "n_blocks", "k_eig", "local_dim", "encoder_channels", "n_spectral",
                                    "code_dim", "gen_width", "gen_layers", "gen_groups", "spectral_bands"))
        if self.aggregator not in AGGREGATORS:
            raise ValueError(f"PaNDaSArchitecture.aggregator must be one of {sorted(AGGREGATORS)}, got {self.aggregator!r}")
        if self.spectral_descriptor not in DESCRIPTORS:
            raise ValueError(f"PaNDaSArchitecture.spectral_descriptor must be one of {tuple(DESCRIPTORS)}, "
                             f"got {self.spectral_descriptor!r}")
        if self.spectral_scaling not in SCALINGS:
            raise ValueError(f"PaNDaSArchitecture.spectral_scaling must be one of {SCALINGS}, got {self.spectral_scaling!r}")
        if self.spectral_band_max is not None and not self.spectral_band_max > 0:
            raise ValueError(f"PaNDaSArchitecture.spectral_band_max must be > 0 or None, got {self.spectral_band_max!r}")
        if self.gen_width % self.gen_groups:
            raise ValueError(f"PaNDaSArchitecture.gen_width ({self.gen_width}) must be divisible by gen_groups "
                             f"({self.gen_groups})")
        if not self.coord_scale > 0:
            raise ValueError(f"PaNDaSArchitecture.coord_scale must be > 0, got {self.coord_scale!r}")
        if self.degenerate_rtol < 0 or not 0 <= self.dropout < 1:
            raise ValueError("PaNDaSArchitecture: degenerate_rtol must be >= 0 and dropout in [0, 1)")

    @property
    def n_eigenpairs(self) -> int:
        """Eigenpairs a mesh context must hold: ``max(k_eig, n_spectral)``."""
        return max(self.k_eig, self.n_spectral)


@dataclass
class NJFArchitecture:
    """The networks of the NJF-style baseline (:class:`pandas_nb.nn.njf.NJF`).

    Attributes:
        point_width, point_layers: the PointNet encoder of the target, ``point_layers x
            (Linear(point_width), ReLU)`` on each face's centroid and normal, then a max over faces.
        code_dim: size of the target's code ``z_T``.
        gen_width, gen_layers, gen_groups: the Jacobian MLP, as in :class:`PaNDaSArchitecture`.
        coord_scale: length unit of the network inputs and of the loss, as in :class:`PaNDaSArchitecture`.
    """

    point_width: int = 128
    point_layers: int = 3
    code_dim: int = 64
    gen_width: int = 128
    gen_layers: int = 4
    gen_groups: int = 4
    coord_scale: float = 1.0

    def __post_init__(self):
        _check_positive_ints(self, ("point_width", "point_layers", "code_dim", "gen_width", "gen_layers", "gen_groups"))
        if self.gen_width % self.gen_groups:
            raise ValueError(f"NJFArchitecture.gen_width ({self.gen_width}) must be divisible by gen_groups "
                             f"({self.gen_groups})")
        if not self.coord_scale > 0:
            raise ValueError(f"NJFArchitecture.coord_scale must be > 0, got {self.coord_scale!r}")


@dataclass
class LossConfig:
    """Weights of the loss terms (:func:`pandas_nb.losses.pandas_loss`), the same for every model kind.

    Attributes:
        lambda_n: weight of the normal term, relative to a vertex term in units of
            ``arch.coord_scale``: the paper's weight on raw coordinates is ``lambda_n * coord_scale**2``
            (see :mod:`pandas_nb.losses`).
        lambda_j: weight of the optional tangent Jacobian term (0: the paper's loss).
        vertex_weighting: ``"uniform"`` (the paper's vertex term, every vertex alike) or
            ``"motion"`` (each vertex weighted by the inverse of how far it moves over its source's
            training targets, so that small motions, a face's brows beside its jaw, count as much
            as large ones; :func:`pandas_nb.losses.motion_weights`).
        motion_floor: with ``"motion"``, a vertex that moves less than this fraction of the mean
            motion is weighted as if it moved that much (the weights are at most ``1 / motion_floor``
            times those of an average vertex).
    """

    lambda_n: float = 1e-5
    lambda_j: float = 0.0
    vertex_weighting: str = "uniform"
    motion_floor: float = 0.1

    def __post_init__(self):
        if not (self.lambda_n >= 0 and self.lambda_j >= 0):
            raise ValueError(f"LossConfig: lambda_n and lambda_j must be >= 0, got {self.lambda_n!r}, {self.lambda_j!r}")
        if self.vertex_weighting not in ("uniform", "motion"):
            raise ValueError(f"LossConfig.vertex_weighting must be 'uniform' or 'motion', got {self.vertex_weighting!r}")
        if not 0 < self.motion_floor <= 1:
            raise ValueError(f"LossConfig.motion_floor must be in (0, 1], got {self.motion_floor!r}")


@dataclass
class ResolutionConfig:
    """Where PaNDaS encodes a large mesh (:mod:`pandas_nb.resolution`).

    Attributes:
        encode_faces: resolution of the encoder. 0: every mesh is encoded as it is. ``k > 0``: a
            mesh with more than ``k`` faces is decimated to at most ``k`` faces (the rule
            ``decimation``) and the global encoder sees that coarse mesh; every mesh of the same
            connectivity is carried to it by the same barycentric map. Training on a large mesh
            sets it to the coarse face count it trained at.
        decimation: the rule of that decimation, one of :data:`pandas_nb.resolution.DECIMATORS`.
        local_features_at: where ``u = g(S)`` is computed for a source above ``encode_faces``:
            ``"fine"`` on the source itself, ``"coarse"`` on its coarse mesh, each fine face
            taking the features of the coarse face it lies on. The Poisson solve is always on
            the source itself.
    """

    encode_faces: int = 0
    decimation: str = "qslim"
    local_features_at: str = "fine"

    def __post_init__(self):
        from .resolution import DECIMATORS

        e = self.encode_faces
        if not isinstance(e, (int, np.integer)) or isinstance(e, bool) or not (e == 0 or e >= 4):
            raise ValueError(f"ResolutionConfig.encode_faces must be 0 (off) or an integer >= 4, got {e!r}")
        if self.decimation not in DECIMATORS:
            raise ValueError(f"ResolutionConfig.decimation must be one of {DECIMATORS}, got {self.decimation!r}")
        if self.local_features_at not in ("fine", "coarse"):
            raise ValueError(f"ResolutionConfig.local_features_at must be 'fine' or 'coarse', "
                             f"got {self.local_features_at!r}")


class ComposedConfig:
    """What :class:`PaNDaSConfig` and :class:`NJFConfig` share: a configuration made of parts.

    A subclass is a dataclass whose fields are the parts (``PARTS``: part name -> its class).
    The constructor takes the parts and any setting by its name (which overrides the part's);
    reading or assigning ``config.<setting>`` reads or sets the field of the part that owns it.
    The parts are copied, so two configurations never share one.
    """

    PARTS: ClassVar[dict[str, type]] = {}
    PRESETS: ClassVar[dict[str, dict]] = {}

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        owner: dict[str, str] = {}
        for part, part_cls in cls.PARTS.items():
            for f in dataclasses.fields(part_cls):
                if f.name in owner or f.name in cls.PARTS:
                    raise TypeError(f"{cls.__name__}: setting {f.name!r} is in two parts")
                owner[f.name] = part
        cls._owner = owner

    def __init__(self, **parts_and_settings):
        name = type(self).__name__
        unknown = sorted(set(parts_and_settings) - set(self.PARTS) - set(self._owner))
        if unknown:
            raise ValueError(f"{name}: unknown settings {unknown}")
        for part, part_cls in self.PARTS.items():
            given = parts_and_settings.get(part)
            if given is not None and not isinstance(given, part_cls):
                raise ValueError(f"{name}.{part} must be a {part_cls.__name__}, got {type(given).__name__}")
            own = {k: v for k, v in parts_and_settings.items() if self._owner.get(k) == part}
            value = part_cls(**own) if given is None else dataclasses.replace(given, **own)
            object.__setattr__(self, part, value)

    def __getattr__(self, name: str):
        part = type(self)._owner.get(name)
        if part is None or part not in self.__dict__:
            raise AttributeError(f"{type(self).__name__} has no setting {name!r}")
        return getattr(self.__dict__[part], name)

    def __setattr__(self, name: str, value) -> None:
        part = type(self)._owner.get(name)
        if part is not None:
            setattr(getattr(self, part), name, value)
        elif name in self.PARTS:
            object.__setattr__(self, name, value)
        else:
            raise AttributeError(f"{type(self).__name__} has no setting {name!r}")

    def to_dict(self) -> dict:
        """``{part: {setting: value}}``, plain JSON-able dicts."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict):
        """Inverse of :meth:`to_dict`; unknown parts or settings raise ``ValueError``."""
        _check_known(cls, d, cls.__name__)
        parts = {}
        for part, sub in d.items():
            if not isinstance(sub, dict):
                raise ValueError(f"{cls.__name__}.from_dict: part {part!r} must be a dict of settings, "
                                 f"got {type(sub).__name__}")
            _check_known(cls.PARTS[part], sub, f"{cls.__name__}.{part}")
            parts[part] = cls.PARTS[part](**sub)
        return cls(**parts)

    @classmethod
    def preset(cls, name: str, **overrides):
        """A named configuration (the class's presets), optionally with settings (or parts) overridden."""
        if name not in cls.PRESETS:
            raise ValueError(f"unknown preset {name!r} of {cls.__name__}; choose one of {sorted(cls.PRESETS)}")
        return cls(**{**cls.PRESETS[name], **overrides})


#: named PaNDaS settings. ``paper``: the authors' settings. ``cpu-fast``: reaches the hand goal on
#: two CPU cores in ten minutes. ``tiny``: tests and PANDAS_NB_FAST runs.
PRESETS: dict[str, dict] = {
    "paper": {},
    "cpu-fast": dict(width=64, n_blocks=2, k_eig=32, local_dim=64, encoder_channels=16, n_spectral=16,
                     code_dim=64, gen_width=128, gen_layers=3, gen_groups=4, lambda_n=1e-4,
                     spectral_descriptor="gram"),
    "tiny": dict(width=8, n_blocks=1, k_eig=8, local_dim=8, encoder_channels=4, n_spectral=6,
                 code_dim=8, gen_width=16, gen_layers=2, gen_groups=4, lambda_n=1e-4),
}


@dataclass(init=False)
class PaNDaSConfig(ComposedConfig):
    """PaNDaS's settings: ``PaNDaSConfig(arch=None, loss=None, resolution=None, **settings)``.

    Stored in every checkpoint. Defaults are the authors' settings; :meth:`preset` gives smaller
    ones. Settings by name (e.g. ``code_dim=16``) override the parts' (see :class:`ComposedConfig`).

    Attributes:
        arch: :class:`PaNDaSArchitecture`, the networks.
        loss: :class:`LossConfig`, the loss weights.
        resolution: :class:`ResolutionConfig`, where large meshes are encoded.
    """

    arch: PaNDaSArchitecture
    loss: LossConfig
    resolution: ResolutionConfig

    PARTS: ClassVar[dict[str, type]] = {"arch": PaNDaSArchitecture, "loss": LossConfig, "resolution": ResolutionConfig}
    PRESETS: ClassVar[dict[str, dict]] = PRESETS

    def __init__(self, arch: PaNDaSArchitecture | None = None, loss: LossConfig | None = None,
                 resolution: ResolutionConfig | None = None, **settings):
        super().__init__(arch=arch, loss=loss, resolution=resolution, **settings)


#: named NJF-style settings, matched to the PaNDaS presets of the same name: the same code size,
#: generator and loss weight (``cpu-fast``, ``tiny``), so that the comparison is of the features
#: and the code, not of the generator's capacity.
NJF_PRESETS: dict[str, dict] = {
    "paper": {},
    "cpu-fast": dict(point_width=64, point_layers=3, code_dim=64, gen_width=128, gen_layers=3, gen_groups=4,
                     lambda_n=1e-4),
    "tiny": dict(point_width=8, point_layers=1, code_dim=8, gen_width=16, gen_layers=2, gen_groups=4, lambda_n=1e-4),
}


@dataclass(init=False)
class NJFConfig(ComposedConfig):
    """The NJF-style baseline's settings (:class:`pandas_nb.nn.njf.NJF`):
    ``NJFConfig(arch=None, loss=None, **settings)``, as :class:`PaNDaSConfig` without a resolution part.

    Attributes:
        arch: :class:`NJFArchitecture`, the networks.
        loss: :class:`LossConfig`, the loss weights.
    """

    arch: NJFArchitecture
    loss: LossConfig

    PARTS: ClassVar[dict[str, type]] = {"arch": NJFArchitecture, "loss": LossConfig}
    PRESETS: ClassVar[dict[str, dict]] = NJF_PRESETS

    def __init__(self, arch: NJFArchitecture | None = None, loss: LossConfig | None = None, **settings):
        super().__init__(arch=arch, loss=loss, **settings)


@dataclass
class TrainConfig:
    """Optimisation settings (JSON-able; stored in checkpoints).

    Attributes:
        steps: total optimiser steps (a resumed run continues up to this number).
        batch_size: targets per step and process, all deforming the one source drawn for the step
            (4: a 2000-step run on ~30 meshes of ~2k faces takes about 7 minutes of one quiet core).
        lr: peak AdamW learning rate; warmup: linear warm-up steps; lr_min_ratio: the cosine
            schedule ends at ``lr * lr_min_ratio``.
        schedule: ``"cosine"`` (the learning rate falls from ``lr`` to ``lr * lr_min_ratio`` over
            ``steps``, or over the time budget) or ``"plateau"`` (it stays at ``lr`` until the
            validation error has not fallen by ``min_improvement`` (relative) for ``patience``
            validations in a row, then is multiplied by ``lr_decay``; after ``max_decays`` such
            drops, the next plateau ends the run, and the weights of the best validation are
            kept). ``steps`` and ``time_budget`` stay caps of a plateau run.
        patience, min_improvement, lr_decay, max_decays: the plateau rule (see ``schedule``).
        compile: run the Jacobian generator of training steps through ``torch.compile`` (needs a
            C++ compiler; about 1.2x faster steps on CPU after about 30 s of compilation per
            process, ``benchmarks/bench_train_step.py``); inference is not compiled.
        weight_decay: AdamW weight decay. grad_clip: max gradient norm (0: off).
        val_every: validate (and write the checkpoint) every this many steps, and at the end.
        max_val_shapes: validation uses at most this many val shapes (the first ones).
        seed: initialisation and sampling seed. device: ``"cpu"`` or ``"cuda"``.
        normalize_scale: set the model's ``coord_scale`` to the source's bounding-box diagonal.
        time_budget: if > 0, seconds of training loop (validation included): the run stops when
            they are spent (or at ``steps``, whichever comes first) and the cosine schedule follows
            the elapsed fraction of the budget instead of the step count. Such a run depends on
            the machine's speed, so it is not reproducible step for step.
        remeshed_sources: face counts of the dataset's ``remeshed/`` variants used as extra training
            sources: each training identity's rest pose carried onto that mesh, with
            ``remeshed_poses`` of its training poses carried over as targets
            (:mod:`pandas_nb.augment`); ``()``: the registered sources only.
        augment_faces: face counts of ``remeshed/`` variants on which scan-like encodings of the
            training targets are made: ``augment_poses`` training poses per identity carried onto
            each variant, with ``augment_holes`` holes (radius ``augment_hole_radius`` of the
            diagonal) and Gaussian noise ``augment_noise`` (of the diagonal), both drawn per pose. A drawn target is encoded on one of them with probability
            ``augment_fraction``; its loss stays on the registered pose. ``()``: no augmentation.
    """

    steps: int = 2000
    batch_size: int = 4
    lr: float = 2e-3
    warmup: int = 50
    lr_min_ratio: float = 0.02
    schedule: str = "cosine"
    patience: int = 3
    min_improvement: float = 0.01
    lr_decay: float = 0.3
    max_decays: int = 3
    compile: bool = False
    weight_decay: float = 1e-4
    grad_clip: float = 1.0
    val_every: int = 200
    max_val_shapes: int = 32
    seed: int = 0
    device: str = "cpu"
    normalize_scale: bool = True
    time_budget: float = 0.0
    remeshed_sources: tuple = ()
    remeshed_poses: int = 64
    augment_faces: tuple = ()
    augment_poses: int = 64
    augment_fraction: float = 0.5
    augment_noise: float = 0.002
    augment_holes: int = 2
    augment_hole_radius: float = 0.04

    def __post_init__(self):
        for name in ("remeshed_sources", "augment_faces"):
            v = getattr(self, name)
            if isinstance(v, (int, np.integer)) or any(isinstance(c, bool) or not isinstance(c, (int, np.integer))
                                                      or c < 4 for c in v):
                raise ValueError(f"TrainConfig.{name} must be a list of face counts (integers >= 4), got {v!r}")
            setattr(self, name, tuple(int(c) for c in v))
        if self.remeshed_poses < 0 or self.augment_poses < 0 or self.augment_holes < 0:
            raise ValueError("TrainConfig: remeshed_poses, augment_poses and augment_holes must be >= 0")
        if not 0 <= self.augment_fraction <= 1 or self.augment_noise < 0 or not self.augment_hole_radius > 0:
            raise ValueError("TrainConfig: augment_fraction must be in [0, 1], augment_noise >= 0, "
                             "augment_hole_radius > 0")
        if self.steps < 0 or self.batch_size < 1 or self.val_every < 1 or self.warmup < 0 or self.max_val_shapes < 0:
            raise ValueError("TrainConfig: steps, warmup, max_val_shapes must be >= 0; batch_size and val_every >= 1")
        if not self.lr > 0 or not 0 <= self.lr_min_ratio <= 1:
            raise ValueError(f"TrainConfig: lr must be > 0 and lr_min_ratio in [0, 1], got {self.lr}, {self.lr_min_ratio}")
        if self.time_budget < 0:
            raise ValueError(f"TrainConfig.time_budget must be >= 0 seconds, got {self.time_budget}")
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"TrainConfig.device must be 'cpu' or 'cuda', got {self.device!r}")
        if self.schedule not in ("cosine", "plateau"):
            raise ValueError(f"TrainConfig.schedule must be 'cosine' or 'plateau', got {self.schedule!r}")
        if self.patience < 1 or self.max_decays < 0 or not 0 < self.lr_decay < 1 or not 0 <= self.min_improvement < 1:
            raise ValueError("TrainConfig: patience >= 1, max_decays >= 0, lr_decay in (0, 1) and "
                             "min_improvement in [0, 1) for the plateau schedule")

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"TrainConfig: unknown settings {unknown}")
        return cls(**d)

    def lr_at(self, step: int, fraction: float | None = None, scale: float = 1.0) -> float:
        """Learning rate of ``step``: linear warm-up, then cosine from ``lr`` to ``lr * lr_min_ratio``
        over the steps (or over ``fraction`` in [0, 1] of a time budget, when given); with the
        ``"plateau"`` schedule ``lr * scale`` after the warm-up (``scale``: the product of the
        drops so far, :class:`Plateau`)."""
        if step < self.warmup:
            return self.lr * (step + 1) / self.warmup
        if self.schedule == "plateau":
            return self.lr * scale
        span = max(1, self.steps - self.warmup)
        frac = min(1.0, (step - self.warmup) / span if fraction is None else max(0.0, fraction))
        lo = self.lr * self.lr_min_ratio
        return lo + 0.5 * (self.lr - lo) * (1.0 + math.cos(math.pi * frac))


@dataclass
class Plateau:
    """The state of the ``"plateau"`` schedule (:attr:`TrainConfig.schedule`), JSON-able so that a
    resumed run continues it: the learning-rate ``scale``, the ``best`` validation error and its
    ``best_step``, the validations without improvement (``bad``), the drops so far (``decays``)
    and whether the run has ``stopped``.

    >>> tc = TrainConfig(schedule="plateau", patience=2, max_decays=1, lr_decay=0.5)
    >>> p = Plateau()
    >>> [p.update(v, step, tc) for step, v in enumerate([1.0, 0.9, 0.9, 0.9, 0.8, 0.8, 0.8])]
    ['best', 'best', 'wait', 'drop', 'best', 'wait', 'stop']
    >>> p.scale, p.best, p.best_step, p.stopped
    (0.5, 0.8, 4, True)
    """

    scale: float = 1.0
    best: float = float("inf")
    best_step: int = 0
    bad: int = 0
    decays: int = 0
    stopped: bool = False

    def update(self, error: float, step: int, tc: TrainConfig) -> str:
        """Take the validation ``error`` of ``step``: ``"best"`` (a new best, by more than
        ``tc.min_improvement`` relative), ``"wait"``, ``"drop"`` (the learning rate falls) or
        ``"stop"`` (a plateau after ``tc.max_decays`` drops)."""
        if error < self.best * (1.0 - tc.min_improvement):
            self.best, self.best_step, self.bad = float(error), int(step), 0
            return "best"
        self.bad += 1
        if self.bad < tc.patience:
            return "wait"
        if self.decays >= tc.max_decays:
            self.stopped = True
            return "stop"
        self.scale *= tc.lr_decay
        self.decays += 1
        self.bad = 0
        return "drop"

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> "Plateau":
        return cls(**(d or {}))
