"""Symbolic finite-element derivation of the flexible arm and emission of its C kernels."""

GENERATOR_VERSION = "0.1.0"

from .model import ArmModel, derive_model  # noqa: E402
from .emit import emit_model  # noqa: E402,F401

__all__ = ["GENERATOR_VERSION", "ArmModel", "derive_model", "emit_model"]
