"""Peer check (thesis ch. 4 and 6; data/peer): the same OCLF problems as the published SNOPT solutions
(data/peer, pab47/HopperRRT; S = diag(1, 1/0.3^2), alpha = 0.9).  stepmap must be feasible
wherever SNOPT was and its MCOT no higher than SNOPT's + 1e-3 on at least 95% of those rows;
every row it reports solved is re-checked here on the exact step map."""

import numpy as np
import pytest

from stepmap.optim.core.lyapunov import QuadraticLyapunov
from stepmap.tools.experiments.peer_solutions import PEER_S, compare_with_peer, load_peer, quick_rows
from stepmap.optim.core.step_map import step_map


def _check(cmp):
    s = cmp.summary()
    assert s["feasible_where_peer_feasible"] == 1.0, {k: v["feasible_where_peer_feasible"]
                                                      for k, v in s["per_fixed_point"].items()}
    assert s["share_mcot_within_1e-3"] >= 0.95
    # the OCLF condition on the exact map, for every row reported solved
    ok = cmp.ok
    b = step_map("hopper").batch(cmp.peer.state[ok], cmp.controls[ok])
    assert b.ok.all()
    V = np.array([QuadraticLyapunov(np.asarray(f), np.diag(PEER_S))(x) for f, x in zip(cmp.peer.fixed[ok], cmp.peer.state[ok])])
    Vn = np.array([QuadraticLyapunov(np.asarray(f), np.diag(PEER_S))(x) for f, x in zip(cmp.peer.fixed[ok], b.next_state)])
    assert np.all(Vn <= 0.1 * V + 1e-9)
    # the bounds are at least as wide as the peer's (angles 0.05-0.43 rad, forces < 2800 N)
    th, pb, pt = (cmp.bounds["controls"][n] for n in ("theta", "Pb", "Pt"))
    assert th[0] <= 0.05 and th[1] >= 0.433 and pb[1] >= 2800 and pt[1] >= 2800 and pb[0] <= 0 and pt[0] <= 0
    return s


def test_peer_subset():
    table = load_peer()
    s = _check(compare_with_peer(table, quick_rows(table, stride=5)))
    assert s["rows_compared"] == 7 * 5 * 5


def test_peer_subset_with_the_control_switch():
    """The same criteria with the energy-switched structure of thesis Fig. 19 (which every solved
    peer row follows): Pb only above the cycle's total energy, Pt only below."""
    table = load_peer()
    cmp = compare_with_peer(table, quick_rows(table, stride=5), control_switch=True)
    _check(cmp)
    def TE(X):
        return 0.5 * 80.0 * X[:, 0] ** 2 + 800.0 * X[:, 1]
    d = TE(cmp.peer.state) - TE(cmp.peer.fixed)
    U = cmp.controls
    assert np.all(U[d <= 0, 1] == 0.0) and np.all(U[d >= 0, 2] == 0.0)
    # SNOPT's rows (all structured): the same pattern, as the finding says
    peer = table.controls[table.ok]
    dp = (TE(table.state) - TE(table.fixed))[table.ok]
    assert np.all(peer[dp < 0, 1] == 0.0) and np.all(peer[dp > 0, 2] == 0.0)


@pytest.mark.slow
def test_peer_all_rows_with_the_control_switch():
    s = _check(compare_with_peer(control_switch=True))
    assert s["rows_compared"] == 735


@pytest.mark.slow
def test_peer_all_rows():
    s = _check(compare_with_peer())
    assert s["rows_compared"] == 735 and s["peer_solved"] == 668


def test_reproduce_peer_oclf_quick(tmp_path):
    """`stepmap reproduce peer-oclf --quick`: report, figures and its JSON keys."""
    import json

    from stepmap.tools.cli import main

    assert main(["reproduce", "peer-oclf", "--quick", "--out", str(tmp_path)]) == 0
    out = tmp_path / "peer-oclf"
    data = json.loads((out / "data.json").read_text())["data"]
    assert {"rows_compared", "feasible_where_peer_feasible", "share_mcot_within_1e-3", "median_solve_ms"} <= set(data)
    assert data["feasible_where_peer_feasible"] == 1.0 and data["share_mcot_within_1e-3"] >= 0.95
    assert len(data["per_fixed_point"]) == 7
    assert (out / "control_maps.png").stat().st_size > 10_000 and (out / "rows.csv").exists()
    report = (out / "report.md").read_text()
    assert "SNOPT" in report
    # the report comes from the saved data alone
    (out / "report.md").unlink()
    assert main(["reproduce", "peer-oclf", "--render-only", "--out", str(tmp_path)]) == 0
    assert (out / "report.md").read_text() == report
