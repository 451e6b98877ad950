"""OCLF control of one step by trajectory optimisation (thesis eqs 4.6-4.8, 5.3-5.4, 6.5-6.8).

Three parts, as a problem description is kept apart from its transcription and its solver:

* :mod:`.problem` -- :class:`OCLFProblem`, the frozen description (model, S, alpha, cost, bounds,
  control switch, transcription), and :class:`OCLFSolution`, one solve's result;
* :mod:`.transcription` -- :class:`SingleShooting` (the exact step map, compiled; the default) and
  :class:`MultipleShooting` (the step's segments, with the event-order search), each building
  its NLP once per process;
* :mod:`.solve` -- :class:`OCLF`, the problem around one fixed point: multistart, the
  transcription's attempts, and the re-check on the exact step map.

    problem = OCLFProblem("hopper", S=(1.0, 11.1), alpha=0.9)          # thesis 4.4.1
    sol = OCLF([5.0, 1.3], problem=problem).solve({"xdot": 4.2, "y": 1.48})
    sol = OCLF([5.0, 1.3], model="hopper", S=(1.0, 11.1)).solve([4.2, 1.48])   # the same, in one call
"""

from .problem import OCLFBounds, OCLFProblem, OCLFSolution
from .solve import FEASIBILITY_TOL, OCLF, oclf_solve
from .transcription import BACKOFF, MultipleShooting, SingleShooting

__all__ = ["OCLF", "OCLFProblem", "OCLFBounds", "OCLFSolution", "SingleShooting", "MultipleShooting",
           "oclf_solve", "FEASIBILITY_TOL", "BACKOFF"]
