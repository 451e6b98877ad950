"""The thesis's printed numbers beside ours: one :class:`ThesisComparison` row per number.

``data/thesis_numbers.json`` lists every result the thesis prints (chapter, where, quantity, the
text as printed, the target that reproduces it); a target builds its rows with :func:`compare`
(a number) or :func:`claim` (a statement that holds or not in our data), which take the key and
our value and decide the verdict from the printed precision:

* ``"match"``: equal to the printed precision (rounded or truncated to the printed decimals; for
  a printed bound or range, inside it; for a statement, it holds);
* ``"close"``: within the entry's stated tolerance (default 1 %), said in ``reason``;
* ``"differs"``: neither; ``reason`` is the experiment that explains it (``why``), or None when
  nothing explains it yet.

:func:`run_target <stepmap.tools.reproduce.run_target>` saves the rows in ``data.json`` under
``"comparisons"`` and refuses a target whose rows are not exactly its keys in the file.

Examples
--------
>>> from stepmap.tools.comparison import compare
>>> compare("ch2.s2.5.A", ours=0.37113).verdict
'match'
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from importlib import resources

#: the file of the thesis's printed numbers (shipped with the package)
NUMBERS_FILE = "data/thesis_numbers.json"
#: the docs chapter page of each thesis chapter (docs/chapters/<section>.md)
SECTIONS = {2: "ch2-simplest-walker", 3: "ch3-kuo-walker", 4: "ch4-hopper-policies", 5: "ch5-funnels",
            6: "ch6-rrt", 7: "ch7-stepping-stones"}
#: what counts as close when an entry states no tolerance
DEFAULT_TOLERANCE = {"relative": 0.01}
_NUMBER = re.compile(r"[-+]?\d[\d,]*(?:\.\d+)?")


@dataclass(frozen=True)
class ThesisNumber:
    """One entry of ``data/thesis_numbers.json``: a number (or statement) the thesis prints."""

    key: str
    chapter: int
    where: str
    quantity: str
    thesis_text: str
    units: str
    target: str
    thesis: float | None = None
    claim: bool = False
    decimals: int | None = None
    tolerance: dict | None = None
    upper: bool = False
    range: tuple[float, float] | None = None

    @property
    def section(self) -> str:
        return SECTIONS[self.chapter]

    @property
    def value(self) -> float | None:
        """The printed value: ``thesis`` when the file gives it, else parsed from the text."""
        if self.claim:
            return None
        return float(self.thesis) if self.thesis is not None else parse_printed(self.thesis_text)

    @property
    def places(self) -> int:
        """The decimals the thesis prints (a match is judged at this precision)."""
        if self.decimals is not None:
            return self.decimals
        m = _NUMBER.search(self.thesis_text)
        return len(m.group().split(".")[1]) if m and "." in m.group() else 0


def parse_printed(text: str) -> float:
    """The number in a printed value: ``"68,260"`` -> 68260.0, ``"about 9"`` -> 9.0, ``"52%"`` -> 52.0.

    Parameters
    ----------
    text : str
        The value as printed (one number, possibly with thousands commas, a sign, words or a unit).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        ``text`` holds no number or more than one.
    """
    found = _NUMBER.findall(text)
    if len(found) != 1:
        raise ValueError(f"printed value {text!r}: expected one number, found {found}")
    return float(found[0].replace(",", ""))


@functools.lru_cache(maxsize=1)
def thesis_numbers() -> dict[str, ThesisNumber]:
    """Every entry of ``data/thesis_numbers.json`` by key, in the file's (chapter) order."""
    with resources.files("stepmap").joinpath(NUMBERS_FILE).open(encoding="utf-8") as fh:
        raw = json.load(fh)["numbers"]
    out = {}
    for e in raw:
        if e["key"] in out:
            raise ValueError(f"{NUMBERS_FILE}: key {e['key']!r} twice")
        out[e["key"]] = ThesisNumber(**{**e, "range": tuple(e["range"]) if "range" in e else None})
    return out


def keys_of(target: str) -> list[str]:
    """The keys whose rows ``target`` must produce."""
    return [k for k, n in thesis_numbers().items() if n.target == target]


@dataclass(frozen=True)
class ThesisComparison:
    """One printed number beside ours (the ``comparisons`` rows of a target's data.json)."""

    key: str
    chapter: int
    where: str
    quantity: str
    thesis: float | None
    thesis_text: str
    ours: float | None
    units: str
    verdict: str
    reason: str | None
    section: str

    def as_json(self) -> dict:
        return asdict(self)


def _finite(v) -> float | None:
    if v is None:
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def _at_precision(ours: float, thesis: float, places: int) -> bool:
    """Whether ``ours`` rounded or truncated to ``places`` decimals is the printed ``thesis``."""
    ulp = 10.0 ** -places
    slack = 1e-9 * max(1.0, abs(thesis))
    if abs(ours - thesis) <= 0.5 * ulp + slack:
        return True
    truncated = math.trunc(ours / ulp) * ulp
    return abs(truncated - thesis) <= slack


def _tolerance_text(tol: dict) -> str:
    parts = []
    if "relative" in tol:
        parts.append(f"{100 * tol['relative']:g} %")
    if "absolute" in tol:
        parts.append(f"{tol['absolute']:g}")
    return " or ".join(parts)


def compare(key: str, ours, why: str | None = None) -> ThesisComparison:
    """The row of the printed number ``key`` beside ``ours``, with its verdict.

    Parameters
    ----------
    key : str
        An entry of ``data/thesis_numbers.json`` (not a statement: use :func:`claim`).
    ours : float or None
        Our value in the entry's units (None or NaN: we have none, the verdict is "differs").
    why : str, optional
        The experiment that explains a difference; kept as the reason when the verdict is
        "differs" (a "close" row's reason is its tolerance, then ``why`` if given).

    Returns
    -------
    ThesisComparison
    """
    n = thesis_numbers()[key]
    if n.claim:
        raise ValueError(f"compare: {key!r} is a statement; use claim()")
    value, mine = n.value, _finite(ours)
    verdict, reason = "differs", why
    if mine is not None and value is not None:
        if n.range is not None:
            lo, hi = n.range
            inside = lo <= mine <= hi
        elif n.upper:
            inside = mine <= value
        else:
            inside = _at_precision(mine, value, n.places)
        if inside:
            verdict, reason = "match", None
        else:
            tol = n.tolerance or DEFAULT_TOLERANCE
            ref = min(abs(mine - b) for b in n.range) if n.range else abs(mine - value)
            width = max(tol.get("relative", 0.0) * abs(value), tol.get("absolute", 0.0))
            if ref <= width and not n.upper:
                verdict = "close"
                reason = (f"within {_tolerance_text(tol)} of the printed value" + (f"; {why}" if why else ""))
    return ThesisComparison(n.key, n.chapter, n.where, n.quantity, value, n.thesis_text, mine, n.units, verdict,
                      reason if verdict != "match" else None, n.section)


def claim(key: str, holds: bool, ours=None, why: str | None = None) -> ThesisComparison:
    """The row of the thesis's statement ``key``: "match" where it holds in our data.

    Parameters
    ----------
    key : str
        A statement of ``data/thesis_numbers.json``.
    holds : bool
        Whether our data show it.
    ours : float, optional
        The figure it was judged by (in the entry's units), if one number says it.
    why : str, optional
        Where it does not hold: the experiment that explains why.

    Returns
    -------
    ThesisComparison
    """
    n = thesis_numbers()[key]
    if not n.claim:
        raise ValueError(f"claim: {key!r} is a number; use compare()")
    verdict = "match" if holds else "differs"
    return ThesisComparison(n.key, n.chapter, n.where, n.quantity, None, n.thesis_text, _finite(ours), n.units, verdict,
                      None if holds else why, n.section)


def rows_json(rows: Iterable[ThesisComparison]) -> list[dict]:
    """Rows as the JSON list a target's data keeps under ``"comparisons"``."""
    return [r.as_json() for r in rows]


def check_rows(target: str, rows: Sequence[dict]) -> None:
    """Refuse ``rows`` unless they are exactly ``target``'s keys in the file, once each.

    Raises
    ------
    RuntimeError
        A key missing, unknown, of another target or repeated (a programming error of the target).
    """
    got = [r["key"] for r in rows]
    want = set(keys_of(target))
    problems = []
    if missing := sorted(want - set(got)):
        problems.append(f"no row for {', '.join(missing)}")
    if extra := sorted(set(got) - want):
        problems.append(f"rows not of this target in {NUMBERS_FILE}: {', '.join(extra)}")
    if repeated := sorted({k for k in got if got.count(k) > 1}):
        problems.append(f"repeated rows: {', '.join(repeated)}")
    if problems:
        raise RuntimeError(f"reproduce {target}: " + "; ".join(problems))


def counts(rows: Iterable[dict]) -> dict[str, int]:
    """How many rows match, are close, differ with a reason and differ without one."""
    out = {"match": 0, "close": 0, "differs_explained": 0, "differs_unexplained": 0}
    for r in rows:
        if r["verdict"] == "differs":
            out["differs_explained" if r["reason"] else "differs_unexplained"] += 1
        else:
            out[r["verdict"]] += 1
    return out


def fmt_value(v, places: int | None = None) -> str:
    """A row's value for a table: as many decimals as the thesis prints (+2), "—" for None."""
    if v is None:
        return "—"
    f = float(v)
    if places is None:
        return f"{f:.6g}"
    if f != 0 and abs(f) >= 1e6:
        return f"{f:.6g}"
    return f"{f:.{places + 2}f}" if places else (f"{f:.0f}" if float(f).is_integer() else f"{f:.2f}")


def markdown_rows(rows: Sequence[dict], link: str | None = None) -> str:
    """Rows as a Markdown table: where, quantity, thesis (as printed), ours, verdict, reason;
    ``link``: a relative path the "where" cell links to (the target's report)."""
    nums = thesis_numbers()
    out = ["| where | quantity | thesis | ours | verdict | reason |", "|---|---|---|---|---|---|"]
    for r in rows:
        n = nums.get(r["key"])
        places = None if n is None or n.claim else n.places
        ours = fmt_value(r["ours"], places) + (f" {r['units']}" if r["units"] and r["ours"] is not None else "")
        where = f"[{r['where']}]({link})" if link else r["where"]
        reason = (r["reason"] or "").replace("|", "/").replace("\n", " ")
        out.append(f"| {where} | {r['quantity']} | {r['thesis_text']} | {ours} | {r['verdict']} | {reason} |")
    return "\n".join(out)


__all__ = ["ThesisComparison", "ThesisNumber", "check_rows", "claim", "compare", "counts", "keys_of", "markdown_rows",
           "parse_printed", "rows_json", "thesis_numbers"]
