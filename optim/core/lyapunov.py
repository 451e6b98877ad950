"""Quadratic orbital Lyapunov functions at the Poincare section (thesis eqs 2.15, 4.3, 5.3, 6.3).

V(x) = (x - x*)' S (x - x*); the OCLF condition for exponential orbital stability is
V(F(x, u)) <= (1 - alpha) V(x) with 0 < alpha <= 1 (eqs 4.4-4.5; alpha = 1 is one-step dead-beat).
Level sets V = c are sampled at equally spaced angles (4.3.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import InputError


def check_alpha(alpha: float, name: str = "alpha") -> float:
    a = float(alpha)
    if not (0.0 < a <= 1.0) or not np.isfinite(a):
        raise InputError(f"{name} must be in (0, 1], got {alpha}")
    return a


def sphere_directions(d: int, n: int) -> np.ndarray:
    """n quasi-uniform unit vectors in d >= 3 dimensions (deterministic): the points 1..n of the
    unscrambled Halton sequence through the normal quantile function, normalised."""
    from scipy.special import ndtri
    from scipy.stats import qmc

    g = ndtri(qmc.Halton(d, scramble=False).random(n + 1)[1:])
    return g / np.linalg.norm(g, axis=1, keepdims=True)


@dataclass(frozen=True)
class QuadraticLyapunov:
    """The quadratic Lyapunov function V(x) = (x - x_star)' S (x - x_star) (eqs 2.15, 4.3, 6.3).

    Calling it evaluates V on one state or a stack of states (last axis: the section state).

    Parameters
    ----------
    x_star : array_like, shape (d,)
        The fixed point x_0 at the Poincare section, in the model's state order.
    S : array_like, shape (d, d) or (d,)
        The weight S_0: symmetric positive definite, or its diagonal entries.

    Raises
    ------
    ValueError
        ``S`` of the wrong shape, not symmetric or not positive definite; non-finite entries.

    See Also
    --------
    OCLF : its constraint V(x_k+1) <= (1 - alpha) V(x_k).
    level_set_samples : start states on its level sets.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> import numpy as np
    >>> V = so.QuadraticLyapunov(np.array([5.0, 1.3]), np.diag([1.0, 11.1]))
    >>> round(float(V([4.2, 1.48])), 4)
    0.9996
    >>> E = V.level_set(1.0, 4)
    >>> np.round(V(E), 12)
    array([1., 1., 1., 1.])
    """

    x_star: np.ndarray
    S: np.ndarray

    def __post_init__(self):
        x = np.asarray(self.x_star, dtype=float).ravel()
        S = np.asarray(self.S, dtype=float)
        if S.ndim == 1:
            S = np.diag(S)
        if S.shape != (x.size, x.size):
            raise InputError(f"S must be {x.size}x{x.size} (or {x.size} diagonal entries), got shape {S.shape}")
        if not np.all(np.isfinite(S)) or not np.all(np.isfinite(x)):
            raise InputError("x_star and S must be finite")
        if not np.allclose(S, S.T):
            raise InputError("S must be symmetric")
        if np.linalg.eigvalsh(S).min() <= 0:
            raise InputError(f"S must be positive definite; eigenvalues {np.linalg.eigvalsh(S)}")
        object.__setattr__(self, "x_star", x)
        object.__setattr__(self, "S", S)

    @classmethod
    def from_axes(cls, x_star, axes) -> "QuadraticLyapunov":
        """S = diag(1/s_1^2, ...): the level-1 ellipse has semi-axes s_i (eq 6.3)."""
        axes = np.asarray(axes, dtype=float)
        if np.any(axes <= 0):
            raise InputError(f"ellipse semi-axes must be positive, got {axes}")
        return cls(np.asarray(x_star, dtype=float), np.diag(1.0 / axes**2))

    def __call__(self, x) -> np.ndarray | float:
        d = np.asarray(x, dtype=float) - self.x_star
        v = np.einsum("...i,ij,...j->...", d, self.S, d)
        return float(v) if np.ndim(v) == 0 else v

    def decrease_holds(self, x, x_next, alpha: float, tol: float = 1e-9) -> np.ndarray | bool:
        """V(x_next) <= (1 - alpha) V(x) (+ tol), eq 4.5."""
        return self(x_next) <= (1 - check_alpha(alpha)) * self(x) + tol

    def level_set(self, c: float, n: int) -> np.ndarray:
        """n points on V = c at equally spaced angles (the first and last coincide, as in 4.3.3).

        Parameters
        ----------
        c : float
            The level, >= 0.
        n : int
            Number of points, >= 1.

        Returns
        -------
        ndarray, shape (n, d)
            On a 2-D section the ellipse at angles 0, 2 pi / (n - 1), ...; on a 1-D section the
            level set is the two points x* +- sqrt(c / S), and the angles pick the one on the side of
            cos(angle) (so both appear for n >= 3).  A section of 3 or more dimensions has no
            equally spaced angles: there the n directions are quasi-uniform on the sphere (the
            points 1..n of the unscrambled Halton sequence, mapped through the normal quantile
            function and normalised), the same n directions on every level.
        """
        if c < 0:
            raise InputError(f"level c must be >= 0, got {c}")
        if n < 1:
            raise InputError(f"n must be >= 1, got {n}")
        ang = np.linspace(0.0, 2 * np.pi, n)
        L = np.linalg.cholesky(np.linalg.inv(self.S))
        if self.x_star.size == 2:
            directions = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        elif self.x_star.size == 1:
            directions = np.where(np.cos(ang) >= 0, 1.0, -1.0)[:, None]
        else:
            directions = sphere_directions(self.x_star.size, n)
        return self.x_star + np.sqrt(c) * directions @ L.T

    def sample_inside(self, n: int, rng: np.random.Generator, c: float = 1.0) -> np.ndarray:
        """n points uniformly distributed inside V <= c."""
        d = self.x_star.size
        g = rng.standard_normal((n, d))
        g /= np.linalg.norm(g, axis=1, keepdims=True)
        r = rng.random(n) ** (1.0 / d)
        L = np.linalg.cholesky(np.linalg.inv(self.S))
        return self.x_star + np.sqrt(c) * (g * r[:, None]) @ L.T
