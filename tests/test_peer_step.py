"""Every solved peer row (pab47/HopperRRT, ICRA 2019; data/peer/README.md), stepped once with its
controls, reproduces its next apex state, step length and MCOT.

The peer integrated with MATLAB's ode113 at tolerance 1e-13 (8 significant digits at least);
measured agreement: next state ~1e-11, step length ~1e-11, MCOT ~7e-8 relative (the smoothed
|a| of the work integrals, see test_stepmap)."""

import csv
from importlib import resources

import numpy as np
import pytest

from stepmap.optim.core.step_map import step_map


def peer_rows():
    path = resources.files("stepmap").joinpath("data/peer/hopperrrt-oclf-samples.csv")
    with path.open() as fh:
        return [r for r in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def solved():
    rows = [r for r in peer_rows() if r["exitflag"] == "1"]
    def col(*names):
        return np.array([[float(r[n]) for n in names] for r in rows])
    return {"X": col("xdot", "y"), "U": col("theta", "Pb", "Pt"), "next": col("next_xdot", "next_y"),
            "D": col("step_length")[:, 0], "mcot": col("mcot")[:, 0],
            "E_k": col("E_spring_c", "E_spring_t").sum(axis=1), "n": len(rows)}


def test_peer_data_shipped_with_its_readme():
    assert len(peer_rows()) == 735
    assert resources.files("stepmap").joinpath("data/peer/README.md").read_text().startswith("# Peer data")


def test_every_solved_peer_row_reproduces(solved):
    assert solved["n"] == 668
    b = step_map("hopper").batch(solved["X"], solved["U"])     # g = 10, eps = 0.01, switch at ydot = 0
    assert b.ok.all(), b.failure_counts()
    np.testing.assert_allclose(b.next_state, solved["next"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.output("step_length"), solved["D"], rtol=1e-9)
    np.testing.assert_allclose(b.output("mcot"), solved["mcot"], rtol=1e-6)
    np.testing.assert_allclose(b.output("E_k"), solved["E_k"], rtol=1e-6)


def test_the_ldot_switch_rule_does_not_reproduce_the_peer(solved):
    """The issue's finding: only the ydot = 0 switch reproduces the published solutions."""
    b = step_map("hopper", switch="ldot").batch(solved["X"], solved["U"])
    err = np.nanmax(np.abs(b.next_state - solved["next"]))
    assert err > 1e-4
