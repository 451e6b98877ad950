"""Failure codes of a step, shared by the model declarations and the numerics.

A step either succeeds (``Failure.NONE``) or fails with exactly one of these codes; the code of
the first condition violated along the step is reported.  Model declarations
(``stepmap.symbolic``) name codes by their string names; ``stepmap.optim`` returns the enum.
A model may declare codes of its own (``ModelBuilder.failure_code``, numbered from 100); results
report those as ``stepmap.optim.core.model.ModelFailure`` (an int with a ``name``, like these).
This module has no dependencies so that both layers can import it.
"""

from enum import IntEnum


class Failure(IntEnum):
    """How a step ended: ``NONE``, or the first condition it violated (a model's own codes, from
    100, are reported as ``stepmap.optim.core.model.ModelFailure``)."""

    NONE = 0
    NON_FINITE_INPUT = 1       #: NaN or inf in the state, controls or parameters
    EVENT_NOT_FOUND = 2        #: a phase did not reach its terminal event within its time limit
    FELL_BACKWARDS = 3         #: forward speed reversed (walker: theta_dot >= 0; hopper: xdot < 0)
    FLIGHT_PHASE = 4           #: walker: vertical ground reaction <= 0 (eq 2.10)
    NO_FOOT_STRIKE = 5         #: walker: the swing foot never reached the ground
    NO_TOUCHDOWN = 6           #: hopper: the apex is below the touchdown height l0 cos(theta)
    BELOW_GROUND = 7           #: hopper: the body went below the ground
    TOOK_OFF_DOWNWARDS = 8     #: hopper: vertical velocity negative at take-off
    APEX_BELOW_LEG_LENGTH = 9  #: hopper: next apex below l0 (no swing-leg clearance, 7.4.1)
    SOLVER_FAILED = 10         #: an optimisation or root-finding solve did not converge
    OUTSIDE_SECTION = 11       #: the start state is outside the section bounds the model declares
    GUARD_STARTS_NEGATIVE = 12  #: a phase timed out whose terminal guard started negative (and enabled)
    ZERO_DURATION = 13         #: a numeric phase would end where it starts (its terminal guard at zero, not rising)


FAILURE_NAMES = tuple(f.name for f in Failure)
