"""SymPy layer: model declaration API, mechanics helpers, models and the CasADi printer.

Imports sympy only (never casadi); ``stepmap codegen`` turns its models into ``stepmap.generated``.
"""

from .model import Model, ModelBuilder, ModelError

__all__ = ["Model", "ModelBuilder", "ModelError"]
