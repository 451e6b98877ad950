"""Once-per-step control (thesis ch. 2-4, 6): OCLF trajectory optimisation (:mod:`.oclf`), the
model's declared control switch (:mod:`.switch`; the hopper's energy-switched forces), tabulation on level sets
(:mod:`.tabulation`), fitted policies (:mod:`.policy`) and policies over fixed points
(:mod:`.cycle_policy`) and the walkers' controllers (:mod:`.walker_control`).  The comparison with
the hopper's published SNOPT solutions is a report's (``stepmap.tools.experiments.peer_solutions``).

Imports :mod:`~stepmap.optim.learning`, :mod:`~stepmap.optim.core` and :mod:`~stepmap.optim.infra`.
"""
