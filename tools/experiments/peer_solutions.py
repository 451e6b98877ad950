"""The peer check: the published SNOPT solutions of the hopper's OCLF problem (data/peer,
pab47/HopperRRT, ICRA 2019; thesis ch. 4 and 6) solved again by stepmap from the same start
states.  The CSV names the hopper's states and controls (xdot, y; theta, Pb, Pt), so this module
is about that model (it lives with the reports that use it: ch. 4's peer comparison,
:mod:`~stepmap.tools.experiments.peer_oclf`, and its policies,
:mod:`~stepmap.tools.experiments.hopper_policy`), not under the generic ``optim/``.

Same problem as every peer row: the hopper with g = 10, eps = 0.01, the ydot = 0 switch; fixed
point x*, S = diag(1, 1/0.3^2), alpha = 0.9, minimise MCOT.  stepmap's bounds must be at least as
wide as the peer's (unpublished; its angles lie in 0.05-0.43 rad, its forces below 2800 N).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from ...optim.control.oclf import OCLF, OCLFBounds, OCLFSolution
from ...status import Status

PEER_FILE = "data/peer/hopperrrt-oclf-samples.csv"
PEER_S = (1.0, 1.0 / 0.3 ** 2)
PEER_ALPHA = 0.9
#: the peer criterion (data/peer README): MCOT no higher than SNOPT's plus this
MCOT_MARGIN = 1e-3


@dataclass(frozen=True)
class PeerTable:
    """The peer rows as arrays (one row per published solve)."""

    fixed: np.ndarray       # (n, 2) fixed point (xdot*, y*)
    level: np.ndarray       # (n,) level set 0-4 (V = 0, 0.25, 0.5, 0.75, 1)
    index: np.ndarray       # (n,) point on the level 0-20
    state: np.ndarray       # (n, 2) start state (xdot, y)
    V: np.ndarray
    exitflag: np.ndarray    # SNOPT: 1 = solved
    controls: np.ndarray    # (n, 3) theta, Pb, Pt
    next_state: np.ndarray
    V_next: np.ndarray
    mcot: np.ndarray

    def __len__(self) -> int:
        return len(self.V)

    @property
    def ok(self) -> np.ndarray:
        """Per sample: SNOPT reported it solved (exit flag 1)."""
        return self.exitflag == 1

    def take(self, rows) -> "PeerTable":
        rows = np.asarray(rows)
        return PeerTable(**{k: getattr(self, k)[rows] for k in self.__dataclass_fields__})

    def fixed_points(self) -> list[tuple[float, float]]:
        return sorted({(float(a), float(b)) for a, b in self.fixed})


def load_peer() -> PeerTable:
    """data/peer/hopperrrt-oclf-samples.csv (shipped with the package; README beside it)."""
    with resources.files("stepmap").joinpath(PEER_FILE).open() as fh:
        rows = list(csv.DictReader(fh))
    def col(*names):
        return np.array([[float(r[n]) for n in names] for r in rows])
    return PeerTable(fixed=col("fixed_xdot", "fixed_y"), level=col("level")[:, 0].astype(int),
                     index=col("index")[:, 0].astype(int), state=col("xdot", "y"), V=col("V")[:, 0],
                     exitflag=col("exitflag")[:, 0].astype(int), controls=col("theta", "Pb", "Pt"),
                     next_state=col("next_xdot", "next_y"), V_next=col("V_next")[:, 0], mcot=col("mcot")[:, 0])


def quick_rows(table: PeerTable, stride: int = 5) -> np.ndarray:
    """A subset for quick runs: every ``stride``-th point of every level of every fixed point."""
    return np.flatnonzero(table.index % stride == 0)


@dataclass(frozen=True)
class PeerComparison:
    """stepmap's solves beside the peer's, row by row."""

    peer: PeerTable
    solutions: tuple[OCLFSolution, ...] = field(repr=False)
    bounds: dict
    formulation: str
    control_switch: bool = False

    @property
    def ok(self) -> np.ndarray:
        return np.array([s.status is Status.SOLVED for s in self.solutions])

    @property
    def mcot(self) -> np.ndarray:
        return np.array([s.cost for s in self.solutions])

    @property
    def controls(self) -> np.ndarray:
        return np.array([s.control_vector for s in self.solutions])

    @property
    def seconds(self) -> np.ndarray:
        return np.array([s.seconds for s in self.solutions])

    def _stats(self, sel: np.ndarray) -> dict:
        peer_ok = self.peer.ok & sel
        both = peer_ok & self.ok
        diff = self.mcot[both] - self.peer.mcot[both]
        within = (self.ok & (self.mcot <= self.peer.mcot + MCOT_MARGIN))[peer_ok]
        ms = 1e3 * self.seconds[sel]
        return {
            "rows": int(sel.sum()), "peer_solved": int(peer_ok.sum()), "stepmap_solved": int((self.ok & sel).sum()),
            "stepmap_solved_where_peer_solved": int(both.sum()),
            "stepmap_solved_where_peer_failed": int((self.ok & sel & ~self.peer.ok).sum()),
            "feasible_where_peer_feasible": float(both.sum() / peer_ok.sum()) if peer_ok.any() else float("nan"),
            "share_mcot_within_1e-3": float(within.mean()) if within.size else float("nan"),
            "mcot_difference_min": float(diff.min()) if diff.size else float("nan"),
            "mcot_difference_median": float(np.median(diff)) if diff.size else float("nan"),
            "mcot_difference_max": float(diff.max()) if diff.size else float("nan"),
            "median_solve_ms": float(np.median(ms)), "p90_solve_ms": float(np.percentile(ms, 90)),
            "max_solve_ms": float(ms.max()),
        }

    def summary(self) -> dict:
        """Totals (``rows_compared``, ``feasible_where_peer_feasible``, ``share_mcot_within_1e-3``,
        ``median_solve_ms``, ...) and the same per fixed point."""
        total = self._stats(np.ones(len(self.peer), dtype=bool))
        per = {f"{a:g},{b:g}": self._stats(np.all(self.peer.fixed == (a, b), axis=1))
               for a, b in self.peer.fixed_points()}
        return {"rows_compared": total["rows"], **total, "per_fixed_point": per, "bounds": self.bounds,
                "formulation": self.formulation, "control_switch": self.control_switch}


def compare_with_peer(table: PeerTable | None = None, rows=None, bounds: OCLFBounds | None = None,
                      formulation: str = "single", control_switch: bool = False) -> PeerComparison:
    """Solve the peer's problem at each chosen row: per fixed point, in the file's order (level
    by level), each solve warm-started from the nearest state already solved.  ``control_switch``:
    with the hopper's declared switch, the energy-switched forces (:class:`~stepmap.optim.control.switch.ControlSwitch`)."""
    table = load_peer() if table is None else table
    sub = table if rows is None else table.take(rows)
    solutions: list[OCLFSolution | None] = [None] * len(sub)
    used = None
    for fp in sub.fixed_points():
        sel = np.flatnonzero(np.all(sub.fixed == fp, axis=1))
        oc = OCLF(fp, S=PEER_S, alpha=PEER_ALPHA, controls=bounds.controls if bounds else None,
                  path_max=bounds.path_max if bounds else None, transcription=formulation, model="hopper",
                  control_switch=control_switch)
        used = oc.bounds
        for i, sol in zip(sel, oc.solve_many(sub.state[sel])):
            solutions[i] = sol
    desc = {"controls": {k: list(v) for k, v in used.controls.items()}, "path_max": dict(used.path_max)} if used else {}
    return PeerComparison(sub, tuple(solutions), desc, formulation, control_switch)


def local_improvement(table: PeerTable, rows, dtheta: float = 0.01, dP: float = 50.0) -> np.ndarray:
    """For each row SNOPT solved: its MCOT minus the best MCOT stepmap finds within a box of
    +-dtheta, +-dP around SNOPT's controls (same OCLF condition; NaN if that solve fails).  A
    positive value means SNOPT's point was not a local minimum."""
    out = []
    for i in np.asarray(rows):
        if table.exitflag[i] != 1:
            out.append(np.nan)
            continue
        th, pb, pt = table.controls[i]
        box = {"theta": (th - dtheta, th + dtheta), "Pb": (max(0.0, pb - dP), pb + dP), "Pt": (max(0.0, pt - dP), pt + dP)}
        oc = OCLF(tuple(table.fixed[i]), S=PEER_S, alpha=PEER_ALPHA, model="hopper", controls=box)
        sol = oc.solve(table.state[i], warm=table.controls[i])
        out.append(table.mcot[i] - sol.cost if sol.ok else np.nan)
    return np.array(out)


__all__ = ["PeerTable", "PeerComparison", "load_peer", "quick_rows", "compare_with_peer", "local_improvement",
           "PEER_S", "PEER_ALPHA", "MCOT_MARGIN"]
