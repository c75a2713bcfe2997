"""Neural parts of PaNDaS: DiffusionNet, the two encoders, the Jacobian generator, the models.

The model kinds share :class:`~pandas_nb.nn.base.JacobianModel` (capabilities, codes, decoding)
and the context types of :mod:`pandas_nb.nn.context`; their settings live in
:mod:`pandas_nb.config`.

>>> from pandas_nb.config import PaNDaSConfig
>>> from pandas_nb.nn import PaNDaS
>>> PaNDaS(PaNDaSConfig.preset("tiny")).config.arch.code_dim
8
"""

from .base import JacobianModel
from .context import ContextCache, EncodingContext, SourceContext, SpectralEncodingContext, SpectralSourceContext
from .diffusion_net import DiffusionNet, DiffusionTensors, diffusion_tensors
from .encoder import GlobalEncoder, LocalFeatureNet
from .generator import JacobianGenerator
from .model import PaNDaS
from .njf import NJF

__all__ = [
    "DiffusionNet", "DiffusionTensors", "diffusion_tensors", "GlobalEncoder", "LocalFeatureNet",
    "JacobianGenerator", "JacobianModel", "ContextCache", "EncodingContext", "SourceContext",
    "SpectralEncodingContext", "SpectralSourceContext", "PaNDaS", "NJF",
]
