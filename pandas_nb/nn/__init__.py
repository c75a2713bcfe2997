"""Neural parts of PaNDaS: DiffusionNet, the two encoders, the Jacobian generator, the model.

>>> from pandas_nb.nn import PaNDaS, PaNDaSConfig
>>> PaNDaS(PaNDaSConfig.preset("tiny")).config.code_dim
8
"""

from .diffusion_net import DiffusionNet, DiffusionTensors, diffusion_tensors
from .encoder import GlobalEncoder, LocalFeatureNet
from .generator import JacobianGenerator
from .model import PRESETS, MeshContext, PaNDaS, PaNDaSConfig

__all__ = [
    "DiffusionNet", "DiffusionTensors", "diffusion_tensors", "GlobalEncoder", "LocalFeatureNet",
    "JacobianGenerator", "PRESETS", "MeshContext", "PaNDaS", "PaNDaSConfig",
]
