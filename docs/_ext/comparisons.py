"""Sphinx extension: the thesis's numbers beside ours as HTML tables on the chapter pages.

A *comparison row* has the shape every report's ``data.json`` holds under ``"comparisons"``
(``tools/comparison.py``)::

    {"key": "ch5.table2.E_k.xdot2", "chapter": 5, "where": "Table II",
     "quantity": "E_i^k at xdot* = 2 m/s", "thesis": 1.234, "thesis_text": "1.234",
     "ours": 1.2361, "units": "J/kg", "verdict": "match" | "close" | "differs",
     "reason": "..." | None, "section": "ch5-funnels"}

Two directives render such rows with one renderer (:func:`table`):

* ``.. comparisons:: SECTION`` -- every row of the reports whose ``section`` is SECTION, read
  from the ``*/data.json`` of the reports folder (``stepmap reproduce all --quick --out DIR``;
  the folder is ``$STEPMAP_DOCS_REPORTS``, default ``reproduce-out`` beside ``docs/``).  Without
  that folder the table lists the thesis's numbers of the chapter (``data/thesis_numbers.json``)
  and names the targets that compute ours; a row of the wrong shape fails the build.
* ``.. beside::`` -- runs its Python code at build time (like matplotlib's ``plot``), which
  must leave a figure ``fig`` and a list ``rows`` (rows as above; ``verdict``, ``key`` and
  ``section`` may be left out); the figure and its table are placed side by side.

Loading a data file never runs code: the reports are read with :func:`json.load`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import Directive, directives

DOCS = Path(__file__).resolve().parent.parent
#: the fields a report's row must have (tools/comparison.py's contract)
FIELDS = ("key", "chapter", "where", "quantity", "thesis", "thesis_text", "ours", "units", "verdict", "reason",
          "section")
VERDICTS = ("match", "close", "differs")
COLUMNS = ("quantity", "where", "thesis", "stepmap", "verdict")


class RowError(ValueError):
    """A comparison row that does not have the contract's shape."""


def check_row(row: dict, where: str, complete: bool = True) -> dict:
    """``row`` if it has the contract's shape (all :data:`FIELDS` when ``complete``, else at least
    quantity, thesis_text and ours; a known verdict; a reason for "differs"); RowError naming
    ``where`` and the field otherwise."""
    if not isinstance(row, dict):
        raise RowError(f"{where}: a comparison row must be an object, got {type(row).__name__}")
    need = FIELDS if complete else ("quantity", "thesis_text", "ours")
    missing = [f for f in need if f not in row]
    if missing:
        raise RowError(f"{where}: row {row.get('key', row.get('quantity'))!r} lacks {missing}")
    verdict = row.get("verdict")
    if verdict is not None and verdict not in VERDICTS:
        raise RowError(f"{where}: row {row.get('key')!r}: verdict {verdict!r} is not one of {VERDICTS}")
    if verdict == "differs" and not row.get("reason") and complete:
        raise RowError(f"{where}: row {row.get('key')!r} differs from the thesis without a reason")
    return row


def read_reports(folder: Path, section: str) -> list[dict]:
    """Every comparison row of ``folder/*/data.json`` whose ``section`` is ``section``, in the
    order of the reports (by folder name) and of their rows."""
    rows = []
    for path in sorted(folder.glob("*/data.json")):
        with path.open(encoding="utf-8") as fh:
            data = json.load(fh)
        for i, row in enumerate(data.get("comparisons", []) if isinstance(data, dict) else []):
            check_row(row, f"{path}: comparisons[{i}]")
            if row["section"] == section:
                rows.append(row)
    return rows


def number(value, units: str = "") -> str:
    """A value for a table cell: 4 significant digits, integers as they are, '' for None/NaN."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        text = f"{value:,}"
    elif isinstance(value, float):
        text = f"{value:,.0f}" if abs(value) >= 1e4 else f"{value:.4g}"
    else:
        text = str(value)
    return f"{text} {units}".strip()


def _cell(text: str, classes=()) -> nodes.entry:
    entry = nodes.entry(classes=list(classes))
    entry += nodes.paragraph(text=text)
    return entry


def table(rows: list[dict], caption: str = "") -> nodes.table:
    """The rows as a docutils table (HTML ``<table>``): quantity, where, the thesis's value as
    printed, ours with its units, and the verdict (with the reason beneath a "differs" or a
    "close"; no verdict column when no row has one)."""
    verdicts = any(r.get("verdict") for r in rows)
    columns = COLUMNS if verdicts else COLUMNS[:-1]
    tab = nodes.table(classes=["comparison-table"])
    if caption:
        tab += nodes.title(text=caption)
    group = nodes.tgroup(cols=len(columns))
    tab += group
    for width in (34, 12, 16, 18, 20)[:len(columns)]:
        group += nodes.colspec(colwidth=width)
    head = nodes.thead()
    group += head
    hrow = nodes.row()
    for name in columns:
        hrow += _cell(name)
    head += hrow
    body = nodes.tbody()
    group += body
    for r in rows:
        tr = nodes.row()
        tr += _cell(str(r["quantity"]))
        tr += _cell(str(r.get("where") or ""))
        tr += _cell(str(r["thesis_text"]) if r.get("thesis_text") not in (None, "") else "—")
        tr += _cell(number(r["ours"], r.get("units", "")))
        if verdicts:
            verdict = r.get("verdict") or ""
            cell = _cell(verdict, classes=[f"verdict-{verdict}"] if verdict else [])
            if r.get("reason") and verdict in ("close", "differs"):
                cell += nodes.paragraph(text=str(r["reason"]), classes=["verdict-reason"])
            tr += cell
        body += tr
    return tab


def printed_rows(section: str) -> tuple[list[dict], list[str]]:
    """The thesis's printed numbers of ``section`` (``data/thesis_numbers.json``) as rows with no
    value of ours, and the ``stepmap reproduce`` targets that compute ours, in the file's order."""
    from stepmap.tools.comparison import thesis_numbers

    numbers = [n for n in thesis_numbers().values() if n.section == section]
    rows = [{"quantity": n.quantity, "where": n.where, "thesis_text": n.thesis_text, "ours": None,
             "units": n.units} for n in numbers]
    return rows, list(dict.fromkeys(n.target for n in numbers))


def reports_folder() -> Path:
    return Path(os.environ.get("STEPMAP_DOCS_REPORTS") or DOCS.parent / "reproduce-out")


class ComparisonsDirective(Directive):
    """``.. comparisons:: SECTION``: the reports' rows of a chapter page."""

    required_arguments = 1

    def run(self):
        section = self.arguments[0]
        folder = reports_folder()
        if not folder.is_dir():
            rows, targets = printed_rows(section)
            note = nodes.paragraph()
            note += nodes.Text(f"The {len(rows)} numbers the thesis prints in this chapter.  Ours beside them, "
                               "each with a verdict at the printed precision, are computed by ")
            for i, target in enumerate(targets):
                note += nodes.Text(", " if i else "")
                note += nodes.literal(text=f"stepmap reproduce {target} --quick")
            note += nodes.Text("; this site was built without their reports (to show them, build it with ")
            note += nodes.literal(text="STEPMAP_DOCS_REPORTS")
            note += nodes.Text(" naming the folder of ")
            note += nodes.literal(text="stepmap reproduce all --quick --out DIR")
            note += nodes.Text(f"; there is no folder {folder.name}).")
            return [note, table(rows)] if rows else [note]
        try:
            rows = read_reports(folder, section)
        except (RowError, json.JSONDecodeError, OSError) as exc:
            raise self.error(f"comparisons {section}: {exc}") from None
        if not rows:
            return [nodes.paragraph(text=f"The reports in {folder} hold no comparison row for {section}.")]
        counts = {v: sum(r["verdict"] == v for r in rows) for v in VERDICTS}
        summary = nodes.paragraph(text=f"{len(rows)} numbers the thesis prints, beside ours: "
                                       + ", ".join(f"{n} {v}" for v, n in counts.items()) + ".")
        return [summary, table(rows)]


class BesideDirective(Directive):
    """``.. beside::`` with Python code that leaves ``fig`` and ``rows``: the figure and its
    table side by side."""

    has_content = True
    option_spec = {"caption": directives.unchanged, "width": directives.unchanged}

    def run(self):
        env = self.state.document.settings.env
        code = "\n".join(self.content)
        scope: dict = {"__name__": "beside"}
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        try:
            exec(compile(code, f"{env.docname} (beside)", "exec"), scope)
        finally:
            figs = [plt.figure(n) for n in plt.get_fignums()]
        fig, rows = scope.get("fig"), scope.get("rows")
        if fig is None or rows is None:
            for f in figs:
                plt.close(f)
            raise self.error("beside: the code must leave a figure `fig` and a list `rows`")
        for i, r in enumerate(rows):
            try:
                check_row(r, f"{env.docname}: beside rows[{i}]", complete=False)
            except RowError as exc:
                raise self.error(str(exc)) from None
        # written beside the sources (docs/_generated, not committed) so that Sphinx copies it like any image
        out = DOCS / "_generated" / "beside"
        out.mkdir(parents=True, exist_ok=True)
        name = hashlib.sha1(f"{env.docname}\n{code}".encode()).hexdigest()[:16] + ".png"
        fig.savefig(out / name, dpi=100)
        for f in figs:
            plt.close(f)
        container = nodes.container(classes=["beside"])
        figure = nodes.container(classes=["beside-figure"])
        figure += nodes.image(uri=f"/_generated/beside/{name}", alt=self.options.get("caption", "figure"))
        tables = nodes.container(classes=["beside-table"])
        tables += table(rows, self.options.get("caption", ""))
        container += figure
        container += tables
        return [container]


def setup(app):
    app.add_directive("comparisons", ComparisonsDirective)
    app.add_directive("beside", BesideDirective)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
