"""Stepping-stone planning (thesis ch. 7): terrains and the spline terrain cost (:mod:`.terrain`), the
one-step models a planner optimises through (:mod:`.planning_model`), the step-level MPC
(:mod:`.mpc`) and the real-time planner (:mod:`.realtime`).

Imports :mod:`~stepmap.optim.learning`, :mod:`~stepmap.optim.core` and :mod:`~stepmap.optim.infra`.
"""
