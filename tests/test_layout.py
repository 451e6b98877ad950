"""The layout helper: named blocks of a flat vector, the same on NumPy and CasADi."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from stepmap.optim.infra.layout import Layout

shapes = st.one_of(st.integers(0, 4), st.tuples(st.integers(1, 3), st.integers(1, 3)))
layouts = st.dictionaries(st.from_regex(r"[a-z]{1,4}", fullmatch=True), shapes, min_size=1, max_size=5)


def _values(lay, rng):
    return {n: rng.standard_normal(s) for n, s in lay.blocks}


@settings(max_examples=60, deadline=None)
@given(layouts, st.integers(0, 2**31 - 1))
def test_pack_unpack_round_trip_on_numpy_and_casadi(blocks, seed):
    lay = Layout(**blocks)
    vals = _values(lay, np.random.default_rng(seed))
    flat = lay.pack(**vals)
    assert flat.shape == (lay.size,)
    back = lay.unpack(flat)
    for n, v in vals.items():
        assert np.array_equal(back[n], v), n
        assert np.array_equal(flat[lay.slice(n)], v.ravel(order="F")), n
    # the same blocks read from a CasADi symbol, evaluated at the packed vector
    P = ca.MX.sym("P", lay.size)
    sym = lay.unpack(P)
    f = ca.Function("f", [P], [sym[n] for n in lay.names])
    for n, got in zip(lay.names, f(flat) if len(lay.names) > 1 else [f(flat)]):
        assert np.array_equal(np.asarray(got).reshape(vals[n].shape), vals[n]), n


def test_slices_tile_the_vector_in_declaration_order():
    lay = Layout(x_k=2, x_star=2, S=(2, 2), alpha=1)
    assert lay.size == 9 and lay.slice("S") == slice(4, 8) and lay.slice("alpha") == slice(8, 9)
    S = np.array([[1.0, 2.0], [3.0, 4.0]])
    P = lay.pack(x_k=[0, 1], x_star=[2, 3], S=S, alpha=0.5)
    assert P.tolist() == [0, 1, 2, 3, 1, 3, 2, 4, 0.5]           # column-major, as CasADi reshapes
    assert np.array_equal(np.asarray(ca.DM(lay.unpack(ca.DM(P))["S"])), S)


@pytest.mark.parametrize("call, word", [
    (lambda L: L.pack(a=[1.0, 2.0]), "missing"),
    (lambda L: L.pack(a=[1.0, 2.0], b=np.zeros((2, 2)), c=1.0), "unknown"),
    (lambda L: L.pack(a=[1.0], b=np.zeros((2, 2))), "'a'"),
    (lambda L: L.pack(a=[1.0, 2.0], b=np.zeros((2, 3))), "'b'"),
    (lambda L: L.unpack(np.zeros(5)), "length 5"),
    (lambda L: L.slice("z"), "'z'"),
])
def test_bad_input_names_the_block(call, word):
    with pytest.raises(ValueError, match=word):
        call(Layout(a=2, b=(2, 2)))


def test_bad_shape_is_refused():
    with pytest.raises(ValueError, match="'m'"):
        Layout(m=(1, 2, 3))
