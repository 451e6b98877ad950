"""``stepmap reproduce``: the registry of thesis experiments and their Markdown reports.

A target is a function ``run(ctx: Context) -> Report`` registered with :func:`target`; it calls
library functions for the numbers and writes PNG figures, CSV data and a Markdown report (with
the thesis's values beside ours) into ``ctx.out``.  ``stepmap reproduce all`` runs every target
and writes one combined report.
"""

from __future__ import annotations

import importlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from ..errors import InputError
from ..optim.infra.store import atomic_file, write_json, write_text

#: modules whose import registers targets (one per experiment family)
TARGET_MODULES = ("stepmap.tools.experiments.fixed_points", "stepmap.tools.experiments.peer_oclf",
                  "stepmap.tools.experiments.walkers", "stepmap.tools.experiments.hopper_policy",
                  "stepmap.tools.experiments.funnels", "stepmap.tools.experiments.rrt",
                  "stepmap.tools.experiments.surrogate", "stepmap.tools.experiments.stepping_stones")


@dataclass(frozen=True)
class Context:
    out: Path
    quick: bool = False
    seed: int = 0
    workers: int | None = None
    scheduler: str | None = None
    resume: bool = False


@dataclass
class Report:
    """What a target produced: Markdown text, files written, and JSON-able data."""

    name: str
    title: str
    markdown: str
    data: dict = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    seconds: float = 0.0


@dataclass(frozen=True)
class Target:
    name: str
    summary: str
    run: Callable[[Context], Report]


REGISTRY: dict[str, Target] = {}


def target(name: str, summary: str):
    """Decorator: register ``fn(ctx) -> Report`` as ``stepmap reproduce <name>``."""
    def deco(fn):
        REGISTRY[name] = Target(name, summary, fn)
        return fn
    return deco


def load_targets() -> dict[str, Target]:
    for mod in TARGET_MODULES:
        importlib.import_module(mod)
    return REGISTRY


def run_target(name: str, ctx: Context) -> Report:
    targets = load_targets()
    if name not in targets:
        raise InputError(f"unknown reproduce target {name!r}; known: {', '.join(sorted(targets))}, all")
    out = Path(ctx.out) / name
    created = [d for d in (out, *out.parents) if not d.exists()]
    out.mkdir(parents=True, exist_ok=True)
    sub = Context(out=out, quick=ctx.quick, seed=ctx.seed, workers=ctx.workers, scheduler=ctx.scheduler,
                  resume=ctx.resume)
    t0 = time.perf_counter()
    try:
        report = targets[name].run(sub)
    except BaseException:
        _remove_empty(created)     # a failed run leaves no empty folder behind (checkpoints stay)
        raise
    report.seconds = time.perf_counter() - t0
    write_text(out / "report.md", f"# {report.title}\n\n{report.markdown}\n\n_{report.seconds:.1f} s_\n")
    write_json(out / "result.json", report.data)
    return report


def _remove_empty(folders: Sequence[Path]) -> None:
    """Remove those of ``folders`` (deepest first) that are empty."""
    for d in folders:
        try:
            d.rmdir()
        except OSError:
            return


def run_all(ctx: Context) -> dict[str, Report]:
    """Every target, then DIR/README.md linking their reports (figures shown inline)."""
    reports = {}
    for name in sorted(load_targets()):
        reports[name] = run_target(name, ctx)
    lines = ["# stepmap reproduce all" + (" (--quick)" if ctx.quick else ""), ""]
    for name, r in reports.items():
        lines += [f"## {r.title}", "", f"`stepmap reproduce {name}` ({r.seconds:.1f} s)", "",
                  _relink(r.markdown, name), ""]
    write_text(Path(ctx.out) / "README.md", "\n".join(lines) + "\n")
    return reports


def _relink(markdown: str, sub: str) -> str:
    """Figure links of a target report, made relative to the combined report's folder."""
    return markdown.replace("](./", f"](./{sub}/")


# -- Markdown helpers ----------------------------------------------------------------------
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
