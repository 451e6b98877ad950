"""The derivation cache (symbolic/derivations.py): a simplified matrix comes back as the very
expressions computed (arguments in their order, the same srepr: the same formulation hash),
reading builds only SymPy nodes from literal data, and a damaged or foreign entry is computed again."""

import json

import pytest
import sympy as sp

from stepmap.symbolic import derivations, mechanics
from stepmap.symbolic.derivations import Unstorable, from_tree, tidied, to_tree

x, y = sp.symbols("x y", real=True)
r = sp.Symbol("r", positive=True)


@pytest.mark.parametrize("e", [sp.Mul(-2, x + 1, evaluate=False),           # factor_terms keeps such a Mul
                               sp.Float("0.1") * x ** sp.Rational(3, 2) - sp.sin(x - y) * sp.cos(2 * r),
                               sp.Integer(10 ** 30) * x / 7 + sp.pi * sp.atan2(y, x) + sp.Abs(x) * sp.sign(y),
                               sp.Float("1e-300", 30) + sp.exp(-x) * sp.log(r) + sp.tan(y) + sp.Symbol("z")])
def test_an_expression_comes_back_as_it_was(e):
    back = from_tree(json.loads(json.dumps(to_tree(e))))
    assert back == e and sp.srepr(back) == sp.srepr(e)
    assert list(sp.preorder_traversal(back)) == list(sp.preorder_traversal(e))       # arguments in their order


@pytest.mark.parametrize("e", [sp.Dummy("d") + 1, sp.Function("f")(x), sp.gamma(x)])
def test_what_has_no_stored_form_is_not_stored(e):
    with pytest.raises(Unstorable):
        to_tree(e)


@pytest.mark.parametrize("tree", [["os.system", ["ls"]], ["Function", [["Symbol", "x", {}]]],
                                  ["Symbol", "x", {"real": "yes"}], ["Integer", "1+1"], ["Add", "x"], "x", []])
def test_reading_builds_only_sympy_nodes(tree):
    with pytest.raises(Unstorable):
        from_tree(tree)


def test_a_simplification_is_computed_once_and_a_damaged_entry_again(tmp_path, monkeypatch):
    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path / "cache"))
    A = sp.Matrix([[sp.sin(x) ** 2 + sp.cos(x) ** 2, 2 * sp.sin(x) * sp.cos(x)], [x * (y + 1), r]])
    calls = []

    def simplify(M):
        calls.append(1)
        return M.applyfunc(lambda e: sp.trigsimp(sp.factor_terms(e)))

    first = tidied(A, simplify)
    assert first == sp.Matrix([[1, sp.sin(2 * x)], [x * (y + 1), r]]) and len(calls) == 1
    again = tidied(A, simplify)
    assert len(calls) == 1 and [sp.srepr(e) for e in again] == [sp.srepr(e) for e in first]
    (stored,) = (tmp_path / "cache" / "derivations").glob("tidy_*.json")
    stored.write_text(stored.read_text().replace('"Integer", "1"', '"Integer", "2"'))     # not what was computed
    assert tidied(A, simplify) == first and len(calls) == 2                             # its hash no longer matches
    stored.write_text(json.dumps({"rows": 2, "cols": 2, "entries": [["Eval", "1"]] * 4}))
    from stepmap.files import record_hash

    record_hash(stored)                                                               # hash whole, content foreign
    assert tidied(A, simplify) == first and len(calls) == 3


def test_a_derivation_is_simplified_once(tmp_path, monkeypatch):
    """The mechanics' Euler-Lagrange system of a pendulum on a cart: the second derivation reads
    the simplified system from the cache (no trigsimp) and gives the same accelerations."""
    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path / "cache"))
    q, qd = sp.symbols("s phi", real=True), sp.symbols("s_dot phi_dot", real=True)
    m, leg, g = sp.symbols("m l g", positive=True)
    bob = mechanics.PointMass(m, sp.Matrix([q[0] + leg * sp.sin(q[1]), -leg * sp.cos(q[1])]))
    cart = mechanics.PointMass(2 * m, sp.Matrix([q[0], 0]))
    L = mechanics.lagrangian([cart, bob], sp.Matrix([0, -g]), q, qd)
    first = mechanics.lagrange_accelerations(L, q, qd, [0, 0])
    simplified = []
    trigsimp = sp.trigsimp
    monkeypatch.setattr(sp, "trigsimp", lambda e: simplified.append(e) or trigsimp(e))
    again = mechanics.lagrange_accelerations(L, q, qd, [0, 0])
    assert simplified == [] and [sp.srepr(e) for e in again] == [sp.srepr(e) for e in first]
    assert sp.simplify(again[1] - (-(3 * g * sp.sin(q[1]) + leg * qd[1] ** 2 * sp.sin(q[1]) * sp.cos(q[1]))
                                   / (leg * (3 - sp.cos(q[1]) ** 2)))) == 0       # the cart-pendulum's phi''
    assert derivations.NODES["Add"] is sp.Add
