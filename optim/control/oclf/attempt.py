"""One attempt of an OCLF solve, its verdict on the exact step map, and what a transcription's
attempts need of the solve (:class:`AttemptRunner`, which :class:`~stepmap.optim.control.oclf.solve.OCLF`
is): the transcription decides which NLPs to try, the solve runs and judges each.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ....status import Status
from ...core.model import GeneratedModel
from ...core.step_map import StepMap

#: the order in which verdicts are preferred (then by cost): an attempt stopped at IPOPT's limit
#: ranks above one that failed otherwise, since more iterations may still solve it
_RANK = {Status.SOLVED: 0, Status.INFEASIBLE: 1, Status.MAX_ITERATIONS: 2, Status.FAILED: 3}


@dataclass(frozen=True)
class Attempt:
    """A raw NLP solve, before the exact re-simulation."""

    u: np.ndarray
    w: np.ndarray
    solver_status: str
    iterations: int


@dataclass(frozen=True)
class Verdict:
    """An attempt judged on the exact step map."""

    status: Status
    cost: float
    u: np.ndarray
    solver_status: str
    message: str
    violation: float = 0.0     # V_next - (1 - alpha) V on the exact map (when it steps)

    def better_than(self, other: "Verdict | None") -> bool:
        return other is None or (_RANK[self.status], self.cost) < (_RANK[other.status], other.cost)


class AttemptRunner(Protocol):
    """The part of an OCLF solve a transcription's ``attempts`` uses."""

    F: StepMap
    model: GeneratedModel
    p: np.ndarray
    cost: str
    ipopt: tuple                #: IPOPT options (name without "ipopt.", value) pairs

    def run(self, nlp, x, u0, w0, backoff: float, box) -> Attempt:
        """Solve ``nlp`` from controls ``u0`` (and transcription variables ``w0``)."""

    def judge(self, x, Vk, att: Attempt, box) -> Verdict:
        """The attempt re-simulated on the exact step map."""


__all__ = ["Attempt", "Verdict", "AttemptRunner"]
