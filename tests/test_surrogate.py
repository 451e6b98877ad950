"""Polynomial surrogates (thesis 7.3.2, eq 7.2, 7.4.2.2) and the success classifier."""

import numpy as np
import pytest

from stepmap.optim.learning.dataset import StepDataset
from stepmap.optim.learning.feasibility import SuccessClassifier, fit_success_classifier
from stepmap.optim.learning.surrogate import (Polynomial, StepSurrogate, fit_polynomial, fit_quality,
                                     fit_step_surrogate, in_box, monomials)

#: a synthetic model's names: two states, three controls, the next state and five outputs
STATES, CONTROLS = ("a", "b"), ("u", "v", "w")
INPUT_NAMES = STATES + CONTROLS
MAP_OUTPUTS, AUX_OUTPUTS = ("next_a", "next_b"), ("o1", "o2", "o3", "o4", "o5")


def test_monomial_counts_of_7422():
    """7.4.2.2: a second-order polynomial in the five inputs has 21 constants (C(7, 2)); third order 56."""
    assert len(monomials(5, 2)) == 21
    assert len(monomials(5, 3)) == 56
    assert monomials(5, 2)[0] == (0, 0, 0, 0, 0)


@pytest.mark.parametrize("degree", [2, 3])
def test_recovers_a_known_polynomial_exactly(degree):
    rng = np.random.default_rng(degree)
    exps = monomials(5, degree)
    coef = rng.normal(size=len(exps))
    truth = Polynomial(INPUT_NAMES, exps, coef, np.zeros(5), np.ones(5))
    X = rng.uniform(-2, 3, (400, 5))
    fit = fit_polynomial(X, truth(X), degree)
    Xn = rng.uniform(-2, 3, (50, 5))
    np.testing.assert_allclose(fit(Xn), truth(Xn), rtol=1e-9, atol=1e-9)


def test_casadi_and_horner_forms_equal_numpy():
    rng = np.random.default_rng(1)
    exps = monomials(5, 3)
    p = Polynomial(INPUT_NAMES, exps, rng.normal(size=len(exps)), rng.normal(size=5), rng.uniform(0.5, 2, 5))
    import casadi as ca

    x = ca.SX.sym("x", 5)
    f = ca.Function("p", [x], [p.casadi(x)])
    X = rng.normal(size=(20, 5))
    np.testing.assert_allclose([float(f(r)) for r in X], p(X), rtol=1e-12, atol=1e-12)


def test_constrained_fit_respects_its_bound():
    rng = np.random.default_rng(2)
    X = rng.uniform(0, 1, (300, 2))
    y = np.sin(6 * X[:, 0]) * 0.3 + 0.05               # dips below zero; a cubic fit undershoots
    free = fit_polynomial(X, y, 3, ("a", "b"))
    bounded = fit_polynomial(X, y, 3, ("a", "b"), min_value=0.0)
    assert free(X).min() < 0
    assert bounded(X).min() >= -1e-7


def test_fit_quality_measure():
    """Within 90% accuracy means |error| <= 10% of |true| (7.4.2.2)."""
    q = fit_quality(np.array([1.0, 2.0, -1.0, 10.0]), np.array([1.05, 2.5, -0.95, 11.0]))
    assert q.within_90pct == pytest.approx(0.75)
    assert q.max_abs == pytest.approx(1.0)
    assert q.max_rel == pytest.approx(0.25)
    assert q.rms == pytest.approx(np.sqrt((0.05**2 + 0.5**2 + 0.05**2 + 1.0) / 4))
    # a true 0 (e.g. a push-off work at P = 0): relative error 0 where exact, infinite where not, never NaN
    assert fit_quality(np.array([0.0, 2.0]), np.array([0.0, 2.2])).max_rel == pytest.approx(0.1)
    assert fit_quality(np.array([0.0, 2.0]), np.array([1e-9, 2.0])).max_rel == np.inf


def _synthetic_dataset(seed=0, n=3000):
    """Inputs in the thesis ranges, outputs exactly polynomial of the fitted degrees, 20% failed rows."""
    rng = np.random.default_rng(seed)
    X = rng.uniform([0.5, 1.01, 0.035, 0, 0], [2, 1.5, 0.7854, 7, 7], (n, 5))
    outs = {}
    for k, name in enumerate(MAP_OUTPUTS + AUX_OUTPUTS):
        deg = 2 if name in MAP_OUTPUTS else 3
        exps = monomials(5, deg)
        p = Polynomial(INPUT_NAMES, exps, rng.normal(size=len(exps)) * 0.1, X.mean(0), X.std(0))
        outs[name] = p(X) + 10.0                          # well away from zero: relative errors defined
    fail = np.where(rng.uniform(size=n) < 0.2, 3, 0)
    for name in outs:
        outs[name] = np.where(fail > 0, np.nan, outs[name])
    return StepDataset(X, fail, outs, {"model": "synthetic", "formulation_hash": "0" * 64}, STATES, CONTROLS)


def test_step_surrogate_fits_polynomial_data_exactly_and_round_trips(tmp_path):
    data = _synthetic_dataset()
    fit = fit_step_surrogate(data, seed=4)
    assert set(fit.surrogate.polynomials) == set(MAP_OUTPUTS + AUX_OUTPUTS)
    assert len(fit.train) + len(fit.test) == int(data.ok.sum())
    assert abs(len(fit.train) / (len(fit.train) + len(fit.test)) - 0.75) < 1e-3
    for name, q in fit.quality.items():
        assert q.within_90pct == 1.0 and q.max_abs < 1e-8, name
    # reproducible from the seed, different with another seed
    assert np.array_equal(fit_step_surrogate(data, seed=4).test, fit.test)
    with pytest.raises(ValueError, match="select must have one entry per row"):
        fit_step_surrogate(data, select=np.ones(len(data) - 1, dtype=bool))
    assert not np.array_equal(fit_step_surrogate(data, seed=5).test, fit.test)
    fit.surrogate.save(tmp_path / "s")
    back = StepSurrogate.load(tmp_path / "s")
    X = data.inputs[:7]
    for name in fit.surrogate.polynomials:
        np.testing.assert_array_equal(back.predict(X)[name], fit.surrogate.predict(X)[name])
    xn, aux = back.function(X[0, :2], X[0, 2:])
    np.testing.assert_allclose(np.asarray(xn).ravel(), [fit.surrogate.predict(X[:1])[n][0] for n in MAP_OUTPUTS])
    np.testing.assert_allclose(np.asarray(aux).ravel(), [fit.surrogate.predict(X[:1])[n][0] for n in back.aux_names])
    with pytest.raises(ValueError, match="not a saved"):
        SuccessClassifier.load(tmp_path / "s")


def test_thesis_fit_accuracy_is_reported_per_output(thesis_dataset):
    """The within-90% shares on the real dataset are computed (compared with the thesis in the
    report, not asserted: they depend on which steps succeed, which the thesis's own reading of its
    failure rules decides); here only their sanity."""
    fit = fit_step_surrogate(thesis_dataset, seed=0)
    for name, q in fit.quality.items():
        assert 0.5 < q.within_90pct <= 1.0 and q.rms > 0 and q.n == len(fit.test)


def test_planning_fit_uses_rows_that_stay_in_the_box(thesis_dataset, planning_fit):
    box = in_box(thesis_dataset) & thesis_dataset.ok
    assert len(planning_fit.train) + len(planning_fit.test) == int(box.sum())
    assert box[planning_fit.train].all()


def test_success_classifier(thesis_dataset, classifier, tmp_path):
    clf, q = classifier
    assert q.accuracy > 0.9 and q.accepted > 1000
    assert q.accepted_failing < 0.05                         # P >= 0.95 accepted: few of them fail
    clf.save(tmp_path / "c")
    back = SuccessClassifier.load(tmp_path / "c")
    X = thesis_dataset.inputs[:11]
    np.testing.assert_array_equal(back.logit(X), clf.logit(X))
    assert back.threshold == clf.threshold == pytest.approx(np.log(19))
    with pytest.raises(ValueError, match="probability"):
        fit_success_classifier(thesis_dataset, probability=1.0)


def test_saved_surrogate_loads_for_its_model_only(planning_fit, classifier, tmp_path):
    """One data file (npz + json, checksummed) holds the surrogate and its classifier; it loads
    for the model whose formulation hash it names and for no other; a changed file is refused."""
    from stepmap.errors import DamagedFileError
    from stepmap.optim.learning.surrogate_file import load_surrogate, save_surrogate

    clf, _ = classifier
    path = save_surrogate(tmp_path / "plan", planning_fit.surrogate, clf)
    back = load_surrogate(path, "hopper_nondim")
    X = np.array([[1.0, 1.2, 0.3, 0.5, 1.0], [1.5, 1.1, 0.2, 0.0, 2.0]])
    for name, p in planning_fit.surrogate.polynomials.items():
        np.testing.assert_array_equal(back.surrogate.polynomials[name](X), p(X))
    np.testing.assert_array_equal(back.classifier.logit(X), clf.logit(X))
    assert back.classifier.threshold == clf.threshold and back.surrogate.aux_names == planning_fit.surrogate.aux_names
    assert load_surrogate(save_surrogate(tmp_path / "alone", planning_fit.surrogate), "hopper_nondim").classifier is None
    with pytest.raises(ValueError, match="not of hopper"):
        load_surrogate(path, "hopper")                       # same names, another formulation
    text = (tmp_path / "plan.json").read_text()
    (tmp_path / "plan.json").write_text(text.replace('"threshold"', '"threshold" ', 1))
    with pytest.raises(DamagedFileError):
        load_surrogate(path, "hopper_nondim")


def test_bad_input():
    with pytest.raises(ValueError, match="rows"):
        fit_polynomial(np.zeros((5, 2)), np.zeros(4), 2)
    with pytest.raises(ValueError, match="finite"):
        fit_polynomial(np.array([[0.0, np.nan]] * 10), np.zeros(10), 1)
    with pytest.raises(ValueError, match="at least"):
        fit_polynomial(np.zeros((3, 5)), np.zeros(3), 2)
    with pytest.raises(ValueError, match="monomials"):
        monomials(0, 2)
