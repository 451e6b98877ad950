"""The ``stepmap`` command.  Each subcommand is a thin wrapper over a library function.

    stepmap codegen [MODEL] [--model NAME] [--out DIR] [--check]
    stepmap limit-cycle MODEL [--param NAME=VALUE ...] [--state NAME=VALUE ...] [--control ...] [--free NAME ...] [--json]
    stepmap step MODEL --state NAME=VALUE ... --control NAME=VALUE ... [--param ...] [--json]
    stepmap step MODEL --input IN.csv --output OUT.csv [--param ...]
    stepmap oclf MODEL --fixed NAME=VALUE ... --state NAME=VALUE ... [--alpha A] [--S s1,...] [--cost OUTPUT]
                 [--path-max NAME=VALUE ...] [--range NAME=LO,HI ...]
                 [--formulation single|multiple] [--control-switch] [--ipopt NAME=VALUE ...] [--json]
    stepmap check MODEL [--samples N] [--seed S] [--tol T] [--spread W] [--param ...] [--json]
    stepmap reproduce NAME|all [--quick] [--out DIR] [--seed S] [--workers N] [--scheduler ADDR] [--resume] [--json]
    stepmap reproduce NAME|all --render-only [--out DIR] [--json]
    stepmap bench [--quick] [--json] [--only NAME,...] [--ab REV|FILE.json|none] [--callgrind]
    stepmap animate MODEL [--show cycle|funnel|stepping-stones] ... --out FILE.gif|FILE.mp4
    stepmap plan MODEL --stones FILE.csv --goal X [--surrogate FILE [--classifier FILE]]
                 [--realtime|--converged] [--state NAME=VALUE ...] [--horizon D] [--margin M] [--json]

MODEL is a built-in name, a user's file ``path/to/model.py[:build]`` or a module ``pkg.mod[:build]``
(the function returns the frozen ``stepmap.symbolic`` model; see ``stepmap.load_model``).

A user error (an unknown name, NaN, a wrong count, a value out of range, a name given twice, a
missing or unreadable input file, an output folder that is missing or unwritable, a malformed CSV)
exits with code 2 and one line naming the argument: it is a :class:`~stepmap.errors.InputError`.
So does the environment's fault (a full disk, a read-only or forbidden folder, a compile cache
another user could write to: :func:`~stepmap.errors.environment_error`, naming the path).  Ctrl-C
exits 130 and SIGTERM 143, with one line and the worker processes ended.  Anything else is an
internal error: exit 1 with the traceback and a request to report it.  ``--json`` prints strict
JSON (``null`` for a missing or non-finite number); output files are written atomically.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import signal
import sys
import threading
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

from ..errors import InputError
from ..models import SOURCE_HELP
from .arguments import (UsageError, assignments, model_options, model_step_map, name_values, non_negative,
                        notice_if_slow, typed_values)

EXIT_USAGE = 2
EXIT_INTERNAL = 1
EXIT_INTERRUPTED = 130       # 128 + SIGINT, as a shell reports Ctrl-C
EXIT_TERMINATED = 143        # 128 + SIGTERM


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


#: rows of an input CSV read, stepped and written at a time (memory does not grow with the file)
CSV_BATCH_ROWS = 16384


@dataclass(frozen=True)
class CsvBatch:
    """Consecutive rows of a CSV file (cells stripped), each with its line number in the file."""

    path: Path
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    lines: tuple[int, ...]

    def column(self, name: str, default: float | None = None) -> list[float]:
        """The column's values as finite floats (an empty cell takes ``default`` when given);
        UsageError naming the column and the line otherwise."""
        j = self.header.index(name)
        try:                                         # the common case at C speed: every cell a finite number
            out = list(map(float, [row[j] for row in self.rows]))
            if all(map(math.isfinite, out)):
                return out
        except ValueError:
            pass
        out = []                                     # an empty cell with a default, or the line to name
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


@dataclass(frozen=True)
class CsvInput:
    """A CSV file of numbers with a header (names stripped of whitespace and a UTF-8 BOM), read
    in :class:`CsvBatch` es (:meth:`batches`) while it is open (:func:`open_csv`)."""

    path: Path
    header: tuple[str, ...]
    records: Iterator[tuple[list[str], int]] = field(repr=False)
    what: str = "--input"

    def batches(self, size: int = CSV_BATCH_ROWS) -> Iterator[CsvBatch]:
        """The rows, ``size`` at a time (blank lines skipped); UsageError naming the line whose
        field count differs from the header's, and for a file without rows."""
        rows, lines, n, width = [], [], 0, len(self.header)
        for r, line in self.records:
            if len(r) != width:
                raise UsageError(f"{self.what} {self.path}: line {line} has {len(r)} fields, the header has "
                                 f"{width}")
            rows.append(tuple(map(str.strip, r)))
            lines.append(line)
            if len(rows) == size:
                yield CsvBatch(self.path, self.header, tuple(rows), tuple(lines))
                n += len(rows)
                rows, lines = [], []
        if rows:
            yield CsvBatch(self.path, self.header, tuple(rows), tuple(lines))
        elif n == 0:
            raise UsageError(f"{self.what} {self.path}: no rows")


@contextmanager
def open_csv(path: Path, what: str = "--input") -> Iterator[CsvInput]:
    """Open a CSV of numbers with a header for reading row by row; refuses (UsageError naming the
    file, the column and the line) a missing or unreadable file, a folder, an empty or unnamed or
    duplicate column name, a malformed or non-UTF-8 line wherever it is, and a row whose field
    count differs from the header's."""
    if path.is_dir():
        raise UsageError(f"{what} {path}: is a folder, not a CSV file")
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            records = (rec for rec in _csv_records(fh) if "".join(rec[0]).strip())   # blank lines skipped
            first = next(records, None)
            if first is None:
                raise UsageError(f"{what} {path}: empty file (expected a header line)")
            header = tuple(c.strip() for c in first[0])
            for j, name in enumerate(header):
                if not name:
                    raise UsageError(f"{what} {path}: column {j + 1} of the header has no name")
                if header.index(name) != j:
                    raise UsageError(f"{what} {path}: column {name!r} appears twice (columns "
                                     f"{header.index(name) + 1} and {j + 1})")
            yield CsvInput(path, header, records, what)
    except UnicodeDecodeError:
        raise UsageError(f"{what} {path}: not UTF-8 text") from None
    except csv.Error as exc:
        raise UsageError(f"{what} {path}: malformed CSV ({exc})") from None
    except OSError as exc:
        if exc.filename not in (None, str(path)):     # another file (the output): not a reading error
            raise
        if isinstance(exc, FileNotFoundError):
            raise UsageError(f"{what} {path}: no such file") from None
        raise UsageError(f"{what} {path}: cannot read it ({exc.strerror or exc})") from None


def _csv_records(fh):
    reader = csv.reader(fh)
    start = 1
    for record in reader:
        yield record, start
        start = reader.line_num + 1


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
    with notice_if_slow(f"stepmap codegen: building the model {args.source}"):
        model = declaration(src)        # fails (exit 2) before any folder is created
    out = Path(args.out)
    if args.check:
        stale = codegen.stale_modules(model, out, src.label)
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

    F = model_step_map(args)
    m = F.model
    params = m.parameter_vector(name_values(args.param, "param"))
    state = name_values(args.state, "state")
    controls = name_values(args.control, "control")
    # --free NAME ...: those controls, the state held; --free (or --free state): the state
    free = m.defaults.free_controls if args.free is None else tuple(n for n in args.free if n != "state")
    if free and set(state) != set(m.state_names):
        raise UsageError(f"{m.name} solves {', '.join(free)} through a given state: give "
                         f"--state {' '.join(n + '=V' for n in m.state_names)} (or --free state to solve the state)")
    x0 = m.section_point(state, "--state") if state else None
    lc = fixed_point(F, x0, m.control_vector(controls), params, free=free)
    _print(lc.as_json(), args.json, _cycle_text(lc))
    return 0 if lc.ok else 1


def _cycle_text(lc) -> str:
    """A limit cycle as text: the status and, unless solved, its reason first; stability only for
    a solved cycle."""
    moduli = ", ".join(f"{abs(v):.6g}" for v in lc.multipliers)
    lines = [f"{lc.model}: {lc.status} after {lc.iterations} iterations (residual {lc.residual:.2e})"]
    if not lc.ok:
        lines.append(f"  reason    {lc.message or lc.failure.name}")
    lines += [f"  state     {_numbers(lc.state)}", f"  controls  {_numbers(lc.controls)}",
              f"  |multipliers| [{moduli}] " + ("(stable)" if lc.stable else "(NOT stable)" if lc.stable is False
                                                else "(no cycle: stability not assessed)"),
              f"  period    {lc.period:.6g}", f"  outputs   {_numbers(lc.outputs)}"]
    return "\n".join(lines)


def _numbers(values: dict) -> str:
    """``{name: value}`` with plain numbers (not ``np.float64(...)``)."""
    return "{" + ", ".join(f"{k}: {float(v):.10g}" for k, v in values.items()) + "}"


def cmd_step(args) -> int:
    F = model_step_map(args)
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
    """Step every row of the CSV ``src`` into ``dst``, :data:`CSV_BATCH_ROWS` rows at a time
    (memory constant in the number of rows); ``dst`` appears whole (atomically) or not at all."""
    from ..files import atomic_file

    m = F.model
    base = m.parameter_vector(params)
    replaced = dst.exists()
    n = failed = 0
    with open_csv(src) as table, atomic_file(dst, "w", newline="") as fh:
        cols = set(table.header)
        need = set(m.state_names) | set(m.control_names)
        missing = sorted(need - cols)
        if missing:
            raise UsageError(f"--input {src}: missing columns {missing} (states {m.state_names}, controls "
                             f"{m.control_names})")
        unknown = sorted(cols - need - set(m.parameter_names))
        if unknown:
            raise UsageError(f"--input {src}: unknown columns {unknown}; allowed: states {m.state_names}, "
                             f"controls {m.control_names}, parameters {m.parameter_names}")
        w = csv.writer(fh)
        w.writerow(list(table.header) + [f"next_{name}" for name in m.state_names] + ["failure"]
                   + list(m.output_names))
        names = {0: ""}                                  # failure code -> its name in the file
        for batch in table.batches():
            b = F.batch(*_batch_inputs(m, batch, base))
            for code in set(b.failure.tolist()) - names.keys():
                names[code] = m.failure(code).name
            w.writerows([*r, *map(repr, x), names[code], *map(repr, y)]   # repr: the shortest exact text
                        for r, x, code, y in zip(batch.rows, b.next_state.tolist(), b.failure.tolist(),
                                                 b.outputs.tolist()))
            n += len(batch.rows)
            failed += int((~b.ok).sum())
    print(f"{n} steps -> {dst} ({failed} failed)" + (" (replaced the previous file)" if replaced else ""))
    return 0


def _batch_inputs(m, batch: CsvBatch, base):
    """The (X, U, P) arrays of a CSV batch: parameters from their columns where given (an empty
    cell takes ``base``, the defaults overridden by ``--param``), range-checked per line."""
    import numpy as np

    from ..optim.core.inputs import check_controls, check_parameters

    cols = set(batch.header)
    X = np.array([batch.column(k) for k in m.state_names]).T
    U = np.array([batch.column(k) for k in m.control_names]).T
    P = np.array([batch.column(k, default=base[i]) if k in cols else [base[i]] * len(batch.rows)
                  for i, k in enumerate(m.parameter_names)]).T
    lines = [f"line {n}" for n in batch.lines]
    try:
        check_controls(m.name, m.controls, U, rows=lines)
        check_parameters(m.name, m.parameters, P, rows=lines)
    except InputError as exc:
        raise UsageError(f"--input {batch.path}: {exc}") from None
    return X, U, P


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"--{what}: expected comma-separated numbers, got {text!r}") from None


def cmd_oclf(args) -> int:
    from ..optim.control.oclf import OCLF
    from ..optim.core.ipopt import check_ipopt_options

    F = model_step_map(args)
    m = F.model
    fixed, state = name_values(args.fixed, "fixed"), name_values(args.state, "state")
    for what, d in (("fixed", fixed), ("state", state)):
        if set(d) != set(m.state_names):
            raise UsageError(f"--{what}: give {' '.join(n + '=V' for n in m.state_names)}")
    ranges = {}
    for name, text in assignments(args.range, "range", "NAME=LO,HI").items():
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
    ipopt = typed_values(args.ipopt, "ipopt")
    check_ipopt_options(ipopt, "--ipopt")
    oc = OCLF(m.state_vector(fixed), S=S, alpha=args.alpha, model=F, parameters=name_values(args.param, "param"),
              controls=ranges, path_max=path_max, transcription=args.formulation,
              control_switch=args.control_switch, cost=args.cost, ipopt=ipopt)
    sol = oc.solve(m.state_vector(state))
    lines = [f"{m.name} OCLF: {sol.status} ({sol.solver_status}, {1e3 * sol.seconds:.1f} ms)"]
    if sol.message:
        lines.append(f"  reason     {sol.message}" if not sol.ok else f"  {sol.message}")
    lines += [f"  controls   {_numbers(sol.controls)}", f"  next state {_numbers(sol.next_state)}",
              f"  V {sol.V:.6g} -> V_next {sol.V_next:.6g} (needs <= {(1 - oc.alpha) * sol.V:.6g})",
              f"  cost       {sol.cost_name} = {sol.cost:.6g}"]
    _print(sol.as_json(), args.json, "\n".join(lines))
    return 0 if sol.ok else 1


def cmd_check(args) -> int:
    """``stepmap check MODEL``: the generated step map against an independent simulation of the
    declaration (:func:`stepmap.check.check_model`); exit 1 when they disagree."""
    from ..check import check_model

    report = check_model(args.model, samples=args.samples, seed=args.seed, parameters=name_values(args.param, "param"),
                         tol=args.tol, spread=args.spread, **model_options(args.option))
    _print(report.as_json(), args.json, report.summary())
    return 0 if report.ok else 1


def _progress(line: str) -> None:
    """A reproduce run's progress line: standard output (standard error under --json), flushed."""
    print(line, flush=True)


def cmd_reproduce(args) -> int:
    from .reproduce import Context, load_targets, render_target, run_all, run_target

    if args.name == "list":
        for name, t in sorted(load_targets().items()):
            print(f"{name:24s} {t.summary}")
        return 0
    ctx = Context(out=_output_folder(Path(args.out), "--out"), quick=args.quick, seed=non_negative("--seed", args.seed),
                  workers=args.workers,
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
    lc.add_argument("--free", nargs="*", metavar="NAME",
                    help="controls the fixed point solves for, the --state held (default: the model's declared ones); "
                         "--free alone or --free state solves the state")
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
    o.add_argument("--ipopt", nargs="*", metavar="NAME=VALUE",
                   help="IPOPT options on top of the OCLF's, named without 'ipopt.' (e.g. max_iter=50 "
                        "max_wall_time=20); values read as int, float or string; an option IPOPT refuses exits 2")
    o.add_argument("--param", nargs="*", metavar="NAME=VALUE", help="model parameters")
    o.add_argument("--option", nargs="*", metavar="NAME=VALUE", help="model options, e.g. switch=ldot")
    o.add_argument("--json", action="store_true", help="print JSON")
    o.set_defaults(func=cmd_oclf)

    k = sub.add_parser("check", help="the generated step map against an independent scipy simulation of the "
                                     "declaration, at sampled states and controls")
    k.add_argument("model", help=SOURCE_HELP)
    k.add_argument("--samples", type=int, default=20, help="states and controls sampled (default 20)")
    k.add_argument("--seed", type=int, default=0, help="seed of the sampling (default 0)")
    k.add_argument("--tol", type=float, default=1e-6,
                   help="relative tolerance of next states, durations and outputs (default 1e-6)")
    k.add_argument("--spread", type=float, default=0.2,
                   help="half-width of the sampling box around each guess, relative to its size (default 0.2)")
    k.add_argument("--param", nargs="*", metavar="NAME=VALUE", help="model parameters")
    k.add_argument("--option", nargs="*", metavar="NAME=VALUE", help="model options, e.g. switch=ldot")
    k.add_argument("--json", action="store_true", help="print JSON")
    k.set_defaults(func=cmd_check)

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

    from .animate import add_animate_parser as add_animate  # stepmap animate (tools/animate.py)
    add_animate(sub)
    from .plan import add_plan_parser as add_plan        # stepmap plan (tools/plan.py)
    add_plan(sub).set_defaults(func=cmd_plan)
    return p


class Terminated(BaseException):
    """SIGTERM arrived: raised in the main thread so that the command unwinds as on Ctrl-C (its
    worker processes ended, finished chunks kept)."""


#: set when SIGTERM arrived during the command (its exception may surface as another one)
_terminated = threading.Event()


@contextmanager
def _sigterm_unwinds():
    """While a command runs, SIGTERM ends the local worker processes at once and raises
    :class:`Terminated` in the main thread (where Python delivers signals), so that the command
    unwinds as on Ctrl-C; the previous handler is restored after.  The workers are ended in the
    handler itself because Python ignores an exception raised where it cannot propagate (a
    weak-reference callback): the command then ends on the broken pool instead, and
    :func:`main` still reports SIGTERM."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminated(signum, frame):
        _terminated.set()
        # a command that started workers has imported multiprocessing (importing it for every
        # command cost a warm `stepmap step` tens of milliseconds)
        multiprocessing = sys.modules.get("multiprocessing")
        for child in multiprocessing.active_children() if multiprocessing is not None else ():
            child.terminate()
        raise Terminated()

    _terminated.clear()
    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command: 0 on success; 2 and one line for a user error (:class:`InputError`) or
    the environment's (:func:`~stepmap.errors.environment_error`: a full disk, a read-only or
    forbidden folder); 130 on Ctrl-C and 143 on SIGTERM, one line each (finished chunks kept);
    1 with the traceback for anything else (a bug to report)."""
    from ..errors import environment_error

    args = parser().parse_args(argv)
    resume = " (finished chunks are kept: rerun with --resume)" if args.command == "reproduce" else ""
    try:
        with _sigterm_unwinds(), _json_only_on_stdout(bool(getattr(args, "json", False))):
            return args.func(args)
    except InputError as exc:
        text = str(exc).strip() if exc.keep_lines else ' '.join(str(exc).split())
        print(f"stepmap {args.command}: error: {text}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"stepmap {args.command}: interrupted{resume}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:        # the reader went away (`stepmap reproduce list | head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (Terminated, Exception) as exc:  # noqa: BLE001 -- the boundary: show the traceback, say it is our fault
        if isinstance(exc, Terminated) or _terminated.is_set():
            print(f"stepmap {args.command}: terminated (SIGTERM){resume}", file=sys.stderr)
            return EXIT_TERMINATED
        env = environment_error(exc)
        if env is not None:
            print(f"stepmap {args.command}: error: {' '.join(str(env).split())}", file=sys.stderr)
            return EXIT_USAGE
        traceback.print_exc()
        print(f"stepmap {args.command}: internal error (not a problem with your input); please report it "
              "with the traceback above", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


__all__ = ["main", "parser"]
