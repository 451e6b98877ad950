"""The planning entry points by the module that held them before they were split (transitional:
import from :mod:`.nlp`, :mod:`.planner` and :mod:`.run`)."""

from .nlp import InnerSolve, PlanNLP, solver_status  # noqa: F401
from .planner import Candidate, Plan, Planner, PlannerSettings  # noqa: F401
from .run import ExecutedStep, Run, execute_step, preparation_budget, run_baseline, run_mpc  # noqa: F401
