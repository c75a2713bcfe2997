"""Configurations: the model's architecture and loss (:class:`PaNDaSConfig`, :data:`PRESETS`), the
NJF-style baseline's (:class:`NJFConfig`, :data:`NJF_PRESETS`) and the optimisation
(:class:`TrainConfig`).

Plain dataclasses that round-trip through JSON (``to_dict`` / ``from_dict``); every checkpoint
stores both (:mod:`pandas_nb.checkpoint`). They sit below the model, the training loop and the
checkpoint code, which all import them (``pandas_nb.nn.model`` and ``pandas_nb.train`` re-export
them under their old names).

>>> PaNDaSConfig.preset("tiny").code_dim
8
>>> TrainConfig.from_dict(TrainConfig(steps=10).to_dict()).steps
10
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PaNDaSConfig", "PRESETS", "NJFConfig", "NJF_PRESETS", "TrainConfig"]


@dataclass
class PaNDaSConfig:
    """Architecture and loss settings (JSON-able; stored in every checkpoint).

    Defaults are the authors' settings; :meth:`preset` gives smaller ones.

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
            canonical signs, for ablations), see :mod:`pandas_nb.spectral`.
        spectral_bands: number of windows of the ``"bands"`` descriptor.
        spectral_band_max: centre of its last window, in sphere-equivalent degree (``None``: the
            widest that ``n_spectral`` eigenvectors hold, :func:`pandas_nb.spectral.default_band_max`).
        spectral_scaling: ``"sqrt"`` (signed square root) or ``"rms"`` (Lipschitz) rescaling of
            the Gram entries of ``"gram"`` and ``"bands"`` (:func:`pandas_nb.spectral.gram_scaling`).
        degenerate_rtol: relative eigenvalue gap under which eigenvectors are pooled as one
            eigenspace by the spectral aggregator (see :mod:`pandas_nb.spectral`).
        lambda_n: weight of the normal term of the loss (:func:`pandas_nb.losses.pandas_loss`),
            relative to a vertex term in units of ``coord_scale``: the paper's weight on raw
            coordinates is ``lambda_n * coord_scale**2`` (see :mod:`pandas_nb.losses`).
        lambda_j: weight of the optional tangent Jacobian term of the loss (0: the paper's loss).
        coord_scale: length unit of the network inputs and of the loss (training sets it to the
            source's bounding-box diagonal; 1.0 means raw coordinates).
        dropout: dropout probability inside DiffusionNet blocks.
        encode_faces: resolution of the encoder (:mod:`pandas_nb.resolution`). 0: every mesh is
            encoded as it is. ``k > 0``: a mesh with more than ``k`` faces is decimated to at most
            ``k`` faces (the rule ``decimation``) and the global encoder sees that coarse mesh;
            every mesh of the same connectivity is carried to it by the same barycentric map.
            Training on a large mesh sets it to the coarse face count it trained at.
        decimation: the rule of that decimation, one of :data:`pandas_nb.resolution.DECIMATORS`.
        local_features_at: where ``u = g(S)`` is computed for a source above ``encode_faces``:
            ``"fine"`` on the source itself, ``"coarse"`` on its coarse mesh, each fine face
            taking the features of the coarse face it lies on. The Poisson solve is always on
            the source itself.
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
    lambda_n: float = 1e-5
    lambda_j: float = 0.0
    coord_scale: float = 1.0
    dropout: float = 0.0
    encode_faces: int = 0
    decimation: str = "qslim"
    local_features_at: str = "fine"

    def __post_init__(self):
        from .resolution import DECIMATORS
        from .spectral import AGGREGATORS, DESCRIPTORS, SCALINGS  # torch only when a config is built

        for name in ("width", "n_blocks", "k_eig", "local_dim", "encoder_channels", "n_spectral",
                     "code_dim", "gen_width", "gen_layers", "gen_groups", "spectral_bands"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f"PaNDaSConfig.{name} must be a positive integer, got {v!r}")
        if self.aggregator not in AGGREGATORS:
            raise ValueError(f"PaNDaSConfig.aggregator must be one of {sorted(AGGREGATORS)}, got {self.aggregator!r}")
        if self.spectral_descriptor not in DESCRIPTORS:
            raise ValueError(f"PaNDaSConfig.spectral_descriptor must be one of {DESCRIPTORS}, got {self.spectral_descriptor!r}")
        if self.spectral_scaling not in SCALINGS:
            raise ValueError(f"PaNDaSConfig.spectral_scaling must be one of {SCALINGS}, got {self.spectral_scaling!r}")
        if self.spectral_band_max is not None and not self.spectral_band_max > 0:
            raise ValueError(f"PaNDaSConfig.spectral_band_max must be > 0 or None, got {self.spectral_band_max!r}")
        if self.gen_width % self.gen_groups:
            raise ValueError(f"PaNDaSConfig.gen_width ({self.gen_width}) must be divisible by gen_groups ({self.gen_groups})")
        if not self.coord_scale > 0:
            raise ValueError(f"PaNDaSConfig.coord_scale must be > 0, got {self.coord_scale!r}")
        if self.lambda_n < 0 or self.lambda_j < 0 or self.degenerate_rtol < 0 or not 0 <= self.dropout < 1:
            raise ValueError("PaNDaSConfig: lambda_n, lambda_j and degenerate_rtol must be >= 0 and dropout in [0, 1)")
        e = self.encode_faces
        if not isinstance(e, (int, np.integer)) or isinstance(e, bool) or not (e == 0 or e >= 4):
            raise ValueError(f"PaNDaSConfig.encode_faces must be 0 (off) or an integer >= 4, got {e!r}")
        if self.decimation not in DECIMATORS:
            raise ValueError(f"PaNDaSConfig.decimation must be one of {DECIMATORS}, got {self.decimation!r}")
        if self.local_features_at not in ("fine", "coarse"):
            raise ValueError(f"PaNDaSConfig.local_features_at must be 'fine' or 'coarse', got {self.local_features_at!r}")

    @property
    def n_eigenpairs(self) -> int:
        """Eigenpairs a :class:`MeshContext` must hold: ``max(k_eig, n_spectral)``."""
        return max(self.k_eig, self.n_spectral)

    def to_dict(self) -> dict:
        """Plain dict of the fields."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "PaNDaSConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"PaNDaSConfig: unknown settings {unknown}")
        return cls(**d)

    @classmethod
    def preset(cls, name: str, **overrides) -> "PaNDaSConfig":
        """A named configuration (:data:`PRESETS`), optionally with fields overridden."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
        return cls(**{**PRESETS[name], **overrides})


#: named architectures. ``paper``: the authors' settings. ``cpu-fast``: reaches the hand goal on
#: two CPU cores in ten minutes. ``tiny``: tests and PANDAS_NB_FAST runs.
PRESETS: dict[str, dict] = {
    "paper": {},
    "cpu-fast": dict(width=64, n_blocks=2, k_eig=32, local_dim=64, encoder_channels=16, n_spectral=16,
                     code_dim=64, gen_width=128, gen_layers=3, gen_groups=4, lambda_n=1e-4,
                     spectral_descriptor="gram"),
    "tiny": dict(width=8, n_blocks=1, k_eig=8, local_dim=8, encoder_channels=4, n_spectral=6,
                 code_dim=8, gen_width=16, gen_layers=2, gen_groups=4, lambda_n=1e-4),
}


@dataclass
class NJFConfig:
    """Architecture and loss of the NJF-style baseline (:class:`pandas_nb.nn.njf.NJF`); JSON-able.

    Attributes:
        point_width, point_layers: the PointNet encoder of the target, ``point_layers x
            (Linear(point_width), ReLU)`` on each face's centroid and normal, then a max over faces.
        code_dim: size of the target's code ``z_T``.
        gen_width, gen_layers, gen_groups: the Jacobian MLP, as in :class:`PaNDaSConfig`.
        lambda_n, lambda_j, coord_scale: the loss and length unit, as in :class:`PaNDaSConfig`.
    """

    point_width: int = 128
    point_layers: int = 3
    code_dim: int = 64
    gen_width: int = 128
    gen_layers: int = 4
    gen_groups: int = 4
    lambda_n: float = 1e-5
    lambda_j: float = 0.0
    coord_scale: float = 1.0

    def __post_init__(self):
        for name in ("point_width", "point_layers", "code_dim", "gen_width", "gen_layers", "gen_groups"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f"NJFConfig.{name} must be a positive integer, got {v!r}")
        if self.gen_width % self.gen_groups:
            raise ValueError(f"NJFConfig.gen_width ({self.gen_width}) must be divisible by gen_groups ({self.gen_groups})")
        if not self.coord_scale > 0:
            raise ValueError(f"NJFConfig.coord_scale must be > 0, got {self.coord_scale!r}")
        if self.lambda_n < 0 or self.lambda_j < 0:
            raise ValueError("NJFConfig: lambda_n and lambda_j must be >= 0")

    def to_dict(self) -> dict:
        """Plain dict of the fields."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "NJFConfig":
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"NJFConfig: unknown settings {unknown}")
        return cls(**d)

    @classmethod
    def preset(cls, name: str, **overrides) -> "NJFConfig":
        """A named configuration (:data:`NJF_PRESETS`), optionally with fields overridden."""
        if name not in NJF_PRESETS:
            raise ValueError(f"unknown NJF preset {name!r}; choose one of {sorted(NJF_PRESETS)}")
        return cls(**{**NJF_PRESETS[name], **overrides})


#: named NJF-style architectures, matched to the PaNDaS presets of the same name: the same code
#: size, generator and loss weight (``cpu-fast``, ``tiny``), so that the comparison is of the
#: features and the code, not of the generator's capacity.
NJF_PRESETS: dict[str, dict] = {
    "paper": {},
    "cpu-fast": dict(point_width=64, point_layers=3, code_dim=64, gen_width=128, gen_layers=3, gen_groups=4,
                     lambda_n=1e-4),
    "tiny": dict(point_width=8, point_layers=1, code_dim=8, gen_width=16, gen_layers=2, gen_groups=4, lambda_n=1e-4),
}


@dataclass
class TrainConfig:
    """Optimisation settings (JSON-able; stored in checkpoints).

    Attributes:
        steps: total optimiser steps (a resumed run continues up to this number).
        batch_size: targets per step and process, all deforming the one source drawn for the step
            (4: a 2000-step run on ~30 meshes of ~2k faces takes about 7 minutes of one quiet core).
        lr: peak AdamW learning rate; warmup: linear warm-up steps; lr_min_ratio: the cosine
            schedule ends at ``lr * lr_min_ratio``.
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

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ValueError(f"TrainConfig: unknown settings {unknown}")
        return cls(**d)

    def lr_at(self, step: int, fraction: float | None = None) -> float:
        """Learning rate of ``step``: linear warm-up, then cosine from ``lr`` to ``lr * lr_min_ratio``
        over the steps (or over ``fraction`` in [0, 1] of a time budget, when given)."""
        if step < self.warmup:
            return self.lr * (step + 1) / self.warmup
        span = max(1, self.steps - self.warmup)
        frac = min(1.0, (step - self.warmup) / span if fraction is None else max(0.0, fraction))
        lo = self.lr * self.lr_min_ratio
        return lo + 0.5 * (self.lr - lo) * (1.0 + math.cos(math.pi * frac))
