"""stepmap: step-to-step (Poincare) maps of reduced-order legged-robot models.

SymPy derives each model (``stepmap.symbolic``), ``stepmap codegen`` prints CasADi
functions into ``stepmap.generated``, and ``stepmap.optim`` builds exact step maps,
limit cycles, controllers and planners on them.  ``stepmap.tools`` is the command line.
"""

__version__ = "0.1.0"
