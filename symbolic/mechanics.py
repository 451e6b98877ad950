"""Mechanics helpers for planar point-mass models (SymPy only).

* :func:`lagrange_accelerations`: Euler-Lagrange equations d/dt dL/dqdot - dL/dq = Q, solved for qddot.
* :func:`angular_momentum`: z-component of sum m (r - A) x v about a point A.
* :func:`impact_velocities`: post-impact velocities from conservation of angular momentum about
  given points (Goswami et al. 1998: the whole system about the new contact point and the trailing
  leg about the hip), optionally with impulses applied at the same instant (Kuo 2002 push-off).
* :func:`adjugate_solve`: a linear solve that expands nothing (for long entries).
* :func:`relabel`: swap stance and swing legs.
* :func:`symbolic_limit`: a limit such as m/M -> 0, taken on the derived expressions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import sympy as sp

from .derivations import tidied


@dataclass(frozen=True)
class PointMass:
    """A point mass ``mass`` at ``position`` (a 2-vector of expressions in q)."""

    mass: sp.Expr
    position: sp.Matrix


def cross2(a: sp.Matrix, b: sp.Matrix) -> sp.Expr:
    """z-component of the planar cross product a x b."""
    return a[0] * b[1] - a[1] * b[0]


def velocity(position: sp.Matrix, q: Sequence[sp.Symbol], qdot: Sequence[sp.Symbol]) -> sp.Matrix:
    """dr/dt = (dr/dq) qdot."""
    return position.jacobian(sp.Matrix(q)) * sp.Matrix(qdot)


def lagrangian(masses: Sequence[PointMass], gravity: sp.Matrix, q, qdot) -> sp.Expr:
    """L = T - V with T = sum m |v|^2 / 2 and V = -sum m gravity . r."""
    T = sum(pm.mass * (velocity(pm.position, q, qdot).T * velocity(pm.position, q, qdot))[0] / 2
            for pm in masses)
    V = -sum(pm.mass * (gravity.T * pm.position)[0] for pm in masses)
    return T - V


def lagrange_accelerations(L: sp.Expr, q: Sequence[sp.Symbol], qdot: Sequence[sp.Symbol],
                           forces: Sequence[sp.Expr]) -> list[sp.Expr]:
    """Solve d/dt(dL/dqdot_i) - dL/dq_i = Q_i for the accelerations qddot.

    The time derivative is taken with qdot as independent symbols: d/dt f(q, qdot) =
    df/dq . qdot + df/dqdot . qddot.  The system is linear in qddot: M(q) qddot = b.
    """
    qdd = sp.symbols(f"qdd0:{len(q)}")
    eqs = []
    for i in range(len(q)):
        p = sp.diff(L, qdot[i])
        dpdt = sum(sp.diff(p, q[j]) * qdot[j] + sp.diff(p, qdot[j]) * qdd[j] for j in range(len(q)))
        eqs.append(sp.expand(dpdt - sp.diff(L, q[i]) - forces[i]))
    Mm, b = sp.linear_eq_to_matrix(eqs, qdd)
    return solve_linear(_tidy(Mm), _tidy(b))


def _tidy(A: sp.Matrix) -> sp.Matrix:
    """Light simplification of each entry (keeps generated code small); seconds per system, so
    kept in the compile cache for the next freeze (:func:`~stepmap.symbolic.derivations.tidied`)."""
    return tidied(A, lambda M: M.applyfunc(lambda e: sp.trigsimp(sp.factor_terms(e))))


def solve_linear(A: sp.Matrix, b: sp.Matrix) -> list[sp.Expr]:
    """x = A^-1 b by Cramer's rule (small systems; no simplification, so it stays fast)."""
    det = A.det(method="berkowitz")
    out = []
    for i in range(A.shape[0]):
        Ai = A.copy()
        Ai[:, i] = b
        out.append(Ai.det(method="berkowitz") / det)
    return out


def _laplace_det(A: sp.Matrix) -> sp.Expr:
    """Determinant by cofactor expansion along the first row, nothing expanded or simplified."""
    if A.shape[0] == 1:
        return A[0, 0]
    return sp.Add(*[(-1) ** j * A[0, j] * _laplace_det(A.minor_submatrix(0, j)) for j in range(A.shape[1])
                    if A[0, j] != 0])


def adjugate_solve(A: sp.Matrix, b: sp.Matrix) -> list[sp.Expr]:
    """x = adj(A) b / det(A) with the cofactors by Laplace expansion and nothing expanded: for
    systems whose entries are long (a three-link walker), where :func:`solve_linear`'s
    Berkowitz determinants take minutes; the cofactors are shared between the unknowns."""
    n = A.shape[0]
    C = sp.Matrix(n, n, lambda i, j: (-1) ** (i + j) * _laplace_det(A.minor_submatrix(i, j)) if n > 1 else 1)
    det = sp.Add(*[A[0, j] * C[0, j] for j in range(n)])
    return [sp.Add(*[C[j, i] * b[j] for j in range(n)]) / det for i in range(n)]


def angular_momentum(masses: Sequence[PointMass], velocities: Sequence[sp.Matrix], about: sp.Matrix) -> sp.Expr:
    """z-component of sum m (r - about) x v."""
    return sum(pm.mass * cross2(pm.position - about, v) for pm, v in zip(masses, velocities))


@dataclass(frozen=True)
class Conservation:
    """Angular momentum about ``about`` of the masses with indices ``members`` is conserved
    through the impact, up to the moments of ``impulses`` (point, impulse vector) about it."""

    about_before: sp.Matrix
    about_after: sp.Matrix
    members: tuple[int, ...]
    impulses: tuple[tuple[sp.Matrix, sp.Matrix], ...] = ()


def impact_velocities(before: Sequence[PointMass], vel_before: Sequence[sp.Matrix],
                      after: Sequence[PointMass], q_after, qdot_after: Sequence[sp.Symbol],
                      conservations: Sequence[Conservation], simplify: bool = True) -> list[sp.Expr]:
    """Post-impact generalized velocities from angular-momentum balances.

    ``before``/``after`` list the same physical masses (same order) described in the pre- and
    post-impact coordinates; post-impact velocities are (dr/dq+) qdot+.  One conservation law per
    unknown velocity.  ``simplify=False`` skips the trigonometric simplification of the linear
    system (minutes for a three-link walker's impact; the generated code is then a little longer).
    """
    vel_after = [velocity(pm.position, q_after, qdot_after) for pm in after]
    eqs = []
    for c in conservations:
        lb = angular_momentum([before[i] for i in c.members], [vel_before[i] for i in c.members], c.about_before)
        lb += sum(cross2(point - c.about_before, imp) for point, imp in c.impulses)
        la = angular_momentum([after[i] for i in c.members], [vel_after[i] for i in c.members], c.about_after)
        eqs.append(la - lb)
    if not simplify:   # the balances are linear in qdot_after: read A and rhs off without expanding
        E = sp.Matrix(eqs)
        return adjugate_solve(E.jacobian(list(qdot_after)), -E.xreplace({v: 0 for v in qdot_after}))
    A, rhs = sp.linear_eq_to_matrix([sp.expand(e) for e in eqs], list(qdot_after))
    return solve_linear(_tidy(A), _tidy(rhs))


def relabel(theta: sp.Expr, phi: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
    """Swap legs: the swing leg (absolute angle theta - phi) becomes the stance leg, and the
    old stance leg, seen from the new one, is at relative angle -phi (eqs 2.6-2.7, 3.3-3.4)."""
    return theta - phi, -phi


def symbolic_limit(expr: sp.Expr, symbol: sp.Symbol) -> sp.Expr:
    """lim_{symbol -> 0} of an expression rational in ``symbol`` (e.g. the mass ratio m/M).

    The expression is brought to one fraction num/den; both are polynomials in ``symbol``
    (other functions, such as sin and cos, are coefficients).  The limit is the ratio of the
    lowest-order coefficients, which must be of the same order (a finite, non-zero limit
    otherwise raises).
    """
    num, den = sp.fraction(sp.together(sp.expand(expr)))
    pn, pd = sp.Poly(sp.expand(num), symbol), sp.Poly(sp.expand(den), symbol)
    kn = min(m[0] for m in pn.monoms())
    kd = min(m[0] for m in pd.monoms())
    if kn < kd:
        raise ValueError(f"limit {symbol} -> 0 diverges")
    if kn > kd:
        return sp.Integer(0)
    cn = pn.coeff_monomial(symbol**kn)
    cd = pd.coeff_monomial(symbol**kd)
    return sp.trigsimp(sp.factor_terms(sp.cancel(cn / cd)))
