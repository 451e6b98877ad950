"""A small SQP method whose quadratic subproblems are solved by OSQP.

For the planner's inner NLP (thesis eq 7.3 with the polynomial step map), as an alternative to
IPOPT.  Variables are scaled by their bound ranges.  Each iteration solves the QP

    min_d  1/2 d' B d + grad f' d   s.t.  lbg - g <= J d <= ubg - g,   lbx - x <= d <= ubx - x

with OSQP (warm-started, polished); B is the exact Hessian of the Lagrangian with its eigenvalues
mirrored and floored (positive definite).  When the linearised constraints are inconsistent the
elastic (S-l1) QP, with slacks s, t >= 0 on every constraint row and cost mu sum(s + t), is solved
instead.  The step is globalised by backtracking on the l1 merit function f + mu sum(violation)
(Armijo on the QP's predicted decrease, one second-order correction against the Maratos effect).
Problems are small (tens of variables), so matrices are dense with a fixed full sparsity pattern,
which OSQP keeps between iterations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sps

_INF = 1e20
_SOLVED = (1, 2)          # OSQP_SOLVED, OSQP_SOLVED_INACCURATE
_INFEASIBLE = (3, 4)      # OSQP_PRIMAL_INFEASIBLE(_INACCURATE)


@dataclass(frozen=True)
class SQPOptions:
    max_iter: int = 60
    tol: float = 1e-6              #: stationarity and (scaled) step size for convergence
    constraint_tol: float = 1e-8   #: largest constraint violation for convergence
    eig_floor: float = 1e-4        #: smallest eigenvalue of the scaled B
    mu0: float = 10.0              #: initial l1 penalty
    armijo: float = 1e-4
    min_alpha: float = 1e-6
    qp_eps: float = 1e-8           #: OSQP eps_abs = eps_rel
    qp_max_iter: int = 10000


@dataclass(frozen=True)
class SQPResult:
    """``status``: "converged", "max_iter", "qp_failed", "line_search_failed" or "eval_failed"."""

    x: np.ndarray
    f: float
    g: np.ndarray
    lam_g: np.ndarray
    status: str
    iterations: int
    qp_iterations: int
    seconds: float

    @property
    def success(self) -> bool:
        return self.status == "converged"


class _DenseQP:
    """An OSQP problem with dense P (upper triangle) and A = [J-part; fixed rows], updated in place."""

    def __init__(self, n_var: int, n_hess: int, A_fixed: np.ndarray, j_rows: int, j_cols: int, eps: float,
                 max_iter: int):
        rows, cols = np.triu_indices(n_hess)
        if n_var > n_hess:                               # the slacks' diagonal
            rows = np.concatenate([rows, np.arange(n_hess, n_var)])
            cols = np.concatenate([cols, np.arange(n_hess, n_var)])
        order = np.lexsort((rows, cols))                 # CSC order: by column, then row
        self.P_idx = (rows[order], cols[order])
        self.n_var = n_var
        A = A_fixed.copy()
        A[:j_rows, :j_cols] = 1.0
        self.A = sps.csc_matrix(A)
        self.A.sort_indices()
        slot = {}
        for c in range(A.shape[1]):
            for k in range(self.A.indptr[c], self.A.indptr[c + 1]):
                slot[(self.A.indices[k], c)] = k
        jr, jc = np.meshgrid(np.arange(j_rows), np.arange(j_cols), indexing="ij")
        self.J_idx = (jr.ravel(), jc.ravel())
        self.J_slots = np.array([slot[(r, c)] for r, c in zip(*self.J_idx)], dtype=int)
        self.eps, self.max_iter = eps, max_iter
        self.solver = None
        self.iterations = 0

    def solve(self, B, q, J, lo, hi):
        import osqp

        if self.n_var > B.shape[0]:                     # elastic: unit curvature on the slacks
            k = self.n_var - B.shape[0]
            B = np.block([[B, np.zeros((B.shape[0], k))], [np.zeros((k, B.shape[0])), np.eye(k)]])
        Px = B[self.P_idx]
        Ax = self.A.data.copy()
        Ax[self.J_slots] = J[self.J_idx]
        if self.solver is None:
            self.solver = osqp.OSQP()
            P = sps.csc_matrix((Px, self.P_idx), shape=(self.n_var, self.n_var))
            A = sps.csc_matrix((Ax, self.A.indices, self.A.indptr), shape=self.A.shape)
            self.solver.setup(P, q, A, lo, hi, verbose=False, eps_abs=self.eps, eps_rel=self.eps, polishing=True,
                              max_iter=self.max_iter, warm_starting=True)
        else:
            self.solver.update(q=q, l=lo, u=hi, Px=Px, Ax=Ax)
        res = self.solver.solve(raise_error=False)      # a failed QP is a status here
        self.iterations += int(res.info.iter)
        ok = res.info.status_val in _SOLVED and res.x is not None and np.all(np.isfinite(res.x))
        return (np.asarray(res.x), np.asarray(res.y)) if ok else None, res.info.status_val


class SQP:
    """SQP on the NLP min f(x, p) s.t. lbg <= g(x, p) <= ubg, lbx <= x <= ubx (CasADi SX/MX)."""

    def __init__(self, x, p, f, g, options: SQPOptions | None = None):
        self.options = options or SQPOptions()
        n, m = x.numel(), g.numel()
        self.n, self.m = n, m
        lam = type(x).sym("lam", m)
        self._fg = ca.Function("sqp_fg", [x, p], [f, g])
        self._derivs = ca.Function("sqp_derivs", [x, p, lam],
                                   [ca.gradient(f, x), ca.densify(ca.jacobian(g, x)),
                                    ca.densify(ca.hessian(f + ca.dot(lam, g), x)[0])])

    def _qps(self):
        n, m, o = self.n, self.m, self.options
        plain = np.zeros((m + n, n))
        plain[m:, :] = np.eye(n)
        elastic = np.zeros((m + n + 2 * m, n + 2 * m))
        elastic[:m, n:n + m] = np.eye(m)
        elastic[:m, n + m:] = -np.eye(m)
        elastic[m:m + n, :n] = np.eye(n)
        elastic[m + n:, n:] = np.eye(2 * m)
        return (_DenseQP(n, n, plain, m, n, o.qp_eps, o.qp_max_iter),
                _DenseQP(n + 2 * m, n, elastic, m, n, o.qp_eps, o.qp_max_iter))

    def _convexify(self, H: np.ndarray) -> np.ndarray:
        w, V = np.linalg.eigh((H + H.T) / 2)
        w = np.maximum(np.abs(w), self.options.eig_floor)
        return (V * w) @ V.T

    def _eval(self, x, p):
        f, g = self._fg(x, p)
        return float(f), np.asarray(g, dtype=float).ravel()

    @staticmethod
    def _violation(g, lbg, ubg) -> float:
        return float(np.sum(np.maximum(lbg - g, 0) + np.maximum(g - ubg, 0)))

    def solve(self, x0, p, lbx, ubx, lbg, ubg, lam0=None) -> SQPResult:
        o, n, m = self.options, self.n, self.m
        t0 = time.perf_counter()
        lbx, ubx = np.asarray(lbx, float), np.asarray(ubx, float)
        lbg, ubg = np.maximum(np.asarray(lbg, float), -_INF), np.minimum(np.asarray(ubg, float), _INF)
        span = ubx - lbx
        D = np.where(np.isfinite(span) & (span > 0), span / 2, 1.0)     # x = D * x_scaled
        lo_x = np.where(np.isfinite(lbx), lbx, -_INF)
        hi_x = np.where(np.isfinite(ubx), ubx, _INF)
        x = np.clip(np.asarray(x0, float).ravel(), lbx, ubx)
        p = np.asarray(p, float).ravel()
        lam = np.zeros(m) if lam0 is None else np.asarray(lam0, float).ravel()
        f, g = self._eval(x, p)
        if not (np.isfinite(f) and np.all(np.isfinite(g))):
            return SQPResult(x, f, g, lam, "eval_failed", 0, 0, time.perf_counter() - t0)
        plain, elastic = self._qps()
        mu, status, it = o.mu0, "max_iter", 0

        def subproblem(grad_s, B_s, J_s, lo_g, hi_g, x_now):
            """Scaled step d_s (d = D d_s), multipliers of g, bound multipliers, total slack."""
            lo_b, hi_b = (lo_x - x_now) / D, (hi_x - x_now) / D
            sol, code = plain.solve(B_s, grad_s, J_s, np.concatenate([lo_g, lo_b]), np.concatenate([hi_g, hi_b]))
            if sol is not None:
                v, y = sol
                return v, y[:m], y[m:], 0.0
            if code not in _INFEASIBLE:
                return None
            q = np.concatenate([grad_s, np.full(2 * m, mu)])
            lo = np.concatenate([lo_g, lo_b, np.zeros(2 * m)])
            hi = np.concatenate([hi_g, hi_b, np.full(2 * m, _INF)])
            sol, _ = elastic.solve(B_s, q, J_s, lo, hi)
            if sol is None:
                return None
            v, y = sol
            return v[:n], y[:m], y[m:m + n], float(np.sum(v[n:]))

        for it in range(1, o.max_iter + 1):
            grad, J, H = (np.asarray(v, dtype=float) for v in self._derivs(x, p, lam))
            grad = grad.ravel()
            grad_s, J_s = grad * D, J * D[None, :]
            B_s = self._convexify(D[:, None] * H * D[None, :])
            sub = subproblem(grad_s, B_s, J_s, lbg - g, ubg - g, x)
            if sub is None:
                status = "qp_failed"
                break
            ds, lam_qp, lam_x, slack = sub
            d = D * ds
            viol = self._violation(g, lbg, ubg)
            kkt = np.max(np.abs(grad_s + J_s.T @ lam_qp + lam_x), initial=0.0)
            if (np.max(np.abs(ds), initial=0.0) <= o.tol or kkt <= o.tol * (1 + np.max(np.abs(grad_s), initial=0.0))) \
                    and viol <= o.constraint_tol * max(1, m):
                lam, status = lam_qp, "converged"
                break
            mu = max(mu, 1.5 * float(np.max(np.abs(lam_qp), initial=0.0)))
            pred = -(grad_s @ ds + 0.5 * ds @ B_s @ ds) + mu * (viol - slack)
            phi = f + mu * viol

            def merit_ok(xt, ft, gt, alpha):
                return (np.isfinite(ft) and np.all(np.isfinite(gt))
                        and ft + mu * self._violation(gt, lbg, ubg) <= phi - o.armijo * alpha * max(pred, 0.0))

            xt = np.clip(x + d, lbx, ubx)
            ft, gt = self._eval(xt, p)
            alpha, accepted = 1.0, merit_ok(xt, ft, gt, 1.0)
            if not accepted and np.isfinite(ft) and np.all(np.isfinite(gt)):
                # second-order correction: re-linearise the constraints at the trial point
                soc = subproblem(grad_s, B_s, J_s, lbg - gt + J @ d, ubg - gt + J @ d, x)
                if soc is not None:
                    xs = np.clip(x + D * soc[0], lbx, ubx)
                    fs, gs = self._eval(xs, p)
                    if merit_ok(xs, fs, gs, 1.0):
                        xt, ft, gt, accepted = xs, fs, gs, True
            while not accepted:
                alpha *= 0.5
                if alpha < o.min_alpha:
                    break
                xt = np.clip(x + alpha * d, lbx, ubx)
                ft, gt = self._eval(xt, p)
                accepted = merit_ok(xt, ft, gt, alpha)
            if not accepted:
                status = "line_search_failed"
                break
            x, f, g = xt, ft, gt
            lam = lam + alpha * (lam_qp - lam)
        return SQPResult(x, f, g, lam, status, it, plain.iterations + elastic.iterations, time.perf_counter() - t0)


__all__ = ["SQP", "SQPOptions", "SQPResult"]
