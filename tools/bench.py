"""``stepmap bench``: time the real workloads beside scipy's solve_ivp in the same run.

Every figure is measured here, now; nothing is asserted.  Ratios are stepmap / baseline.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

#: name -> benchmark function (quick: bool) -> dict of figures, in registration order
REGISTRY: dict[str, Callable[[bool], dict]] = {}


def benchmark(name: str):
    """Decorator: register ``fn(quick: bool) -> dict`` as a part of ``stepmap bench``.

    Parameters
    ----------
    name : str
        A unique name for the benchmark (its figures keep their own keys).
    """
    def deco(fn):
        if name in REGISTRY and REGISTRY[name] is not fn:
            raise ValueError(f"benchmark: the name {name!r} is taken by {REGISTRY[name].__qualname__}")
        REGISTRY[name] = fn
        return fn
    return deco


def _rate(fn, n: int) -> float:
    t0 = time.perf_counter()
    fn()
    return n / (time.perf_counter() - t0)


def hopper_inputs(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Apex states and controls around the {5, 1.3} cycle (the ROA of thesis 4.4.2)."""
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(4.0, 6.0, n), rng.uniform(1.0, 1.6, n)]
    U = np.c_[rng.uniform(0.25, 0.42, n), rng.uniform(0, 1500, n), rng.uniform(0, 1500, n)]
    return X, U


@benchmark("hopper")
def bench_hopper(quick: bool) -> dict:
    from ..optim.core import reference
    from ..optim.core.step_map import step_map

    F = step_map("hopper")
    n_batch = 20_000 if quick else 100_000
    X, U = hopper_inputs(n_batch)
    F.batch(X[:300], U[:300])                       # compile / warm up
    batched = max(_rate(lambda: F.batch(X, U), n_batch) for _ in range(2))
    n_single = 2_000 if quick else 10_000
    x, u = X[0], U[0]
    single = _rate(lambda: [F(x, u) for _ in range(n_single)], n_single)
    # scipy at the same accuracy: rtol 1e-10 matches the step map's ~1e-10 relative state error
    n_ref = 40 if quick else 150
    Xr, Ur = hopper_inputs(n_ref, seed=1)
    ref = _rate(lambda: [reference.hopper_step(*Xr[i], *Ur[i], rtol=1e-10, atol=1e-12) for i in range(n_ref)], n_ref)
    return {"hopper_steps_per_s_batched": batched, "hopper_steps_per_s_single": single,
            "scipy_hopper_steps_per_s": ref, "hopper_batched_over_scipy": batched / ref,
            "hopper_single_over_scipy": single / ref}


@benchmark("walker")
def bench_walker(quick: bool) -> dict:
    from ..optim.core import reference
    from ..optim.core.step_map import step_map

    F = step_map("simplest_walker")
    x = np.array([-0.0594, -0.0532, -0.3398])
    u = np.array([-0.4006])
    F(x, u)
    n = 500 if quick else 3000
    single = _rate(lambda: [F(x, u) for _ in range(n)], n)
    n_ref = 20 if quick else 80
    ref = _rate(lambda: [reference.walker_step(*x, rtol=1e-10, atol=1e-12) for _ in range(n_ref)], n_ref)
    return {"walker_steps_per_s_single": single, "scipy_walker_steps_per_s": ref, "walker_single_over_scipy": single / ref}


@benchmark("fixed-point")
def bench_fixed_point(quick: bool) -> dict:
    """Our Newton on the exact map (AD Jacobian) beside the thesis's recipe with scipy: a root
    finder (fsolve) on y_next(theta) - y* of the DOP853 reference step (2.5, 5.4.1)."""
    from scipy.optimize import fsolve

    from ..optim.core import reference
    from ..optim.core.limit_cycle import fixed_point

    fixed_point("hopper", [5.0, 1.3], free=("theta",))     # compile / warm up
    times, ref_times = [], []
    speeds = np.linspace(2.0, 6.0, 5 if quick else 17)
    for xdot in speeds:
        t0 = time.perf_counter()
        lc = fixed_point("hopper", [float(xdot), 1.3], free=("theta",))
        times.append(1e3 * (time.perf_counter() - t0))
        if not lc.ok:
            raise RuntimeError(f"bench: hopper fixed point at {xdot} did not converge ({lc.status})")
    for xdot in speeds[:3]:
        guess = float(np.arcsin(min(0.95, xdot * np.pi * np.sqrt(80 / 32000) / 2)))
        t0 = time.perf_counter()
        fsolve(lambda th: reference.hopper_step(xdot, 1.3, th[0], 0, 0, rtol=1e-10).next_state[1] - 1.3, [guess],
               xtol=1e-11)
        ref_times.append(1e3 * (time.perf_counter() - t0))
    ms, ref = statistics.median(times), statistics.median(ref_times)
    return {"hopper_fixed_point_ms": ms, "hopper_fixed_point_ms_max": max(times),
            "scipy_hopper_fixed_point_ms": ref, "hopper_fixed_point_speedup": ref / ms}


def bench_codegen() -> dict:
    from ..symbolic import codegen

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        codegen.generate(Path(tmp))
        return {"codegen_s": time.perf_counter() - t0}


def _pipeline_times(build, load, guess) -> dict:
    """Seconds to freeze (SymPy), generate (CasADi functions), compile the step and its Jacobian
    (into an empty cache), and milliseconds for a warm fixed point from ``guess``."""
    import os

    from ..optim.core.limit_cycle import fixed_point
    from ..optim.core.step_map import StepMap

    t0 = time.perf_counter()
    frozen = build()
    t1 = time.perf_counter()
    model = load(frozen)
    t2 = time.perf_counter()
    old = os.environ.get("STEPMAP_CACHE")
    with tempfile.TemporaryDirectory() as cache:
        os.environ["STEPMAP_CACHE"] = cache
        try:
            F = StepMap(model)
            F(guess)
            t3 = time.perf_counter()
            F.jacobian(guess)
            t4 = time.perf_counter()
            lc = fixed_point(F, guess)
            if not lc.ok:
                raise RuntimeError(f"bench: no {model.name} cycle from {guess} ({lc.status}: {lc.message})")
            warm = []
            for _ in range(5):
                t = time.perf_counter()
                fixed_point(F, guess)
                warm.append(1e3 * (time.perf_counter() - t))
        finally:
            if old is None:
                os.environ.pop("STEPMAP_CACHE", None)
            else:
                os.environ["STEPMAP_CACHE"] = old
    return {"freeze_s": t1 - t0, "codegen_s": t2 - t1, "step_compile_s": t3 - t2, "jacobian_compile_s": t4 - t3,
            "fixed_point_ms": statistics.median(warm), "step_native": bool(F._fast["native"])}


@benchmark("user-model")
def bench_user_model(quick: bool) -> dict:
    """A user's model from a file (McGeer's kneed walker, examples/models/kneed_walker.py) through
    the whole pipeline, beside the built-in compass gait measured the same way in this run."""
    from ..models import declaration, load_model, parse_source
    from ..optim.core.model import builtin_model
    from ..symbolic.models import MODELS

    path = Path(__file__).resolve().parents[1] / "examples" / "models" / "kneed_walker.py"
    if not path.exists():       # an installed (not editable) package has no examples/
        return {"user_model": f"not measured: {path} is not there"}
    user = _pipeline_times(lambda: declaration(parse_source(str(path))), load_model, [0.24, -1.1, -0.06])
    base = _pipeline_times(MODELS["compass_gait"], lambda frozen: builtin_model("compass_gait"), [0.27, -1.09, -0.38])
    out = {f"kneed_walker_{k}": v for k, v in user.items()}
    out.update({f"compass_gait_{k}": v for k, v in base.items() if k != "codegen_s"})
    return out


def run_benchmarks(quick: bool = False) -> dict:
    """Every registered benchmark (the experiment modules register theirs when imported), then
    the code generation time."""
    from .reproduce import load_targets

    load_targets()
    out: dict = {}
    for b in (*REGISTRY.values(), *EXTRA):
        out.update(b(quick))
    out.update(bench_codegen())
    return out


#: older benchmarks appended here by a module that does not register with :func:`benchmark` yet
EXTRA: list = []
