"""The exact step map and what is computed directly on it (thesis 2.3-2.4, 4.2-4.3, 5.2, 6.2).

:mod:`.model` loads a generated model; :mod:`.integrate` is the event-located RK8 phase integrator,
:mod:`.compile` the compiled-C cache; :mod:`.step_map` assembles the step F(x, u, p) with AD
Jacobians and batches; :mod:`.shooting` transcribes one step for multiple shooting;
:mod:`.limit_cycle` finds fixed points and Floquet multipliers; :mod:`.lyapunov` holds the
quadratic orbital Lyapunov functions; :mod:`.reference` the independent scipy baselines.

Imports only :mod:`stepmap.optim.infra`.
"""
