"""``stepmap bench``: time the real workloads beside scipy's solve_ivp in the same run.

Every figure is measured here, now; nothing is asserted.  Ratios are stepmap / baseline.

A figure's key ends in its unit: ``_ms`` milliseconds (per call, step or plan, e.g. the
stepping-stones benchmark's ``surrogate_realtime_plan_ms_median``), ``_s`` seconds (a command or
a build), ``_per_s`` a rate; ratios (``_speedup``, ``_over_``, ``_ratio``) have none.  The
results these figures are read from keep SI seconds (a Run's ``solve_seconds``,
:attr:`stepmap.result.Result.seconds`); a benchmark prints the unit its figures are read in.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from ..errors import InputError
from ..status import Status
from .ab import hopper_inputs

#: name -> benchmark function (quick: bool) -> dict of figures, in registration order
BENCHMARKS: dict[str, Callable[[bool], dict]] = {}


def benchmark(name: str):
    """Decorator: register ``fn(quick: bool) -> dict`` as a part of ``stepmap bench``.

    Parameters
    ----------
    name : str
        A unique name for the benchmark (its figures keep their own keys).
    """
    def deco(fn):
        if name in BENCHMARKS and BENCHMARKS[name] is not fn:
            raise ValueError(f"benchmark: the name {name!r} is taken by {BENCHMARKS[name].__qualname__}")
        BENCHMARKS[name] = fn
        return fn
    return deco


def _rate(fn, n: int) -> float:
    t0 = time.perf_counter()
    fn()
    return n / (time.perf_counter() - t0)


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


#: the start-up commands (each a fresh process, warm: run once before it is timed), by figure name
STARTUP_COMMANDS = {
    "startup_python_s": ["-c", "pass"],
    "startup_numpy_s": ["-c", "import numpy"],
    "startup_import_s": ["-c", "import stepmap.optim"],
    "startup_step_map_s": ["-c", "import stepmap.optim as so; F = so.step_map('hopper'); "
                                 "F({'xdot': 5.0, 'y': 1.3}, {'theta': 0.3465, 'Pb': 0.0, 'Pt': 0.0})"],
    "startup_cli_step_s": ["-m", "stepmap.tools.cli", "step", "hopper", "--state", "xdot=5", "y=1.3",
                           "--control", "theta=0.3465"],
    "startup_cli_limit_cycle_s": ["-m", "stepmap.tools.cli", "limit-cycle", "hopper", "--state", "xdot=5", "y=1.3"],
}


@benchmark("startup")
def bench_startup(quick: bool) -> dict:
    """Seconds from a fresh Python process to its answer, warm (the compile cache filled by a run
    before): the interpreter alone, ``import stepmap.optim``, that plus ``step_map("hopper")`` and
    one step (goal 0.15 s), and the ``stepmap step`` / ``stepmap limit-cycle`` commands on the
    hopper (goal 0.3 s); best of 3 (5 without ``quick``), each as wall-clock seconds and as CPU
    seconds (``startup_<x>_cpu_s``, what the process itself spent: on a shared machine its wall
    time also waits for the others).  ``startup_numpy_s`` (the interpreter and ``import numpy``)
    is the floor every command stands on.  See :func:`startup_seconds`."""
    return startup_seconds({"": None}, 3 if quick else 5)[""]


def startup_seconds(packages: Mapping[str, Path | None], rounds: int) -> dict[str, dict[str, float]]:
    """The best of ``rounds`` wall-clock seconds of each :data:`STARTUP_COMMANDS` command, and the
    best of its CPU seconds (``<name>_cpu_s``), per package, the packages taking turns (so that
    they share the machine's load).

    Every command runs once first with ``STEPMAP_COMPILE=foreground``, so that what it compiles
    is in the cache before it is timed (a background compile still running would time a cold
    start, interpreted, beside gcc).  The processes keep their bytecode (in a temporary
    ``PYTHONPYCACHEPREFIX``, whatever ``PYTHONDONTWRITEBYTECODE`` says), as an installed package
    has it.

    Parameters
    ----------
    packages : mapping of str to Path or None
        label -> a folder holding a ``stepmap`` package to put first on ``PYTHONPATH``
        (:func:`stepmap.tools.ab.revision_tree`), or None for this process's own.
    rounds : int
        Timings per command and package.

    Returns
    -------
    dict
        label -> figure name -> seconds.

    Examples
    --------
    >>> startup_seconds({"here": None}, rounds=1)["here"]["startup_cli_step_cpu_s"]   # doctest: +SKIP
    0.39
    """
    import os
    import subprocess
    import sys

    out: dict[str, dict[str, float]] = {label: {} for label in packages}
    with tempfile.TemporaryDirectory() as pycache:
        base = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE", "PYTHONPATH")}
        envs = {label: base | {"PYTHONPYCACHEPREFIX": str(Path(pycache) / str(i))}
                       | ({} if folder is None else {"PYTHONPATH": str(folder)})
                for i, (label, folder) in enumerate(packages.items())}
        for name, args in STARTUP_COMMANDS.items():
            command = [sys.executable, *args]
            runs = []
            for label, folder in packages.items():        # warm: compiled, bytecode written
                warm = subprocess.run(command, capture_output=True, text=True,
                                      env=envs[label] | {"STEPMAP_COMPILE": "foreground"})
                if warm.returncode == 0:
                    runs.append(label)
                elif folder is None:
                    raise RuntimeError(f"bench: {' '.join(args)} failed: {warm.stderr.strip()[-2000:]}")
                else:           # a revision without the command (or broken): no figure for it
                    out[label][name] = out[label][_cpu_name(name)] = float("nan")
            times: dict[str, list[float]] = {label: [] for label in runs}
            cpu: dict[str, list[float]] = {label: [] for label in runs}
            for r in range(rounds):
                for label in (runs if r % 2 == 0 else runs[::-1]):
                    c0, t0 = _children_cpu(), time.perf_counter()
                    subprocess.run(command, check=True, capture_output=True, env=envs[label])
                    times[label].append(time.perf_counter() - t0)
                    cpu[label].append(_children_cpu() - c0)
            for label in runs:
                out[label][name] = min(times[label])
                out[label][_cpu_name(name)] = min(cpu[label])
    return out


def _children_cpu() -> float:
    """CPU seconds (user + system) of this process's children that have ended."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _cpu_name(name: str) -> str:
    """``startup_x_s`` -> ``startup_x_cpu_s``: the CPU time of a start-up command (its wall time
    waits for the other processes of a shared machine too)."""
    return name[:-2] + "_cpu_s"


def compare_startup(revision: str, rounds: int = 3) -> dict:
    """The start-up figures of this checkout beside those of the git ``revision``, in turn in this
    run (:func:`startup_seconds`): ``ab_<figure>``, ``ab_<figure>_revision`` and ``ab_<figure>_ratio``
    (this checkout / the revision).

    Examples
    --------
    >>> compare_startup("main", rounds=3)["ab_startup_cli_limit_cycle_cpu_s_ratio"]    # doctest: +SKIP
    0.92
    """
    from . import ab as abtest

    with tempfile.TemporaryDirectory(prefix="stepmap-ab-startup-") as tmp:
        found = startup_seconds({"here": None, "revision": abtest.revision_tree(revision, Path(tmp))}, rounds)
    out = {}
    for name, here in found["here"].items():
        there = found["revision"][name]
        out.update({f"ab_{name}": here, f"ab_{name}_revision": there, f"ab_{name}_ratio": here / there})
    return out


def bench_codegen() -> dict:
    from ..symbolic import codegen

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        codegen.generate(Path(tmp))
        return {"codegen_s": time.perf_counter() - t0}


@dataclass(frozen=True)
class PipelineCase:
    """A model timed from its declaration to its first OCLF solve (see :func:`_pipeline_times`).

    ``build`` returns the frozen declaration; ``guess`` and ``controls`` start the fixed point
    (None: the model's declared guess and control defaults); ``oclf`` holds the OCLF keyword
    arguments (``S``, ``cost``; empty: the model's declared defaults), None for a model without
    controls; ``S_from_cycle``: the OCLF's S is :func:`cycle_lyapunov_weight` of the fixed point
    (for a model that declares no S)."""

    label: str
    build: Callable
    guess: Sequence[float] | None = None
    controls: Mapping[str, float] | None = None
    oclf: Mapping | None = None
    S_from_cycle: bool = False


#: the decrease rate of every first OCLF solve (eq 4.8)
PIPELINE_ALPHA = 0.5


def cycle_lyapunov_weight(F, x_star, u) -> np.ndarray:
    """The S of a Lyapunov function of the cycle's linearised step map A = dF/dx at the fixed
    point: the solution of the discrete Lyapunov equation A' S A - S = -I (so that V(x) =
    (x - x*)' S (x - x*) decreases along the uncontrolled linearised steps, eq 4.7).

    Parameters
    ----------
    F : StepMap
        The step map.
    x_star, u : array
        The fixed point and its controls.

    Returns
    -------
    numpy.ndarray
        S, symmetric positive definite when the cycle is stable (every multiplier inside the unit
        circle).
    """
    from scipy.linalg import solve_discrete_lyapunov

    A = np.asarray(F.jacobian(x_star, u).dx_dx, dtype=float)
    S = solve_discrete_lyapunov(A.T, np.eye(len(A)))
    return (S + S.T) / 2


def first_oclf(case: PipelineCase, F, x_star, u):
    """The first OCLF problem of a pipeline case: its solver at the fixed point ``x_star`` (with
    controls ``u``), alpha :data:`PIPELINE_ALPHA`, and its start, the fixed point with the second
    section coordinate raised by 0.02 (a walker's stance-leg rate slowed down by 0.02 rad/s).

    Parameters
    ----------
    case : PipelineCase
        With ``oclf`` not None.
    F : StepMap
        The case's step map.
    x_star, u : array
        Its fixed point and controls.

    Returns
    -------
    OCLF, numpy.ndarray
        The solver and the start state.
    """
    from ..optim.control.oclf import OCLF

    fields = dict(case.oclf)
    if case.S_from_cycle:
        fields["S"] = cycle_lyapunov_weight(F, x_star, u)
    oc = OCLF(x_star, model=F, alpha=PIPELINE_ALPHA, u_star=u, **fields)
    x0 = np.array(x_star, dtype=float)
    x0[min(1, F.model.nx - 1)] += 0.02
    return oc, x0


def _pipeline_times(case: PipelineCase) -> dict:
    """First use of a model, into an empty cache (nothing generated or compiled earlier is
    reused): seconds to freeze (SymPy), generate (the CasADi module, printed and imported), make
    the first step and the first Jacobian (their libraries compiling in the background,
    ``STEPMAP_COMPILE``), the first fixed point from the declaration on (``first_fixed_point_s``:
    all of the above and the Newton iteration), the first OCLF solve (its NLP built and compiling
    in the background) and until every library is compiled (``compiled_s``, from the start);
    then, compiled, milliseconds for a warm step and a warm fixed point from the guess."""
    import os

    from ..models import load_model
    from ..optim.core.limit_cycle import fixed_point
    from ..optim.core.step_map import StepMap

    old = os.environ.get("STEPMAP_CACHE")
    with tempfile.TemporaryDirectory() as cache:
        os.environ["STEPMAP_CACHE"] = cache
        try:
            t0 = time.perf_counter()
            frozen = case.build()
            t1 = time.perf_counter()
            model = load_model(frozen)
            t2 = time.perf_counter()
            guess = model.state_guess if case.guess is None else np.asarray(case.guess, dtype=float)
            u = model.control_vector(dict(case.controls or {}))
            F = StepMap(model)
            F(guess, u)
            t3 = time.perf_counter()
            F.jacobian(guess, u)
            t4 = time.perf_counter()
            lc = fixed_point(F, guess, u)
            t5 = time.perf_counter()
            if not lc.ok:
                raise RuntimeError(f"bench: no {model.name} cycle from {guess} ({lc.status}: {lc.message})")
            x_star = np.array(list(lc.state.values()))
            out = {"freeze_s": t1 - t0, "codegen_s": t2 - t1, "first_step_s": t3 - t2, "first_jacobian_s": t4 - t3,
                   "first_fixed_point_s": t5 - t0}
            oc = None
            if case.oclf is not None:
                oc, x0 = first_oclf(case, F, x_star, u)
                t = time.perf_counter()
                sol = oc.solve(x0, warm=u)
                out["first_oclf_s"] = time.perf_counter() - t
                out["first_oclf_status"] = Status(sol.status).value
            F.wait_for_compilation()
            if oc is not None:
                oc.wait_for_compilation()
            out["compiled_s"] = time.perf_counter() - t0
            step = []
            for _ in range(5):
                t = time.perf_counter()
                for _ in range(20):
                    F(x_star, u)
                step.append(1e3 * (time.perf_counter() - t) / 20)
            warm = []
            for _ in range(5):
                t = time.perf_counter()
                fixed_point(F, guess, u)
                warm.append(1e3 * (time.perf_counter() - t))
            out.update({"step_ms": statistics.median(step), "fixed_point_ms": statistics.median(warm),
                        "step_native": bool(F._fast["native"]), "jacobian_native": F.jacobian_compiled})
        finally:
            if old is None:
                os.environ.pop("STEPMAP_CACHE", None)
            else:
                os.environ["STEPMAP_CACHE"] = old
    return out


#: the folder of the users' model files the user-model benchmark loads
USER_MODELS = Path(__file__).resolve().parents[1] / "examples" / "models"


def user_model_cases() -> dict[str, PipelineCase]:
    """The user-model benchmark's cases by label: the built-in compass gait
    (:func:`compass_gait_baseline`) first, then users' models from files (the rimless wheel,
    examples/models/rimless_wheel.py, the compass gait with push-off,
    examples/models/compass_push_off.py, and McGeer's kneed walker, examples/models/kneed_walker.py).

    Examples
    --------
    >>> list(user_model_cases())
    ['compass_gait', 'rimless_wheel', 'compass_push_off', 'kneed_walker']
    """
    from ..models import declaration, parse_source

    def user(name):
        return lambda: declaration(parse_source(str(USER_MODELS / f"{name}.py")))

    cases = [compass_gait_baseline(),
             PipelineCase("rimless_wheel", user("rimless_wheel"), oclf={}),
             PipelineCase("compass_push_off", user("compass_push_off"), controls={"tau": 0.0, "P": 2.0}, oclf={}),
             PipelineCase("kneed_walker", user("kneed_walker"), [0.24, -1.1, -0.06])]
    return {case.label: case for case in cases}


def first_use_times(label: str) -> dict:
    """:func:`_pipeline_times` of the case ``label`` of :func:`user_model_cases` in a process of
    its own, as a user's first command meets it: nothing imported before (SymPy's import is part
    of the first freeze), nothing in the compile cache; ``launch_s``: the seconds from starting
    the process to the declaration's build (the interpreter, NumPy, CasADi and stepmap).

    Examples
    --------
    >>> first_use_times("rimless_wheel")["first_fixed_point_s"]      # doctest: +SKIP
    2.0
    """
    import json
    import subprocess
    import sys

    code = ("import json, sys, time\n"
            "launched = float(sys.argv[2])\n"
            "from stepmap.tools.bench import _pipeline_times, user_model_cases\n"
            "case = user_model_cases()[sys.argv[1]]\n"
            "launch = time.time() - launched\n"
            "print(json.dumps({'launch_s': launch, **_pipeline_times(case)}))\n")
    done = subprocess.run([sys.executable, "-c", code, label, repr(time.time())], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"bench: the first use of {label} failed: {done.stderr.strip()[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


@benchmark("user-model")
def bench_user_model(quick: bool) -> dict:
    """Users' models from files (:func:`user_model_cases`) through the whole pipeline, first use,
    each in a fresh process (:func:`first_use_times`; goal: a first fixed point and a first OCLF
    solve within 3 s each, compilation included), beside the built-in compass gait
    (:func:`compass_gait_baseline`) measured the same way in this run; ratios are model / compass
    gait (the first OCLF solve's only where both are solved; each ``first_oclf_status`` is
    recorded beside its ``first_oclf_s``)."""
    if not USER_MODELS.exists():       # an installed (not editable) package has no examples/
        return {"user_model": f"not measured: {USER_MODELS} is not there"}
    labels = list(user_model_cases())
    ref = first_use_times(labels[0])
    out = {f"{labels[0]}_{k}": v for k, v in ref.items()}
    for label in labels[1:]:
        times = first_use_times(label)
        out.update({f"{label}_{k}": v for k, v in times.items()})
        out.update({f"{label}_{k}_ratio": v / ref[k] for k, v in times.items()
                    if k in ref and not isinstance(v, (bool, str)) and ref[k] > 0
                    and (k != "first_oclf_s" or times["first_oclf_status"] == ref["first_oclf_status"] == Status.SOLVED.value)})
    return out


def compass_gait_baseline() -> PipelineCase:
    """The built-in compass gait as the user-model benchmark's baseline: its passive cycle on the
    declared slope, and an OCLF that minimises the step time with the hip torque, S of the passive
    cycle's linearisation (:func:`cycle_lyapunov_weight`; the model declares no S).  From the
    slowed-down start the passive step does not halve V, so the torque must act."""
    return PipelineCase("compass_gait", _compass_gait, [0.27, -1.09, -0.38],
                        oclf={"cost": "step_time"}, S_from_cycle=True)


def _compass_gait():
    """The built-in compass gait's declaration, frozen (SymPy imported here: part of its freeze)."""
    from ..symbolic.models import MODELS

    return MODELS["compass_gait"]()


def run_benchmarks(quick: bool = False, only: Sequence[str] | None = None, ab: str | None = None,
                   callgrind: bool = False) -> dict:
    """Every registered benchmark (the experiment modules register theirs when imported), then
    the code generation time and the A/B comparison.

    Parameters
    ----------
    quick : bool
        Smaller sizes.
    only : sequence of str, optional
        Run only these benchmarks (registered names, ``"codegen"``, ``"ab"``).
    ab : str, optional
        A git revision to time this checkout's step map against in the same run, or a saved
        ``stepmap bench --json`` file (:mod:`stepmap.tools.ab`); default
        :data:`~stepmap.tools.ab.AB_BASELINE` where this package is a git checkout, ``"none"``: no A/B.
    callgrind : bool
        Count the A/B's instructions per step under callgrind too.

    Returns
    -------
    dict
        The figures by name.
    """
    from . import ab as abtest
    from .reproduce import load_targets

    load_targets()
    names = [*BENCHMARKS, "codegen", "ab"]
    wanted = names if not only else list(only)
    unknown = [n for n in wanted if n not in names]
    if unknown:
        raise InputError(f"bench --only: unknown benchmark {', '.join(unknown)}; known: {', '.join(names)}")
    out: dict = {}
    for name, b in BENCHMARKS.items():
        if name in wanted:
            out.update(b(quick))
    if "codegen" in wanted:
        out.update(bench_codegen())
    if "ab" in wanted and ab != "none":
        if ab is not None and Path(ab).is_file():
            out.update(abtest.compare_baseline(out, Path(ab)))
        elif ab is None and not abtest.is_checkout():
            out["ab"] = f"not measured: {abtest.package_root()} is not a git checkout"
        else:
            c = abtest.compare_revision(ab or abtest.AB_BASELINE, single=2_000 if quick else 5_000,
                                        rounds=3, callgrind=callgrind)
            out.update(c.figures())
            if "startup" in wanted:
                out.update(compare_startup(ab or abtest.AB_BASELINE, rounds=3 if quick else 5))
    return out
