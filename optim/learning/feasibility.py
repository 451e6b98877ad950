"""Where the step map succeeds: a polynomial logistic classifier fitted to the failure labels of a
step dataset (the rules of 7.4.1).

The surrogates of 7.4.2.2 are fitted to the successful steps only (the thesis discards the failed
ones), so they extrapolate smoothly into regions where the exact step fails (e.g. small theta and
little braking force at speed: the leg is back at its rest length while the body still descends).
A planner that trusts them there plans steps that fail.  This classifier gives a smooth margin,
the log-odds s(x, u) of success (a polynomial like the surrogates), that a planner can keep above
a threshold.  Fitted by L2-regularised logistic regression (scipy L-BFGS) on a seeded split.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import minimize
from scipy.special import expit

from ...errors import InputError
from .dataset import StepDataset
from .surrogate import Polynomial, design_matrix, load_polynomials, monomials, save_polynomials, train_test_split


@dataclass(frozen=True)
class SuccessClassifier:
    """log-odds of success as a polynomial; ``threshold`` is the log-odds a planner must keep."""

    logit: Polynomial
    threshold: float
    metadata: dict = field(default_factory=dict)

    def probability(self, X: np.ndarray) -> np.ndarray:
        return expit(self.logit(X))

    def save(self, path: Path) -> Path:
        return save_polynomials(path, "stepmap.SuccessClassifier", self.logit.columns(),
                                dict(self.metadata, threshold=self.threshold), self.logit.input_names)

    @classmethod
    def load(cls, path: Path) -> "SuccessClassifier":
        cols, meta, names = load_polynomials(path, "stepmap.SuccessClassifier")
        return cls(Polynomial.from_columns(cols, names), float(meta.pop("threshold")), meta)


@dataclass(frozen=True)
class ClassifierQuality:
    """On the test rows: share classified correctly, and among the rows the classifier accepts
    (log-odds >= threshold) the share that actually fails."""

    accuracy: float
    accepted: int
    accepted_failing: float
    n: int


def fit_success_classifier(data: StepDataset, degree: int = 3, seed: int = 0, train_fraction: float = 0.75,
                           probability: float = 0.95, l2: float = 1e-4) -> tuple[SuccessClassifier, ClassifierQuality]:
    """Fit P(success | x, u) on every row of ``data`` by L2-regularised logistic regression on
    the monomials of the inputs (the failure rules of 7.4.1 as labels).

    Parameters
    ----------
    data : StepDataset
        Exact steps with their failure codes (:func:`step_dataset`); successes and failures.
    degree : int
        Total degree of the log-odds polynomial s(x, u).
    seed : int
        Seed of the train/test split.
    train_fraction : float
        Share of the rows fitted, in (0, 1); the rest measure the accuracy.
    probability : float
        The planner's threshold as a probability of success, in [0.5, 1): the classifier's
        ``threshold`` is its log-odds, log(p / (1 - p)).
    l2 : float
        Ridge weight on the coefficients, >= 0.

    Returns
    -------
    (SuccessClassifier, ClassifierQuality)
        The classifier and its accuracy, false-positive and false-negative rates on the test rows.

    Raises
    ------
    ValueError
        ``probability`` outside [0.5, 1); a dataset without both successes and failures.

    See Also
    --------
    step_dataset : the labelled data.
    surrogate_model, exact_model : use it as the planners' constraint.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> grid = so.dataset_grid("hopper_nondim", {"xdot": (0.5, 2), "y": (1.01, 1.5), "Pb": (0, 7), "Pt": (0, 7)}, 5)
    >>> clf, quality = so.fit_success_classifier(so.step_dataset("hopper_nondim", grid.points()))
    >>> quality.accuracy > 0.8
    True
    """
    if not 0.5 <= probability < 1:
        raise InputError(f"probability must be in [0.5, 1), got {probability}")
    X = data.inputs
    y = data.ok.astype(float)
    if y.min() == y.max():
        raise InputError("fit_success_classifier: the dataset needs both successes and failures")
    tr, te = train_test_split(len(X), train_fraction, seed)
    lo, hi = X.min(axis=0), X.max(axis=0)
    center, half = (hi + lo) / 2, np.where(hi > lo, (hi - lo) / 2, 1.0)
    exps = monomials(X.shape[1], degree)
    A = design_matrix((X - center) / half, exps)
    At, yt = A[tr], y[tr]

    def loss(c):
        s = At @ c
        # log(1 + exp(-s)) for successes, log(1 + exp(s)) for failures, written stably
        lv = np.logaddexp(0.0, np.where(yt > 0.5, -s, s))
        grad = At.T @ (expit(s) - yt) / len(yt) + 2 * l2 * c
        return float(lv.mean() + l2 * c @ c), grad

    res = minimize(loss, np.zeros(len(exps)), jac=True, method="L-BFGS-B", options={"maxiter": 2000})
    if not np.all(np.isfinite(res.x)):
        raise RuntimeError(f"fit_success_classifier: logistic regression failed ({res.message})")
    poly = Polynomial(tuple(data.input_names), exps, res.x, center, half)
    thr = float(np.log(probability / (1 - probability)))
    clf = SuccessClassifier(poly, thr, {"degree": degree, "seed": seed, "probability": probability, "l2": l2,
                                        "converged": bool(res.success), "model": data.metadata.get("model")})
    s = A[te] @ res.x
    acc = s >= thr
    quality = ClassifierQuality(float(np.mean((s >= 0) == (y[te] > 0.5))), int(acc.sum()),
                                float(np.mean(y[te][acc] < 0.5)) if acc.any() else float("nan"), int(len(te)))
    return clf, quality


__all__ = ["SuccessClassifier", "ClassifierQuality", "fit_success_classifier"]
