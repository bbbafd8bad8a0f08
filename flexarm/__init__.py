"""flexarm: finite-element model, compiled kernels and the nonlinear feedback controller of a flexible arm."""

from .params import ArmParams
from .model import Arm
from ._compile import KernelError

__version__ = "0.1.0"

__all__ = ["ArmParams", "Arm", "KernelError", "__version__"]
