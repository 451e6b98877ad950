"""Stepping-stone planning (thesis ch. 7) for any model that declares a planning interface
(``ModelBuilder.planning``): the interface as read from META (:mod:`.interface`) and resolved into
vectors (:mod:`.problem`), terrains and the spline terrain cost (:mod:`.terrain`), the one-step
models a planner optimises through (:mod:`.planning_model`), the NLP of eq 7.3 (:mod:`.nlp`), the
converged planner (:mod:`.planner`), the real-time planner (:mod:`.realtime`) and the closed-loop
runs (:mod:`.run`).

Imports :mod:`~stepmap.optim.learning`, :mod:`~stepmap.optim.core` and :mod:`~stepmap.optim.infra`.
"""
