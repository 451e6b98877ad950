"""Agility by composing limit cycles (thesis ch. 5-6): region-of-attraction estimates (:mod:`.roa`),
the cycle library (:mod:`.library`), funnel transitions (:mod:`.compose`, Algorithm 1) and RRT / RRT*
over regions of attraction (:mod:`.rrt`, Algorithm 2).

Imports :mod:`~stepmap.optim.control` and the layers below it.
"""
