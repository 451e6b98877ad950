"""Stepping stones and the terrain cost as a cubic spline (thesis 7.3.3, Fig. 37)."""

import casadi as ca
import numpy as np
import pytest

from stepmap.optim.planning.terrain import Stone, Terrain, TerrainCost, random_terrain, stones, thesis_terrain


def test_cost_is_zero_on_stones_and_positive_in_gaps():
    T = thesis_terrain(0)
    for margin in (0.0, 0.05):
        C = TerrainCost(T, height=1.0, margin=margin)
        for s in T.stones:
            x = np.linspace(s.start + margin, s.end - margin, 50)
            assert np.all(C(x) == 0.0)
        for a, b in T.gaps:
            x = np.linspace(a, b, 52)[1:-1]
            assert np.all(C(x) > 0.0)
            assert C((a + b) / 2) == pytest.approx(1.0)           # the bump's height at the gap centre


def test_spline_is_c1_and_casadi_matches_numpy():
    C = TerrainCost(thesis_terrain(1), height=2.0, margin=0.05)
    x = ca.SX.sym("x")
    f = ca.Function("c", [x], [C.casadi(x), ca.gradient(C.casadi(x), x)])
    xs = np.linspace(-0.5, 12.5, 2001)
    vals = np.array([[float(v) for v in f(xi)] for xi in xs])
    np.testing.assert_allclose(vals[:, 0], C(xs), rtol=1e-12, atol=1e-14)
    for k in C.knots:                                             # slope continuous across every knot
        h = 1e-7
        left = (C(k) - C(k - h)) / h
        right = (C(k + h) - C(k)) / h
        assert abs(left - right) < 1e-4 * max(1.0, C.height / min(r for _, r in C.bumps))


def test_random_terrain_is_reproducible_from_the_seed():
    a, b, c = random_terrain(5), random_terrain(5), random_terrain(6)
    assert a == b and a != c
    assert a.stones[0].start <= 0 <= a.stones[0].end              # the hopper starts above the start platform
    assert a.stones[-1].start < a.goal < a.stones[-1].end


def test_bad_input():
    with pytest.raises(ValueError, match="start < end"):
        Stone(1.0, 1.0)
    with pytest.raises(ValueError, match="overlap"):
        stones([[0, 1], [0.5, 2]], 1.5)
    with pytest.raises(ValueError, match="empty"):
        Terrain((), 1.0)
    with pytest.raises(ValueError, match="height"):
        TerrainCost(thesis_terrain(0), height=0.0)
    with pytest.raises(ValueError, match="no room"):
        TerrainCost(stones([[0, 0.05], [0.5, 2]], 1.0), margin=0.05)
    with pytest.raises(ValueError, match="width"):
        random_terrain(0, width=(0.5, 0.1))


def test_the_terrain_cost_with_its_edges_as_parameters_is_the_same_spline():
    """An NLP takes the bumps' edges as parameters (one compiled NLP per number of gap slots):
    the symbolic-edge spline equals the constant one and the NumPy one everywhere, the padded
    slots lie far behind the start."""
    import casadi as ca

    from stepmap.optim.planning.terrain import TerrainCost, thesis_terrain

    cost = TerrainCost(thesis_terrain(0))
    edges = cost.parameters()
    assert len(edges) == 2 * cost.gap_slots and cost.gap_slots % cost.GAP_BLOCK == 0
    assert cost.gap_slots >= len(cost.edges) > cost.gap_slots - cost.GAP_BLOCK
    assert np.all(edges[2 * len(cost.edges):] < -1e5)
    x, e = ca.SX.sym("x"), ca.SX.sym("e", len(edges))
    symbolic = ca.Function("c", [x, e], [cost.casadi(x, e)])
    constant = ca.Function("c", [x], [cost.casadi(x)])
    xs = np.linspace(-1.0, cost.terrain.goal + 1.0, 2001)
    got = np.array([float(symbolic(v, edges)) for v in xs])
    np.testing.assert_allclose(got, [float(constant(v)) for v in xs], rtol=0, atol=1e-14)
    np.testing.assert_allclose(got, cost(xs), rtol=0, atol=1e-14)
    assert got.max() > 0.9 * cost.height                                   # the bumps are there
