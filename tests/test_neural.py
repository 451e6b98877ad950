"""Small MLPs as CasADi expressions trained by Levenberg-Marquardt (optim/learning/neural.py; thesis 4.4.3.3,
6.6.2: networks trained with Levenberg-Marquardt on the mean squared error)."""

import ctypes

import numpy as np
import pytest

from stepmap.optim.core.compile import compiler
from stepmap.optim.learning.neural import MLP, n_params, train_mlp


def smooth(X):
    """A smooth test function of the hopper's apex box (xdot in 4..6, y in 1..1.6)."""
    return np.c_[np.sin(1.5 * X[:, 0]) * X[:, 1], np.exp(X[:, 1] - 1.3) + 0.1 * X[:, 0] ** 2]


def box(rng, n):
    return np.c_[rng.uniform(4, 6, n), rng.uniform(1.0, 1.6, n)]


@pytest.fixture(scope="module")
def fit():
    rng = np.random.default_rng(7)
    X = box(rng, 200)
    return X, train_mlp(X, smooth(X), hidden=(10,), seed=3, restarts=2)


def test_recovers_a_smooth_function_off_the_training_points(fit):
    X, res = fit
    Xt = box(np.random.default_rng(8), 500)
    err = np.abs(res.mlp(Xt) - smooth(Xt))
    span = np.ptp(smooth(Xt), axis=0)
    assert np.all(err.max(axis=0) < 2e-3 * span), err.max(axis=0) / span
    assert np.all(res.rmse < 5e-4 * span) and res.mlp.n_params == n_params((2, 10, 2)) == 52


def test_casadi_function_and_numpy_agree(fit):
    X, res = fit
    f = res.mlp.function()
    np.testing.assert_allclose(np.array(f(X.T)).T, res.mlp(X), rtol=0, atol=1e-13)
    np.testing.assert_allclose(res.mlp(X[3]), res.mlp(X[3:4])[0], rtol=0, atol=0)


def test_training_is_seeded_and_reproducible(fit):
    X, res = fit
    again = train_mlp(X, smooth(X), hidden=(10,), seed=3, restarts=2)
    np.testing.assert_array_equal(again.mlp.weights, res.mlp.weights)
    other = train_mlp(X, smooth(X), hidden=(10,), seed=4, restarts=1)
    assert not np.array_equal(other.mlp.weights, res.mlp.weights)


def test_save_and_load(fit, tmp_path):
    X, res = fit
    res.mlp.save(tmp_path / "net", {"training": res.as_json()})
    back = MLP.load(tmp_path / "net")
    np.testing.assert_array_equal(back(X), res.mlp(X))
    assert back.sizes == (2, 10, 2)


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_generated_c_computes_the_same_network(fit, tmp_path):
    import subprocess

    from stepmap.optim.core.compile import NativeFunction

    X, res = fit
    src = res.mlp.generate_c(tmp_path / "net.c", name="net")
    assert src.exists() and (tmp_path / "net.h").exists()
    lib = tmp_path / "libnet.so"
    subprocess.run([compiler(), "-O2", "-shared", "-fPIC", str(src), "-o", str(lib), "-lm"], check=True)
    ctypes.CDLL(str(lib))
    native = NativeFunction(lib, res.mlp.function("net"))
    for x in X[:20]:
        np.testing.assert_allclose(native(x)[0], res.mlp(x), rtol=0, atol=1e-12)


def test_four_inputs_as_issue_5_needs():
    """u = f(x_fixed, x_k): a generic input size."""
    rng = np.random.default_rng(1)
    X = np.c_[box(rng, 150), box(rng, 150)]
    Y = X[:, 0] - X[:, 2] + 0.5 * X[:, 1] * X[:, 3]
    res = train_mlp(X, Y, hidden=(6,), seed=0, restarts=1)
    assert res.mlp.sizes == (4, 6, 1) and res.rmse[0] < 1e-3 * np.ptp(Y)


@pytest.mark.parametrize("make, match", [
    (lambda: train_mlp(np.zeros((5, 2)), np.zeros((4, 1))), "same rows"),
    (lambda: train_mlp(np.zeros((5, 2)), np.zeros((5, 1)), restarts=0), "restarts"),
    (lambda: train_mlp(np.full((5, 2), np.nan), np.zeros((5, 1))), "X must be finite"),
    (lambda: train_mlp(np.zeros((3, 2)), np.zeros((3, 1)), hidden=(8,), l2=0.0), "too few"),
    (lambda: MLP((2,), np.zeros(0), [0, 0], [1, 1], [0], [1]), "sizes"),
    (lambda: MLP((2, 3, 1), np.zeros(5), [0, 0], [1, 1], [0], [1]), "weights"),
    (lambda: MLP((2, 3, 1), np.zeros(13), [0, 0], [1, 0], [0], [1]), "x_scale"),
    (lambda: MLP((2, 3, 1), np.zeros(13), [0, 0], [1, 1], [0], [1], activation="relu"), "activation"),
    (lambda: MLP.initial((2, 3, 1))(np.zeros((4, 3))), "X must have 2"),
])
def test_bad_input_raises(make, match):
    with pytest.raises(ValueError, match=match):
        make()
