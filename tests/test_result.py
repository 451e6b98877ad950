"""One result base (result.py): status, message, seconds and ``ok`` on every solve's result, and
one JSON encoder: a status by name, no failure as null, arrays as lists, nested results as JSON."""

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest

from stepmap.failures import Failure
from stepmap.optim.core.limit_cycle import Continuation, continuation, fixed_point
from stepmap.optim.core.model import ModelFailure
from stepmap.result import Result, to_json
from stepmap.status import Status


@dataclass(frozen=True)
class Root(Result):
    x: np.ndarray
    failure: Failure = Failure.NONE
    json_extra = ("norm",)

    @property
    def norm(self) -> float:
        return float(np.linalg.norm(self.x))


def test_the_base_fields_are_keyword_only_after_the_results_own():
    r = Root(np.array([3.0, 4.0]), status=Status.SOLVED)
    assert r.ok and r.message == "" and math.isnan(r.seconds)
    assert list(r.as_json()) == ["x", "failure", "status", "message", "seconds", "norm"]
    assert r.as_json()["norm"] == 5.0
    with pytest.raises(TypeError):
        Root(np.zeros(2), Failure.NONE, Status.SOLVED)            # status is keyword-only
    with pytest.raises(TypeError):
        Root(np.zeros(2))                                          # and required
    assert not Root(np.zeros(2), status=Status.MAX_ITERATIONS).ok


def test_the_one_encoder():
    assert to_json(Status.INFEASIBLE) == "infeasible"
    assert to_json(Failure.NONE) is None and to_json(Failure.NO_TOUCHDOWN) == "NO_TOUCHDOWN"
    assert to_json(ModelFailure(100, "NO_LIFT")) == "NO_LIFT"
    assert to_json({"a": np.array([[1, 2]]), 3: (np.float64(0.5), np.int64(2), True)}) == \
        {"a": [[1, 2]], "3": [0.5, 2, True]}
    nested = Root(np.array([1.0]), failure=Failure.BELOW_GROUND, status=Status.STEP_FAILED, message="m", seconds=2.0)
    assert to_json({"r": nested}) == {"r": {"x": [1.0], "failure": "BELOW_GROUND", "status": "step_failed",
                                            "message": "m", "seconds": 2.0, "norm": 1.0}}


def test_a_limit_cycle_and_its_family_write_through_the_encoder():
    lc = fixed_point("simplest_walker", parameters={"gamma": 0.009})
    assert isinstance(lc, Result) and lc.ok and lc.seconds > 0
    d = json.loads(json.dumps(lc.as_json()))
    assert d["failure"] is None and d["status"] == "solved" and "jacobian" not in d
    assert d["max_multiplier"] == pytest.approx(lc.max_multiplier) and d["multipliers"][0] == pytest.approx(
        abs(lc.multipliers[0]))
    fam = continuation("simplest_walker", "gamma", [0.009, 0.0095], lc.state)
    assert isinstance(fam, Continuation) and fam.ok
    j = fam.as_json()
    assert j["status"] == "solved" and j["values"] == pytest.approx([0.009, 0.0095]) and len(j["cycles"]) == 2


#: dataclasses with a ``status`` that are not a solve's result: one attempt's verdict inside an
#: OCLF solve, and a status per state of a set of solves
NOT_RESULTS = {"Verdict", "StateSolves"}


def test_every_solve_result_is_a_result():
    """Every dataclass under optim/ that has a ``status`` inherits it from :class:`Result`."""
    import importlib
    import pkgutil
    from dataclasses import fields, is_dataclass

    import stepmap.optim

    found, bad = set(), []
    for info in pkgutil.walk_packages(stepmap.optim.__path__, "stepmap.optim."):
        module = importlib.import_module(info.name)
        for name, cls in vars(module).items():
            if isinstance(cls, type) and is_dataclass(cls) and cls.__module__ == info.name and name not in NOT_RESULTS \
                    and ("status" in {f.name for f in fields(cls)} or isinstance(getattr(cls, "status", None), property)):
                found.add(name)
                if not issubclass(cls, Result):
                    bad.append(f"{info.name}.{name}")
    assert not bad, f"results without the Result base: {bad}"
    assert {"LimitCycle", "Continuation", "OCLFSolution", "RRTPlan", "FunnelPlan", "TrainResult",
            "NominalCycle", "Plan", "Candidate", "InnerSolve", "Run"} <= found
