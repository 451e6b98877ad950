"""The ``stepmap`` command.  Each subcommand is a thin wrapper over a library function.

    stepmap codegen [MODEL] [--model NAME] [--out DIR] [--check]
    stepmap limit-cycle MODEL [--param NAME=VALUE ...] [--state NAME=VALUE ...] [--control ...] [--json]
    stepmap step MODEL --state NAME=VALUE ... --control NAME=VALUE ... [--param ...] [--json]
    stepmap step MODEL --input IN.csv --output OUT.csv [--param ...]
    stepmap oclf MODEL --fixed NAME=VALUE ... --state NAME=VALUE ... [--alpha A] [--S s1,...] [--cost OUTPUT]
                 [--path-max NAME=VALUE ...] [--range NAME=LO,HI ...]
                 [--formulation single|multiple] [--control-switch] [--json]
    stepmap reproduce NAME|all [--quick] [--out DIR] [--seed S] [--workers N] [--scheduler ADDR] [--resume] [--json]
    stepmap reproduce NAME|all --render-only [--out DIR] [--json]
    stepmap bench [--quick] [--json] [--only NAME,...] [--ab REV|FILE.json|none] [--callgrind]
    stepmap animate MODEL [--show cycle|funnel|stepping-stones] ... --out FILE.gif|FILE.mp4
    stepmap plan MODEL --stones FILE.csv --goal X [--surrogate FILE [--classifier FILE]]
                 [--realtime|--converged] [--state NAME=VALUE ...] [--horizon D] [--margin M] [--json]

MODEL is a built-in name, a user's file ``path/to/model.py[:build]`` or a module ``pkg.mod[:build]``
(the function returns the frozen ``stepmap.symbolic`` model; see ``stepmap.load_model``).

A user error (an unknown name, NaN, a wrong count, a value out of range, a missing or unreadable
input file, an output folder that is missing or unwritable, a malformed CSV) exits with code 2 and
one line naming the argument: it is a :class:`~stepmap.errors.InputError`.  Anything else is an
internal error: exit 1 with the traceback and a request to report it.  ``--json`` prints strict
JSON (``null`` for a missing or non-finite number); output files are written atomically.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import traceback
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from ..errors import InputError
from ..models import SOURCE_HELP
from .arguments import UsageError, model_options, name_values

EXIT_USAGE = 2
EXIT_INTERNAL = 1


#: where ``--json`` writes its document while every other print goes to standard error
_JSON_STREAM = None


@contextmanager
def _json_only_on_stdout(enabled: bool):
    """With ``--json``, standard output carries the JSON document alone: whatever else is printed
    on the way (solver banners such as qpOASES's, CasADi's messages, progress) goes to standard
    error, so that ``stepmap ... --json | jq`` always parses."""
    global _JSON_STREAM
    if not enabled:
        yield
        return
    _JSON_STREAM, sys.stdout = sys.stdout, sys.stderr
    try:
        yield
    finally:
        sys.stdout, _JSON_STREAM = _JSON_STREAM, None


def _print(obj, as_json: bool, text: str) -> None:
    if as_json:
        from ..optim.infra.store import dumps

        print(dumps(obj, indent=2), file=_JSON_STREAM or sys.stdout)
    else:
        print(text)


# -- user files ----------------------------------------------------------------------------------
def _output_file(path: Path, what: str) -> Path:
    """``path`` if a file can be written there (its folder exists and is writable, it is not a
    folder); checked before any work so that a failed command leaves nothing behind."""
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise UsageError(f"{what} {path}: is a folder, not a file")
    if not folder.is_dir():
        raise UsageError(f"{what} {path}: the folder {folder} does not exist")
    _check_writable(folder, f"{what} {path}")
    return path


def _check_writable(folder: Path, what: str) -> None:
    """UsageError unless a file can be created in ``folder`` (tried: permissions say nothing to root)."""
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise UsageError(f"{what}: the folder {folder} is not writable ({exc.strerror or exc})") from None


def _output_folder(path: Path, what: str) -> Path:
    """``path`` if it is, or can be created as, a writable folder (nothing is created here)."""
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"{what} {path}: {existing} is a file, not a folder")
    _check_writable(existing, f"{what} {path}")
    return path


@dataclass(frozen=True)
class CsvTable:
    """A CSV file's header (names stripped of whitespace and a UTF-8 BOM) and its rows (cells
    stripped), each row with its line number in the file."""

    path: Path
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    lines: tuple[int, ...]

    def column(self, name: str, default: float | None = None) -> list[float]:
        """The column's values as finite floats (an empty cell takes ``default`` when given);
        UsageError naming the column and the line otherwise."""
        j = self.header.index(name)
        out = []
        for row, line in zip(self.rows, self.lines):
            cell = row[j]
            if cell == "" and default is not None:
                out.append(float(default))
                continue
            try:
                v = float(cell)
            except ValueError:
                raise UsageError(f"--input {self.path}: column {name!r}, line {line}: {cell!r} is not a number") from None
            if not math.isfinite(v):
                raise UsageError(f"--input {self.path}: column {name!r}, line {line}: {cell!r} is not finite")
            out.append(v)
        return out


def read_csv(path: Path, what: str = "--input") -> CsvTable:
    """Read a CSV of numbers with a header; refuses (UsageError naming the file, the column and
    the line) a missing or unreadable file, a folder, an empty or unnamed or duplicate column
    name, and a row whose field count differs from the header's."""
    if path.is_dir():
        raise UsageError(f"{what} {path}: is a folder, not a CSV file")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            records = [(r, line) for r, line in _csv_records(fh) if any(c.strip() for c in r)]
    except FileNotFoundError:
        raise UsageError(f"{what} {path}: no such file") from None
    except UnicodeDecodeError:
        raise UsageError(f"{what} {path}: not UTF-8 text") from None
    except csv.Error as exc:
        raise UsageError(f"{what} {path}: malformed CSV ({exc})") from None
    except OSError as exc:
        raise UsageError(f"{what} {path}: cannot read it ({exc.strerror or exc})") from None
    if not records:
        raise UsageError(f"{what} {path}: empty file (expected a header line)")
    header = tuple(c.strip() for c in records[0][0])
    for j, name in enumerate(header):
        if not name:
            raise UsageError(f"{what} {path}: column {j + 1} of the header has no name")
        if header.index(name) != j:
            raise UsageError(f"{what} {path}: column {name!r} appears twice (columns {header.index(name) + 1} "
                             f"and {j + 1})")
    rows, lines = [], []
    for r, line in records[1:]:
        if len(r) != len(header):
            raise UsageError(f"{what} {path}: line {line} has {len(r)} fields, the header has {len(header)}")
        rows.append(tuple(c.strip() for c in r))
        lines.append(line)
    if not rows:
        raise UsageError(f"{what} {path}: no rows")
    return CsvTable(path, header, tuple(rows), tuple(lines))


def _csv_records(fh):
    reader = csv.reader(fh)
    start = 1
    for record in reader:
        yield record, start
        start = reader.line_num + 1
def _step_map(args):
    """The step map of ``args.model`` (built-in, file or module) with ``--option``s."""
    from ..models import load_model
    from ..optim.core.step_map import step_map

    return step_map(load_model(args.model, **model_options(args.option)))


# -- subcommands ---------------------------------------------------------------------------
def cmd_codegen(args) -> int:
    import time

    from ..optim.core.model import model_names
    from ..symbolic import codegen

    if args.source and args.model:
        raise UsageError("give MODEL or --model, not both")
    if args.source and args.source not in model_names():
        return _codegen_user(args)
    args.model = args.model or args.source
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


def _codegen_user(args) -> int:
    """``stepmap codegen FILE.py[:build] --out DIR [--check]``: one user model."""
    from ..models import declaration, parse_source
    from ..symbolic import codegen

    if not args.out:
        raise UsageError(f"codegen {args.source}: a user model needs --out DIR (the package's generated/ "
                         "holds built-in models only)")
    src = parse_source(args.source)
    model = declaration(src)            # fails (exit 2) before any folder is created
    out = Path(args.out)
    if args.check:
        stale = codegen.check_model(model, out, src.label)
        if stale:
            print(f"{out} is stale for {model.name}: {', '.join(stale)} differ; run `stepmap codegen "
                  f"{args.source} --out {out}`", file=sys.stderr)
            return 1
        print(f"{out}/{model.name}.py is up to date")
        return 0
    w = codegen.generate_model(model, out, src.label)
    print(f"{w.module:28s} {w.formulation_hash[:12]}  {w.seconds:5.2f} s -> {out / (w.module + '.py')}")
    return 0


def cmd_limit_cycle(args) -> int:
    from ..optim.core.limit_cycle import fixed_point

    F = _step_map(args)
    m = F.model
    params = m.parameter_vector(name_values(args.param, "param"))
    state = name_values(args.state, "state")
    controls = name_values(args.control, "control")
    free = m.defaults.free_controls
    if free and set(state) != set(m.state_names):
        raise UsageError(f"{m.name} solves {', '.join(free)} through a given state: give "
                         f"--state {' '.join(n + '=V' for n in m.state_names)}")
    x0 = m.section_point(state, "--state") if state else None
    lc = fixed_point(F, x0, m.control_vector(controls), params, free=free or None)
    data = lc.as_json()
    text = (f"{lc.model}: {lc.status} after {lc.iterations} iterations (residual {lc.residual:.2e})\n"
            f"  state     {lc.state}\n  controls  {lc.controls}\n"
            f"  |multipliers| {[round(abs(v), 6) for v in lc.multipliers]} ({'stable' if lc.stable else 'NOT stable'})\n"
            f"  period    {lc.period:.6g}\n"
            f"  outputs   {lc.outputs}")
    _print(data, args.json, text)
    return 0 if lc.ok else 1


def cmd_step(args) -> int:
    F = _step_map(args)
    m = F.model
    params = name_values(args.param, "param")
    if args.input or args.output:
        if not (args.input and args.output):
            raise UsageError("batch form needs both --input IN.csv and --output OUT.csv")
        if args.state or args.control:
            raise UsageError("give either --state/--control or --input/--output, not both")
        return _step_csv(F, Path(args.input), _output_file(Path(args.output), "--output"), params)
    state = name_values(args.state, "state")
    controls = name_values(args.control, "control")
    r = F(m.section_point(state, "--state"), m.control_vector(controls), m.parameter_vector(params))
    data = {"next_state": r.next_state, "failure": None if r.ok else r.failure.name, "outputs": r.outputs,
            "durations": r.durations}
    text = (f"{m.name}: {r.failure.name}\n  next state {r.next_state}\n  outputs    {r.outputs}")
    _print(data, args.json, text)
    return 0


def _step_csv(F, src: Path, dst: Path, params: dict) -> int:
    import numpy as np

    from ..optim.core.inputs import check_parameters
    from ..optim.infra.store import atomic_file

    m = F.model
    table = read_csv(src)
    cols = set(table.header)
    need = set(m.state_names) | set(m.control_names)
    missing = sorted(need - cols)
    if missing:
        raise UsageError(f"--input {src}: missing columns {missing} (states {m.state_names}, controls {m.control_names})")
    unknown = sorted(cols - need - set(m.parameter_names))
    if unknown:
        raise UsageError(f"--input {src}: unknown columns {unknown}; allowed: states {m.state_names}, "
                         f"controls {m.control_names}, parameters {m.parameter_names}")
    X = np.array([table.column(k) for k in m.state_names]).T
    U = np.array([table.column(k) for k in m.control_names]).T
    base = m.parameter_vector(params)
    P = np.array([table.column(k, default=base[i]) if k in cols else [base[i]] * len(table.rows)
                  for i, k in enumerate(m.parameter_names)]).T
    try:
        check_parameters(m.name, m.parameters, P, rows=[f"line {n}" for n in table.lines])
    except InputError as exc:
        raise UsageError(f"--input {src}: {exc}") from None
    b = F.batch(X, U, P)
    replaced = dst.exists()
    try:
        with atomic_file(dst, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(list(table.header) + [f"next_{n}" for n in m.state_names] + ["failure"] + list(m.output_names))
            for i, r in enumerate(table.rows):
                fail = "" if b.failure[i] == 0 else m.failure(b.failure[i]).name
                w.writerow(list(r) + [repr(float(v)) for v in b.next_state[i]] + [fail]
                           + [repr(float(v)) for v in b.outputs[i]])
    except OSError as exc:
        raise UsageError(f"--output {dst}: cannot write it ({exc.strerror or exc})") from None
    print(f"{len(table.rows)} steps -> {dst} ({int((~b.ok).sum())} failed)" + (" (replaced the previous file)" if replaced else ""))
    return 0


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"--{what}: expected comma-separated numbers, got {text!r}") from None


def cmd_oclf(args) -> int:
    from ..optim.control.oclf import OCLF

    F = _step_map(args)
    m = F.model
    fixed, state = name_values(args.fixed, "fixed"), name_values(args.state, "state")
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
    path_max = name_values(args.path_max, "path-max")
    S = None
    if args.S:
        S = _floats(args.S, "S")
        if len(S) != m.nx:
            raise UsageError(f"--S: give {m.nx} comma-separated entries, one per state {m.state_names}, got {args.S!r}")
    oc = OCLF(m.state_vector(fixed), S=S, alpha=args.alpha, model=F, parameters=name_values(args.param, "param"),
              controls=ranges, path_max=path_max, transcription=args.formulation,
              control_switch=args.control_switch, cost=args.cost)
    sol = oc.solve(m.state_vector(state))
    data = sol.as_json()
    text = (f"{m.name} OCLF: {sol.status} ({sol.solver_status}, {1e3 * sol.seconds:.1f} ms)\n"
            f"  controls   {sol.controls}\n  next state {sol.next_state}\n"
            f"  V {sol.V:.6g} -> V_next {sol.V_next:.6g} (needs <= {(1 - oc.alpha) * sol.V:.6g})\n"
            f"  {sol.cost_name} {sol.cost:.6g}" + (f"\n  {sol.message}" if sol.message else ""))
    _print(data, args.json, text)
    return 0 if sol.ok else 1


def _progress(line: str) -> None:
    """A reproduce run's progress line: standard output (standard error under --json), flushed."""
    print(line, flush=True)


def cmd_reproduce(args) -> int:
    from .reproduce import Context, load_targets, render_target, run_all, run_target

    if args.name == "list":
        for name, t in sorted(load_targets().items()):
            print(f"{name:24s} {t.summary}")
        return 0
    ctx = Context(out=_output_folder(Path(args.out), "--out"), quick=args.quick, seed=args.seed, workers=args.workers,
                  scheduler=args.scheduler, resume=args.resume)
    if args.name == "all":
        jobs = args.jobs if args.jobs is not None else min(2, os.cpu_count() or 1)
        reports = run_all(ctx, render_only=args.render_only, progress=_progress, jobs=jobs)
        data = {n: r.data for n, r in reports.items()}
        text = "\n".join(f"{n}: {r.seconds:.1f} s -> {Path(args.out) / n / 'report.md'}" for n, r in reports.items())
        text += f"\ncombined report: {Path(args.out) / 'README.md'}"
    else:
        r = (render_target(args.name, Context(out=ctx.out / args.name)) if args.render_only
             else run_target(args.name, ctx, _progress))
        data = r.data
        text = f"{r.title}: {r.seconds:.1f} s -> {Path(args.out) / args.name / 'report.md'}"
    _print(data, args.json, text)
    return 0


def cmd_plan(args) -> int:
    """``stepmap plan`` (tools/plan.py): exit 0 when the run reached the goal, 1 when not."""
    from .plan import plan

    report = plan(args.model, args.stones, args.goal, surrogate=args.surrogate, classifier=args.classifier,
                  converged=args.converged, state=name_values(args.state, "state"), horizon=args.horizon,
                  margin=args.margin, derivatives=args.derivatives, clock=args.clock)
    _print(report.data, args.json, report.text)
    return 0 if report.ok else 1


def cmd_bench(args) -> int:
    from .bench import run_benchmarks

    only = [n.strip() for n in args.only.split(",") if n.strip()] if args.only else None
    results = run_benchmarks(quick=args.quick, only=only, ab=args.ab, callgrind=args.callgrind)
    text = "\n".join(f"{k:40s} {v:.6g}" if isinstance(v, (int, float)) else f"{k:40s} {v}" for k, v in results.items())
    _print(results, args.json, text)
    return 0


# -- parser --------------------------------------------------------------------------------
def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="stepmap", description="Step-to-step maps of legged-robot models")
    sub = p.add_subparsers(dest="command", required=True)

    c = sub.add_parser("codegen", help="print the SymPy models as CasADi modules into generated/ (or --out)")
    c.add_argument("source", nargs="?", help="a built-in model or a user's FILE.py[:build] / MODULE[:build] "
                                             "(needs --out)")
    c.add_argument("--model", help="only this built-in model (all its variants)")
    c.add_argument("--check", action="store_true", help="exit 1 if the output differs from a fresh generation")
    c.add_argument("--out", help="output folder (default: the package's generated/)")
    c.set_defaults(func=cmd_codegen)

    def model_args(q):
        q.add_argument("model", help=SOURCE_HELP)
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
    o.add_argument("model", help=SOURCE_HELP)
    o.add_argument("--fixed", nargs="+", required=True, metavar="NAME=VALUE", help="the fixed point x*")
    o.add_argument("--state", nargs="+", required=True, metavar="NAME=VALUE", help="the start state x_k")
    o.add_argument("--alpha", type=float, default=0.9, help="decay rate, 0 < alpha <= 1 (default 0.9)")
    o.add_argument("--S", help="diagonal of S, one comma-separated entry per state (default: the model's declared S)")
    o.add_argument("--cost", help="the output minimised (default: the model's declared cost)")
    o.add_argument("--path-max", nargs="*", metavar="NAME=VALUE",
                   help="upper bounds on tracked path outputs (default: the model's declared ones)")
    o.add_argument("--range", nargs="*", metavar="NAME=LO,HI", help="control ranges (default: the model's declared ones)")
    o.add_argument("--formulation", choices=("single", "multiple"), default="single",
                   help="single shooting on the exact map (default) or multiple shooting")
    o.add_argument("--control-switch", action="store_true",
                   help="the model's declared control switch (ModelBuilder.control_switch: controls held at 0 "
                        "above or below the fixed point's measure, thesis Fig. 19)")
    o.add_argument("--param", nargs="*", metavar="NAME=VALUE", help="model parameters")
    o.add_argument("--option", nargs="*", metavar="NAME=VALUE", help="model options, e.g. switch=ldot")
    o.add_argument("--json", action="store_true", help="print JSON")
    o.set_defaults(func=cmd_oclf)

    r = sub.add_parser("reproduce", help="run a thesis experiment (NAME, 'all' or 'list')")
    r.add_argument("name", help="a target of `stepmap reproduce list`, 'all' (every target, and a combined "
                                "README.md) or 'list' (print the targets)")
    r.add_argument("--quick", action="store_true", help="small sizes (under a minute each)")
    r.add_argument("--out", default="reproduce-out", help="output folder (default reproduce-out)")
    r.add_argument("--seed", type=int, default=0, help="seed of every random draw of the run (default 0)")
    r.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    r.add_argument("--scheduler", help="dask.distributed scheduler address (default: local processes)")
    r.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    r.add_argument("--jobs", type=int, help="with 'all': targets computed at once (default: 2, or 1 on one core)")
    r.add_argument("--json", action="store_true", help="print the results as JSON")
    r.add_argument("--render-only", action="store_true",
                   help="render the report again from the data.json a run saved in --out (no computing)")
    r.set_defaults(func=cmd_reproduce)

    b = sub.add_parser("bench", help="time the step map, fixed points and codegen against scipy")
    b.add_argument("--quick", action="store_true", help="fewer repetitions (seconds instead of minutes)")
    b.add_argument("--json", action="store_true", help="print the timings as JSON")
    b.add_argument("--only", metavar="NAME,...", help="only these benchmarks (e.g. hopper,startup,ab)")
    b.add_argument("--ab", metavar="REV|FILE.json",
                   help="time the step map against this git revision in the same run (default 46ce775 in a git "
                        "checkout), or compare with a saved `stepmap bench --json` file; 'none' for no A/B")
    b.add_argument("--callgrind", action="store_true",
                   help="also count the A/B's instructions per step with valgrind (repeatable under load)")
    b.set_defaults(func=cmd_bench)

    from .animate import add_parser as add_animate   # stepmap animate (tools/animate.py)
    add_animate(sub)
    from .plan import add_parser as add_plan         # stepmap plan (tools/plan.py)
    add_plan(sub).set_defaults(func=cmd_plan)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command: 0 on success, 2 and one line for a user error (:class:`InputError`), 1
    with the traceback for anything else (a bug to report)."""
    args = parser().parse_args(argv)
    try:
        with _json_only_on_stdout(bool(getattr(args, "json", False))):
            return args.func(args)
    except InputError as exc:
        print(f"stepmap {args.command}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:        # the reader went away (`stepmap reproduce list | head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception:  # noqa: BLE001 -- the boundary: show the traceback, say it is our fault
        traceback.print_exc()
        print(f"stepmap {args.command}: internal error (not a problem with your input); please report it "
              "with the traceback above", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


__all__ = ["main", "parser"]
