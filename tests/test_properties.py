"""Property-based checks (hypothesis) of the step map's input handling and invariants, on every
route an input can take (mapping, vector, batch): a step either raises InputError naming what
is wrong or returns a valid Failure code, with finite outputs exactly when it succeeds, and a
batch row is bit for bit the single step.  Example counts are bounded; there is no deadline
(a wall-clock limit would make the suite depend on the machine's load)."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stepmap.errors import InputError
from stepmap.failures import Failure
from stepmap.optim.core.step_map import step_map

MODELS = ("hopper", "simplest_walker")


def outputs_finite(outputs: dict) -> bool:
    """Every output finite; the one exception is a cost per distance (MCOT) of a step that goes
    nowhere (a hop in place, xdot = 0): +inf, its limit, not a failure."""
    bad = {k for k, v in outputs.items() if not math.isfinite(v)}
    return not bad or (bad == {"mcot"} and outputs["mcot"] == math.inf and outputs.get("step_length") == 0.0)
PROPERTY = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

any_float = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.floats(-10.0, 10.0), st.sampled_from([0.0, -0.0, 1e-300, -1e300]))


def near(q, width: float = 3.0):
    """Values around a quantity's default (where steps may succeed), its bounds and beyond."""
    centre = q.default if q.default is not None and math.isfinite(q.default) else 0.0
    return st.one_of(st.floats(centre - width, centre + width), any_float,
                     st.sampled_from([v for v in (q.lower, q.upper) if math.isfinite(v)] or [centre]))


def rows(model, n):
    quantities = (*model.section, *model.controls)
    return st.lists(st.tuples(*(near(q) for q in quantities)), min_size=n, max_size=n)


def in_range(model, p) -> bool:
    return all(math.isfinite(v) and q.lower <= v <= q.upper for q, v in zip(model.parameters, p))


def controls_in_range(model, u) -> bool:
    """Controls inside their declared bounds (issue 25 item 4: outside them a step is refused)."""
    return all(q.lower <= v <= q.upper for q, v in zip(model.controls, u))


@pytest.mark.parametrize("name", MODELS)
def test_a_single_step_is_a_result_or_a_named_refusal(name):
    F = step_map(name)
    m = F.model

    @PROPERTY
    @given(row=rows(m, 1), p=st.tuples(*(near(q) for q in m.parameters)))
    def check(row, p):
        x, u = np.array(row[0][:m.nx]), np.array(row[0][m.nx:])
        finite = np.isfinite(x).all() and np.isfinite(u).all()
        try:
            r = F(x, u, np.array(p))
        except InputError as exc:
            assert not (finite and in_range(m, p) and controls_in_range(m, u)), exc     # refused only for a reason
            return
        assert finite and in_range(m, p) and controls_in_range(m, u)
        assert r.failure in set(Failure)
        if r.ok:
            assert all(map(math.isfinite, r.next_state.values())) and outputs_finite(r.outputs)
        else:
            assert all(map(math.isnan, (*r.next_state.values(), *r.outputs.values())))
        by_name = F(m.named("state", x), m.named("control", u), m.named("parameter", p))
        assert by_name.failure == r.failure and by_name.next_vector.tobytes() == r.next_vector.tobytes()

    check()


@pytest.mark.parametrize("name", MODELS)
def test_a_batch_row_is_the_single_step_bit_for_bit(name):
    F = step_map(name)
    m = F.model

    @PROPERTY
    @given(data=st.integers(1, 40).flatmap(lambda n: rows(m, n)))
    def check(data):
        A = np.array(data, dtype=float)
        X, U = A[:, :m.nx], A[:, m.nx:]
        lower, upper = (np.array([getattr(q, k) for q in m.controls]) for k in ("lower", "upper"))
        with np.errstate(invalid="ignore"):
            outside = np.argwhere(np.isfinite(U) & ((U < lower) | (U > upper)))
        if len(outside):                               # a finite control outside its bounds: refused, named
            with pytest.raises(InputError, match=rf"{m.controls[outside[0][1]].name} = .* \(row {outside[0][0]}\)"):
                F.batch(X, U)
            return
        b = F.batch(X, U)
        assert set(np.unique(b.failure)) <= {int(f) for f in Failure}
        for i in range(len(A)):
            if not np.isfinite(A[i]).all():
                assert b.failure[i] == Failure.NON_FINITE_INPUT and np.isnan(b.next_state[i]).all()
                continue
            r = F(X[i], U[i])
            assert b.failure[i] == r.failure
            assert b.next_state[i].tobytes() == r.next_vector.tobytes()
            assert b.outputs[i].tobytes() == np.array(list(r.outputs.values())).tobytes()
            assert outputs_finite(dict(zip(m.output_names, b.outputs[i]))) if r.ok else np.isnan(b.outputs[i]).all()

    check()


@pytest.mark.parametrize("name", MODELS)
def test_batch_parameters_are_validated_row_by_row(name):
    F = step_map(name)
    m = F.model
    x = m.state_guess
    u = m.control_vector()

    @PROPERTY
    @given(row=st.integers(0, 4), col=st.integers(0, m.np - 1), value=any_float)
    def check(row, col, value):
        P = np.repeat(m.parameter_vector()[None], 5, axis=0)
        P[row, col] = value
        q = m.parameters[col]
        try:
            b = F.batch(np.tile(x, (5, 1)), np.tile(u, (5, 1)), P)
        except InputError as exc:
            assert math.isfinite(value) and not (q.lower <= value <= q.upper)
            assert q.name in str(exc) and f"row {row}" in str(exc)
            return
        assert not math.isfinite(value) or q.lower <= value <= q.upper
        if not math.isfinite(value):
            assert b.failure[row] == Failure.NON_FINITE_INPUT

    check()


@pytest.mark.parametrize("route", ["vector", "mapping", "batch"])
def test_complex_input_is_refused_on_every_route(route):
    F = step_map("hopper")
    m = F.model

    @PROPERTY
    @given(i=st.integers(0, m.nx - 1), imag=st.floats(-5, 5).filter(lambda v: v != 0))
    def check(i, imag):
        x = m.state_guess.astype(complex)
        x[i] += 1j * imag
        with pytest.raises(InputError, match="complex|real"):
            if route == "vector":
                F(x, m.control_vector())
            elif route == "mapping":
                F(dict(zip(m.state_names, x)), m.control_vector())
            else:
                F.batch(x[None], m.control_vector()[None])

    check()
