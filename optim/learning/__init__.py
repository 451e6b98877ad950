"""Models learnt from data (thesis 4.4.3.3, 6.5.2.2, 7.3.2, 7.4.2): step datasets with failure labels
(:mod:`.dataset`), polynomial surrogates of the step map (:mod:`.surrogate`), the success classifier
(:mod:`.feasibility`) and multilayer perceptrons as CasADi expressions (:mod:`.neural`).

Imports :mod:`~stepmap.optim.core` and :mod:`~stepmap.optim.infra`.
"""
