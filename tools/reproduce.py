"""``stepmap reproduce``: the registry of thesis experiments and their Markdown reports.

A target computes, then renders.  ``@target(name, summary)`` registers ``compute(ctx) -> dict``,
which calls library functions for the numbers and returns them as JSON-able data (arrays as
lists); ``@renders(name)`` registers ``render(data, ctx) -> Report``, which writes the PNG figures,
CSV tables and the Markdown report (the thesis's values beside ours) into ``ctx.out`` from
``data`` alone, every sentence derived from it.  :func:`run_target` saves the data to
``data.json`` atomically, with a SHA-256 of its content checked on every read, before rendering,
and ``stepmap reproduce NAME --render-only`` renders again from that file without computing.  A
run owns its folder (:func:`stepmap.files.folder_lock`): a second run on it exits 2 naming the
first one's PID.  ``stepmap reproduce all`` runs every target and writes one combined report
that opens with every printed thesis number beside ours (the targets' ``comparisons`` rows,
:mod:`stepmap.tools.comparison`) and the sizes each target ran at.
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import json
import math
import os
import resource
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..errors import InputError
from ..files import folder_lock
from ..optim.infra.store import atomic_file, read_sealed_json, write_sealed_json, write_text
from .comparison import SECTIONS, check_rows, counts, markdown_rows, thesis_numbers

#: modules whose import registers targets (one per experiment family)
TARGET_MODULES = ("stepmap.tools.experiments.fixed_points", "stepmap.tools.experiments.peer_oclf",
                  "stepmap.tools.experiments.walkers", "stepmap.tools.experiments.hopper_policy",
                  "stepmap.tools.experiments.funnels", "stepmap.tools.experiments.rrt",
                  "stepmap.tools.experiments.surrogate", "stepmap.tools.experiments.stepping_stones")
#: the file beside each report that holds what ``compute`` returned
DATA_FILE = "data.json"


@dataclass(frozen=True)
class Context:
    """Where and how a target runs: ``out`` its folder; the rest are read by ``compute`` only
    (a render reads ``out`` alone, so it must find sizes and seeds in the data)."""

    out: Path
    quick: bool = False
    seed: int = 0
    workers: int | None = None
    scheduler: str | None = None
    resume: bool = False


@dataclass
class Report:
    """What a target produced: Markdown text, files written, and the JSON-able data it came from."""

    name: str
    title: str
    markdown: str
    data: dict = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    seconds: float = 0.0


@dataclass(frozen=True)
class Target:
    """A registered experiment: ``compute(ctx) -> dict`` and ``render(data, ctx) -> Report``
    (every target has both; :func:`load_targets` refuses one without a render)."""

    name: str
    summary: str
    compute: Callable[[Context], dict]
    render: Callable[[dict, Context], Report] | None = None


REGISTRY: dict[str, Target] = {}
#: what a target's ``compute`` returns under these keys: its rows beside the thesis's printed
#: numbers (:mod:`stepmap.tools.comparison`) and its run sizes (label -> value, for the summary)
COMPARISONS, SIZES = "comparisons", "run_sizes"
#: ``progress(line)``: where a run reports that a target started and ended
Progress = Callable[[str], None]


def target(name: str, summary: str, render: Callable[[dict, Context], Report] | None = None):
    """Decorator: register ``compute(ctx) -> dict`` as ``stepmap reproduce <name>``.

    Parameters
    ----------
    name : str
        The command-line name.
    summary : str
        One line for ``stepmap reproduce list``.
    render : callable, optional
        ``render(data, ctx) -> Report``; or register it with :func:`renders`.
    """
    def deco(fn):
        REGISTRY[name] = Target(name, summary, fn, render)
        return fn
    return deco


def renders(name: str):
    """Decorator: register ``render(data, ctx) -> Report`` for the target ``name`` (registered
    before with :func:`target`).

    Parameters
    ----------
    name : str
        The target's name.
    """
    def deco(fn):
        if name not in REGISTRY:
            raise ValueError(f"renders: no target {name!r} registered before its render")
        REGISTRY[name] = replace(REGISTRY[name], render=fn)
        return fn
    return deco


def load_targets() -> dict[str, Target]:
    """Every registered target (importing the experiment modules registers them).

    Raises
    ------
    RuntimeError
        A target registered without a render (a programming error in an experiment module).
    """
    for mod in TARGET_MODULES:
        importlib.import_module(mod)
    missing = sorted(n for n, t in REGISTRY.items() if t.render is None)
    if missing:
        raise RuntimeError(f"reproduce targets without a render (register one with @renders): {', '.join(missing)}")
    return REGISTRY


def _lookup(name: str) -> Target:
    targets = load_targets()
    if name not in targets:
        raise InputError(f"unknown reproduce target {name!r}; known: {', '.join(sorted(targets))}, all")
    return targets[name]


def _sub_context(ctx: Context, out: Path) -> Context:
    return replace(ctx, out=out)


def run_target(name: str, ctx: Context, progress: Progress | None = None) -> Report:
    """Compute target ``name``, save its data to ``DIR/name/data.json``, then render its report.

    Parameters
    ----------
    name : str
        A registered target.
    ctx : Context
        ``ctx.out`` is the parent folder of the target's folder.
    progress : callable, optional
        Called with one line when the target starts and one when it ends (elapsed time and the
        report written).

    Returns
    -------
    Report
        The rendered report; ``report.md`` is written beside ``data.json``.

    Raises
    ------
    RuntimeError
        The target's data lack its ``comparisons`` rows, or they are not exactly its keys in
        ``data/thesis_numbers.json`` (a programming error of the target).
    stepmap.files.FolderInUseError
        Another run holds ``DIR/name`` (its PID named; nothing of it is touched).
    """
    t = _lookup(name)
    out = Path(ctx.out) / name
    created = [d for d in (out, *out.parents) if not d.exists()]
    sub = _sub_context(ctx, out)
    try:
        with folder_lock(out):          # one run per folder: a second one is refused, nothing of this one lost
            if progress:
                progress(f"{name}: started")
            t0, cpu0 = time.perf_counter(), cpu_seconds()
            result = t.compute(sub)
            check_rows(name, result.get(COMPARISONS, []))
            seconds, cpu = time.perf_counter() - t0, cpu_seconds() - cpu0
            write_sealed_json(out / DATA_FILE, {"target": name, "seconds": seconds, "cpu_seconds": cpu, "data": result})
            report = render_target(name, sub)
    except BaseException:
        _remove_empty(created)     # a failed run leaves no empty folder behind (checkpoints stay)
        raise
    if progress:
        progress(f"{name}: done in {seconds:.1f} s (CPU {cpu:.1f} s) -> {out / 'report.md'}")
    return report


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its finished child processes (a
    target's worker processes are finished when its executor closes)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def render_target(name: str, ctx: Context) -> Report:
    """Render target ``name`` again from the ``data.json`` in ``ctx.out`` (no computing).

    Parameters
    ----------
    name : str
        A registered target with a render.
    ctx : Context
        ``ctx.out`` is the target's own folder (holding ``data.json``).

    Returns
    -------
    Report
        The report, with ``report.md`` and the figures written again.

    Raises
    ------
    InputError
        No ``data.json``; one that is not a saved result, or whose checksum does not match (a
        changed or damaged file: :class:`~stepmap.errors.DamagedFileError`); the folder in use
        by another run.
    """
    t = _lookup(name)
    path = Path(ctx.out) / DATA_FILE
    if not path.is_file():
        raise InputError(f"--render-only: no {DATA_FILE} in {ctx.out}; run `stepmap reproduce {name}` first")
    with folder_lock(ctx.out):
        saved = read_sealed_json(path)
        try:
            data, seconds = saved["data"], float(saved["seconds"])
        except (ValueError, KeyError, TypeError) as e:
            raise InputError(f"--render-only: {path} is not a saved reproduce result ({e})") from None
        report = t.render(data, ctx)
        report.seconds = seconds
        report.data = data
        return _write_report(Path(ctx.out), report)


def _write_report(out: Path, report: Report) -> Report:
    rows = report.data.get(COMPARISONS)
    beside = (f"## The thesis's printed numbers beside ours\n\n{markdown_rows(rows)}\n\n" if rows else "")
    write_text(out / "report.md", f"# {report.title}\n\n{beside}{report.markdown}\n\n_{report.seconds:.1f} s_\n")
    return report


def _remove_empty(folders: Sequence[Path]) -> None:
    """Remove those of ``folders`` (deepest first) that are empty."""
    for d in folders:
        try:
            d.rmdir()
        except OSError:
            return


def run_all(ctx: Context, render_only: bool = False, progress: Progress | None = None,
            jobs: int = 1) -> dict[str, Report]:
    """Every target (computed, or with ``render_only`` rendered from its saved data), then
    DIR/README.md: the sizes each target ran at, every printed thesis number beside ours in
    chapter order (:func:`summary`), then the reports (figures shown inline).

    Parameters
    ----------
    ctx : Context
        ``ctx.out`` is the folder of the combined report and of one folder per target.
    render_only : bool
        Render each target from the data.json of an earlier run instead of computing.
    progress : callable, optional
        Called with a line when each target starts and ends (``[i/n] name: ...``).
    jobs : int
        Targets computed at once, each in a worker process of its own (they are independent; a
        target's own parallel parts add their workers), longest first by the times an earlier
        run in ``ctx.out`` saved.

    Returns
    -------
    dict of str to Report
        By target name, in name order.

    Raises
    ------
    stepmap.files.FolderInUseError
        Another run holds ``ctx.out`` or one of the targets' folders (its PID named).
    """
    if jobs < 1:
        raise InputError(f"jobs must be >= 1, got {jobs}")
    with folder_lock(ctx.out):      # one run per folder, as for each target's
        names = sorted(load_targets())
        t0 = time.perf_counter()
        if render_only:
            reports = {}
            for i, name in enumerate(names, 1):
                reports[name] = render_target(name, _sub_context(ctx, Path(ctx.out) / name))
                if progress:
                    progress(f"[{i}/{len(names)}] {name}: rendered -> {Path(ctx.out) / name / 'report.md'}")
        elif jobs == 1:
            reports = {name: run_target(name, ctx, _numbered(progress, i, len(names))) for i, name in enumerate(names, 1)}
        else:
            order = sorted(names, key=lambda n: -_saved_seconds(Path(ctx.out) / n))
            with ProcessPoolExecutor(jobs) as pool:
                futures = {pool.submit(run_target, name, ctx, _numbered(progress, names.index(name) + 1, len(names))): name
                           for name in order}
                done = {futures[f]: f.result() for f in as_completed(futures)}
            reports = {name: done[name] for name in names}
        total = time.perf_counter() - t0
        lines = ["# stepmap reproduce all" + (" (--quick)" if ctx.quick else ""), "",
                 summary(reports, None if render_only else total), ""]
        for name, r in reports.items():
            lines += [f"## {r.title}", "", f"`stepmap reproduce {name}` ({r.seconds:.1f} s)", "",
                      _relink(r.markdown, name), ""]
        write_text(Path(ctx.out) / "README.md", "\n".join(lines) + "\n")
    return reports


@dataclass(frozen=True)
class _Numbered:
    """``progress`` with each line prefixed ``[i/n]`` (picklable, for worker processes)."""

    progress: Progress
    prefix: str

    def __call__(self, line: str) -> None:
        self.progress(f"{self.prefix} {line}")


def _numbered(progress: Progress | None, i: int, n: int) -> Progress | None:
    return None if progress is None else _Numbered(progress, f"[{i}/{n}]")


def _saved_seconds(folder: Path) -> float:
    """How long the target took in the run whose data.json is in ``folder`` (0 without one)."""
    try:
        return float(json.loads((folder / DATA_FILE).read_text())["seconds"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0.0


#: the chapters' titles in the summary
CHAPTERS = {2: "Simplest walker: OCLF, dead-beat and eigenvalue control", 3: "Kuo walker: foot placement and push-off",
            4: "Hopper: tabulated OCLF control and fitted policies", 5: "Funnels between limit cycles",
            6: "Policy over fixed points and RRT", 7: "Surrogate step map and stepping stones"}


def summary(reports: dict[str, Report], seconds: float | None = None) -> str:
    """The top of the combined report: the run's sizes (each target's ``run_sizes``, once), the
    verdict counts (in all and per chapter), the differences nothing explains yet, and one table
    per chapter of every printed number beside ours (rows in the order of
    ``data/thesis_numbers.json``, each linked to the report that computed it).

    Parameters
    ----------
    reports : dict of str to Report
        The targets' reports (their data hold the rows and sizes).
    seconds : float, optional
        The run's wall time, stated when given.

    Returns
    -------
    str
        Markdown.
    """
    rows = {r["key"]: (name, r) for name, rep in reports.items() for r in rep.data.get(COMPARISONS, [])}
    n = counts(r for _, r in rows.values())
    md = ["## Summary: the thesis's printed numbers beside ours", ""]
    if seconds is not None:
        md += [f"This run: {seconds / 60:.1f} min wall time for {len(reports)} targets.", ""]
    sizes = [(name, rep.data.get(SIZES)) for name, rep in reports.items() if rep.data.get(SIZES)]
    if sizes:
        md += ["Sizes of this run:", ""] + [f"* `{name}`: " + "; ".join(f"{k} {v}" for k, v in sz.items())
                                            for name, sz in sizes] + [""]
    md += [(f"{len(rows)} rows: **{n['match']}** match (equal to the printed precision), **{n['close']}** close "
            f"(within the stated tolerance), **{n['differs_explained']}** differ with a stated reason (a cause shown by experiment, or the readings "
            f"tried and what each gave where none reproduces the thesis), "
            f"**{n['differs_unexplained']}** differ unexplained."), ""]
    order = [k for k in thesis_numbers() if k in rows] + sorted(set(rows) - set(thesis_numbers()))
    chapters = sorted({rows[k][1]["chapter"] for k in order})
    md += ["| chapter | rows | match | close | differ, with a reason | differ, unexplained |", "|---|---|---|---|---|---|"]
    for chapter in chapters:
        c = counts(rows[k][1] for k in order if rows[k][1]["chapter"] == chapter)
        md.append(f"| [{chapter}: {CHAPTERS.get(chapter, SECTIONS.get(chapter, ''))}](#chapter-{chapter}) | "
                  f"{sum(c.values())} | {c['match']} | {c['close']} | {c['differs_explained']} | {c['differs_unexplained']} |")
    md.append("")
    unexplained = [k for k in order if rows[k][1]["verdict"] == "differs" and not rows[k][1]["reason"]]
    if unexplained:
        md += ["Differences no experiment explains yet:", ""]
        md += [f"* ch. {r['chapter']}, [{r['where']}](./{name}/report.md): {r['quantity']}: thesis {r['thesis_text']}, "
               f"ours {'—' if r['ours'] is None else format(r['ours'], '.6g')}"
               for name, r in (rows[k] for k in unexplained)] + [""]
    for chapter in chapters:
        keys = [k for k in order if rows[k][1]["chapter"] == chapter]
        md += [f'<a id="chapter-{chapter}"></a>', "", f"### Chapter {chapter}: {CHAPTERS.get(chapter, SECTIONS.get(chapter, ''))}", ""]
        by_target: dict[str, list] = {}
        for k in keys:
            by_target.setdefault(rows[k][0], []).append(rows[k][1])
        for name, trs in by_target.items():
            md += [f"`{name}` ([report](./{name}/report.md))", "", markdown_rows(trs, link=f"./{name}/report.md"), ""]
    return "\n".join(md)


def _relink(markdown: str, sub: str) -> str:
    """Figure links of a target report, made relative to the combined report's folder."""
    return markdown.replace("](./", f"](./{sub}/")


@contextlib.contextmanager
def captured_output():
    """Capture what is written to file descriptors 1 and 2 (C libraries' banners, iteration logs
    and messages as well as Python's) while the block runs; yields a list that receives the
    captured lines when the block ends.  A report keeps solvers quiet with it and states what
    they said where it matters (e.g. FATROP's failed assertion)."""
    lines: list[str] = []
    libc = ctypes.CDLL(None)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, OSError, ValueError):
            stream.flush()
    libc.fflush(None)
    with tempfile.TemporaryFile() as tmp:
        saved = [os.dup(1), os.dup(2)]
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(AttributeError, OSError, ValueError):
                    stream.flush()
            libc.fflush(None)
            for fd, keep in zip((1, 2), saved):
                os.dup2(keep, fd)
                os.close(keep)
            tmp.seek(0)
            lines.extend(tmp.read().decode(errors="replace").splitlines())


# -- Markdown helpers ----------------------------------------------------------------------
def rounded(a) -> list:
    """``a`` as nested lists of floats rounded to 6 significant digits (NaN stays NaN): figure
    arrays kept in a target's data without bloating ``data.json``."""
    import numpy as np

    return np.vectorize(lambda v: float(f"{v:.6g}"), otypes=[float])(np.asarray(a, dtype=float)).tolist()


def fmt(v, digits: int = 4) -> str:
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    if isinstance(v, (bool,)):
        return "yes" if v else "no"
    if isinstance(v, int) or type(v).__name__.startswith(("int", "uint")):   # counts stay integers
        return str(int(v))
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(f):
        return "NaN"
    if f != 0 and (abs(f) >= 1e5 or abs(f) < 10 ** (-digits)):
        return f"{f:.{digits}g}"
    return f"{f:.{digits}f}"


def table(headers: Sequence[str], rows: Sequence[Sequence], digits: int = 4) -> str:
    """A Markdown table."""
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    for r in rows:
        out.append("| " + " | ".join(fmt(c, digits) for c in r) + " |")
    return "\n".join(out)


def figure(path: Path, caption: str) -> str:
    """Markdown for a figure written next to the report."""
    return f"![{caption}](./{Path(path).name})\n\n_{caption}_"


def save_figure(fig, path: Path) -> Path:
    """Write ``fig`` to ``path`` (format from its suffix) atomically and close it."""
    fig.tight_layout()
    with atomic_file(path) as fh:
        fig.savefig(fh, dpi=120, format=Path(path).suffix.lstrip(".") or "png")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def pyplot():
    """matplotlib.pyplot with a file-only backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
