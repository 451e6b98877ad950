"""The ``stepmap`` command.  Each subcommand is a thin wrapper over a library function.

    stepmap codegen [--model NAME] [--check]
    stepmap limit-cycle MODEL [--param NAME=VALUE ...] [--state NAME=VALUE ...] [--control ...] [--json]
    stepmap step MODEL --state NAME=VALUE ... --control NAME=VALUE ... [--param ...] [--json]
    stepmap step MODEL --input IN.csv --output OUT.csv [--param ...]
    stepmap oclf MODEL --fixed NAME=VALUE ... --state NAME=VALUE ... [--alpha A] [--S s1,s2] [--max-force F]
                 [--range NAME=LO,HI ...] [--formulation single|multiple] [--energy-switch] [--json]
    stepmap reproduce NAME|all [--quick] [--out DIR] [--seed S] [--workers N] [--scheduler ADDR] [--resume] [--json]
    stepmap bench [--quick] [--json]
    stepmap animate MODEL [--show cycle|funnel|stepping-stones] ... --out FILE.gif|FILE.mp4

Bad usage (unknown names, NaN, wrong counts) exits with code 2 and a message naming the argument.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

EXIT_USAGE = 2


class UsageError(Exception):
    pass


def _pairs(items: Sequence[str] | None, what: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items or ():
        if "=" not in item:
            raise UsageError(f"--{what} expects NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise UsageError(f"--{what} {name}: {value!r} is not a number") from None
    return out


def _options(items: Sequence[str] | None) -> dict[str, str]:
    out = {}
    for item in items or ():
        if "=" not in item:
            raise UsageError(f"--option expects NAME=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k] = v
    return out


def _print(obj, as_json: bool, text: str) -> None:
    if as_json:
        from ..optim.infra.store import jsonable

        print(json.dumps(obj, indent=2, default=jsonable, allow_nan=True))
    else:
        print(text)


# -- subcommands ---------------------------------------------------------------------------
def cmd_codegen(args) -> int:
    import time

    from ..symbolic import codegen

    out = Path(args.out) if args.out else Path(__file__).resolve().parent.parent / "generated"
    if args.check:
        stale = codegen.check(out)
        if stale:
            print(f"generated/ is stale: {', '.join(stale)} differ; run `stepmap codegen`", file=sys.stderr)
            for name in stale[:3]:
                print(codegen.diff_text(out, name)[:4000], file=sys.stderr)
            return 1
        print("generated/ is up to date")
        return 0
    t0 = time.perf_counter()
    written = codegen.generate(out, only=args.model)
    for w in written:
        print(f"{w.module:28s} {w.formulation_hash[:12]}  {w.seconds:5.2f} s")
    print(f"wrote {len(written)} modules to {out} in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_limit_cycle(args) -> int:
    from ..optim.core.limit_cycle import fixed_point, hopper_fixed_point
    from ..optim.core.step_map import step_map

    F = step_map(args.model, **_options(args.option))
    m = F.model
    params = m.parameter_vector(_pairs(args.param, "param"))
    state = _pairs(args.state, "state")
    controls = _pairs(args.control, "control")
    if args.model in ("hopper", "hopper_nondim"):
        if set(state) != set(m.state_names):
            raise UsageError(f"{args.model}: give the apex state with --state {' '.join(n + '=V' for n in m.state_names)}")
        lc = hopper_fixed_point(state["xdot"], state["y"], params, theta_guess=controls.get("theta"), model=F)
    else:
        x0 = m.state_vector(state) if state else None
        lc = fixed_point(F, x0, m.control_vector(controls), params)
    data = lc.as_json()
    text = (f"{lc.model}: {lc.status} after {lc.iterations} iterations (residual {lc.residual:.2e})\n"
            f"  state     {lc.state}\n  controls  {lc.controls}\n"
            f"  |multipliers| {[round(abs(v), 6) for v in lc.multipliers]}\n  period    {lc.period:.6g}\n"
            f"  outputs   {lc.outputs}")
    _print(data, args.json, text)
    return 0 if lc.converged else 1


def cmd_step(args) -> int:
    from ..optim.core.step_map import step_map

    F = step_map(args.model, **_options(args.option))
    m = F.model
    params = _pairs(args.param, "param")
    if args.input or args.output:
        if not (args.input and args.output):
            raise UsageError("batch form needs both --input IN.csv and --output OUT.csv")
        if args.state or args.control:
            raise UsageError("give either --state/--control or --input/--output, not both")
        return _step_csv(F, Path(args.input), Path(args.output), params)
    state = _pairs(args.state, "state")
    controls = _pairs(args.control, "control")
    r = F(m.state_vector(state), m.control_vector(controls), m.parameter_vector(params))
    data = {"next_state": r.next_state, "failure": None if r.ok else r.failure.name, "outputs": r.outputs,
            "durations": r.durations}
    text = (f"{m.name}: {r.failure.name}\n  next state {r.next_state}\n  outputs    {r.outputs}")
    _print(data, args.json, text)
    return 0


def _step_csv(F, src: Path, dst: Path, params: dict) -> int:
    import csv

    import numpy as np

    m = F.model
    with src.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise UsageError(f"--input {src}: no rows")
    cols = set(rows[0])
    need = set(m.state_names) | set(m.control_names)
    missing = sorted(need - cols)
    if missing:
        raise UsageError(f"--input {src}: missing columns {missing} (states {m.state_names}, controls {m.control_names})")
    unknown = sorted(cols - need - set(m.parameter_names))
    if unknown:
        raise UsageError(f"--input {src}: unknown columns {unknown}; allowed: states {m.state_names}, "
                         f"controls {m.control_names}, parameters {m.parameter_names}")

    def num(row, k):
        try:
            return float(row[k])
        except ValueError:
            raise UsageError(f"--input {src}: column {k} value {row[k]!r} is not a number") from None

    X = np.array([[num(r, k) for k in m.state_names] for r in rows])
    U = np.array([[num(r, k) for k in m.control_names] for r in rows])
    base = m.parameter_vector(params)
    P = np.array([[num(r, k) if k in r and r[k] != "" else base[i] for i, k in enumerate(m.parameter_names)]
                  for r in rows])
    b = F.batch(X, U, P)
    from ..failures import Failure

    with dst.open("w", newline="") as fh:
        w = csv.writer(fh)
        header = list(rows[0]) + [f"next_{n}" for n in m.state_names] + ["failure"] + list(m.output_names)
        w.writerow(header)
        for i, r in enumerate(rows):
            fail = "" if b.failure[i] == 0 else Failure(int(b.failure[i])).name
            w.writerow(list(r.values()) + [repr(float(v)) for v in b.next_state[i]] + [fail]
                       + [repr(float(v)) for v in b.outputs[i]])
    print(f"{len(rows)} steps -> {dst} ({int((~b.ok).sum())} failed)")
    return 0


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"--{what}: expected comma-separated numbers, got {text!r}") from None


def cmd_oclf(args) -> int:
    from ..optim.control.oclf import OCLF, OCLFBounds
    from ..optim.core.step_map import step_map

    F = step_map(args.model, **_options(args.option))
    m = F.model
    fixed, state = _pairs(args.fixed, "fixed"), _pairs(args.state, "state")
    for what, d in (("fixed", fixed), ("state", state)):
        if set(d) != set(m.state_names):
            raise UsageError(f"--{what}: give {' '.join(n + '=V' for n in m.state_names)}")
    ranges = {}
    for item in args.range or ():
        if "=" not in item:
            raise UsageError(f"--range expects NAME=LO,HI, got {item!r}")
        name, text = item.split("=", 1)
        lo_hi = _floats(text, "range")
        if len(lo_hi) != 2:
            raise UsageError(f"--range {name}: expected LO,HI, got {text!r}")
        ranges[name] = tuple(lo_hi)
    path_max = {}
    if args.max_force is not None:
        if "F_max" not in m.output_names:
            raise UsageError(f"--max-force: {m.name} has no leg-force output F_max")
        path_max["F_max"] = args.max_force
    S = _floats(args.S, "S") if args.S else (1.0, 1 / 0.09)
    oc = OCLF(m.state_vector(fixed), S=S, alpha=args.alpha, model=F, parameters=_pairs(args.param, "param"),
              bounds=OCLFBounds.default(m, controls=ranges, path_max=path_max), formulation=args.formulation,
              energy_switch=args.energy_switch)
    sol = oc.solve(m.state_vector(state))
    data = sol.as_json()
    text = (f"{m.name} OCLF: {sol.status} ({sol.solver_status}, {sol.solve_ms:.1f} ms)\n"
            f"  controls   {sol.controls}\n  next state {sol.next_state}\n"
            f"  V {sol.V:.6g} -> V_next {sol.V_next:.6g} (needs <= {(1 - oc.alpha) * sol.V:.6g})\n"
            f"  mcot {sol.mcot:.6g}" + (f"\n  {sol.message}" if sol.message else ""))
    _print(data, args.json, text)
    return 0 if sol.ok else 1


def cmd_reproduce(args) -> int:
    from .reproduce import Context, load_targets, run_all, run_target

    if args.name == "list":
        for name, t in sorted(load_targets().items()):
            print(f"{name:24s} {t.summary}")
        return 0
    ctx = Context(out=Path(args.out), quick=args.quick, seed=args.seed, workers=args.workers,
                  scheduler=args.scheduler, resume=args.resume)
    if args.name == "all":
        reports = run_all(ctx)
        data = {n: r.data for n, r in reports.items()}
        text = "\n".join(f"{n}: {r.seconds:.1f} s -> {Path(args.out) / n / 'report.md'}" for n, r in reports.items())
        text += f"\ncombined report: {Path(args.out) / 'README.md'}"
    else:
        r = run_target(args.name, ctx)
        data = r.data
        text = f"{r.title}: {r.seconds:.1f} s -> {Path(args.out) / args.name / 'report.md'}"
    _print(data, args.json, text)
    return 0


def cmd_bench(args) -> int:
    from .bench import run_benchmarks

    results = run_benchmarks(quick=args.quick)
    text = "\n".join(f"{k:40s} {v:.6g}" if isinstance(v, (int, float)) else f"{k:40s} {v}" for k, v in results.items())
    _print(results, args.json, text)
    return 0


# -- parser --------------------------------------------------------------------------------
def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="stepmap", description="Step-to-step maps of legged-robot models")
    sub = p.add_subparsers(dest="command", required=True)

    c = sub.add_parser("codegen", help="print the SymPy models as CasADi modules into generated/")
    c.add_argument("--model", help="only this model (all its variants)")
    c.add_argument("--check", action="store_true", help="exit 1 if generated/ differs from a fresh generation")
    c.add_argument("--out", help="output folder (default: the package's generated/)")
    c.set_defaults(func=cmd_codegen)

    def model_args(q):
        q.add_argument("model", help="compass_gait, simplest_walker, kuo_walker, hopper, hopper_nondim")
        q.add_argument("--param", nargs="*", metavar="NAME=VALUE", help="model parameters")
        q.add_argument("--state", nargs="*", metavar="NAME=VALUE", help="section state")
        q.add_argument("--control", nargs="*", metavar="NAME=VALUE", help="step controls")
        q.add_argument("--option", nargs="*", metavar="NAME=VALUE", help="model options, e.g. switch=ldot")
        q.add_argument("--json", action="store_true", help="print JSON")

    lc = sub.add_parser("limit-cycle", help="period-one fixed point and Floquet multipliers")
    model_args(lc)
    lc.set_defaults(func=cmd_limit_cycle)

    st = sub.add_parser("step", help="one step of the exact step map (or a CSV of steps)")
    model_args(st)
    st.add_argument("--input", help="CSV with state, control (and parameter) columns, one step per row")
    st.add_argument("--output", help="CSV to write: the input plus next_<state>, failure and the outputs")
    st.set_defaults(func=cmd_step)

    o = sub.add_parser("oclf", help="OCLF trajectory optimisation of one step (thesis eqs 4.6-4.8)")
    o.add_argument("model", help="hopper (any generated model with a section state)")
    o.add_argument("--fixed", nargs="+", required=True, metavar="NAME=VALUE", help="the fixed point x*")
    o.add_argument("--state", nargs="+", required=True, metavar="NAME=VALUE", help="the start state x_k")
    o.add_argument("--alpha", type=float, default=0.9, help="decay rate, 0 < alpha <= 1 (default 0.9)")
    o.add_argument("--S", help="diagonal of S, comma-separated (default 1,11.1111 = diag(1, 1/0.3^2))")
    o.add_argument("--max-force", type=float, help="upper bound on the leg force along the step (N)")
    o.add_argument("--range", nargs="*", metavar="NAME=LO,HI", help="control ranges, e.g. theta=0,0.6 Pb=0,3000")
    o.add_argument("--formulation", choices=("single", "multiple"), default="single",
                   help="single shooting on the exact map (default) or multiple shooting")
    o.add_argument("--energy-switch", action="store_true",
                   help="Pb only above the fixed point's total energy, Pt only below (thesis Fig. 19)")
    o.add_argument("--param", nargs="*", metavar="NAME=VALUE", help="model parameters")
    o.add_argument("--option", nargs="*", metavar="NAME=VALUE", help="model options, e.g. switch=ldot")
    o.add_argument("--json", action="store_true", help="print JSON")
    o.set_defaults(func=cmd_oclf)

    r = sub.add_parser("reproduce", help="run a thesis experiment (NAME, 'all' or 'list')")
    r.add_argument("name")
    r.add_argument("--quick", action="store_true", help="small sizes (under a minute each)")
    r.add_argument("--out", default="reproduce-out", help="output folder (default reproduce-out)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    r.add_argument("--scheduler", help="dask.distributed scheduler address (default: local processes)")
    r.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    r.add_argument("--json", action="store_true", help="print the results as JSON")
    r.set_defaults(func=cmd_reproduce)

    b = sub.add_parser("bench", help="time the step map, fixed points and codegen against scipy")
    b.add_argument("--quick", action="store_true")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=cmd_bench)

    from .animate import add_parser as add_animate   # stepmap animate (tools/animate.py)
    add_animate(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except (UsageError, ValueError) as exc:
        print(f"stepmap {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


__all__ = ["main", "parser"]
