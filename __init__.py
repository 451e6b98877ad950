"""stepmap: step-to-step (Poincare) maps of reduced-order legged-robot models.

SymPy derives each model (``stepmap.symbolic``), ``stepmap codegen`` prints CasADi
functions into ``stepmap.generated``, and ``stepmap.optim`` builds exact step maps,
limit cycles, controllers and planners on them.  ``stepmap.tools`` is the command line.
"""

from .version import __version__


def __getattr__(name):
    """``stepmap.load_model`` on first use (it imports sympy and casadi; ``import stepmap`` does not)."""
    if name == "load_model":
        from .models import load_model

        return load_model
    raise AttributeError(f"module 'stepmap' has no attribute {name!r}")


__all__ = ["load_model", "__version__"]
