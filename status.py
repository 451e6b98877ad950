"""The status of a solve, one vocabulary for every result in stepmap (beside :class:`~stepmap.failures.Failure`).

A step either succeeds or fails with a :class:`~stepmap.failures.Failure` code; a *solve* (a fixed
point, an OCLF problem, a plan, a fit) ends with one :class:`Status`.  Every result dataclass says
success the same way: a ``status`` field and an ``ok`` property (``status is Status.SOLVED``).  The
enum derives from ``str`` so that statuses compare equal to their names and serialise to JSON as
plain strings.
"""

from enum import Enum


class Status(str, Enum):
    """How a solve ended."""

    SOLVED = "solved"                  #: converged, and the answer re-checked where the result says so
    INFEASIBLE = "infeasible"          #: the solver reports the problem infeasible (or it is, by a certificate)
    MAX_ITERATIONS = "max_iterations"  #: stopped at its iteration (or time) limit without converging
    SINGULAR = "singular"              #: a linear system on the way was singular (e.g. a Newton step)
    STEP_FAILED = "step_failed"        #: the step map failed at the answer (a Failure code says why)
    DEGENERATE = "degenerate"          #: a fixed point the model declares no valid cycle (e.g. standing still)
    FAILED = "failed"                  #: any other solver failure (the result's message says which)

    def __str__(self) -> str:
        return self.value

    @property
    def ok(self) -> bool:
        """True only for :attr:`SOLVED`."""
        return self is Status.SOLVED
