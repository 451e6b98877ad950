"""Write the API reference pages from the front doors, called by conf.py before Sphinx reads its
sources: ``stepmap.optim.__all__`` grouped by layer; ``stepmap.load_model`` with the vocabulary
every result shares (``Status``, ``Failure``, the errors); the result classes, found by what
they are (a class of ``stepmap.optim`` with a ``status`` and an ``ok``), so a result added or
moved is listed without editing this file; ``stepmap.symbolic``'s model builder; and the
animations of ``stepmap.tools.animate`` with the command's parser."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from pathlib import Path

LAYERS = {
    "core": "Step maps, limit cycles and motion (thesis 2.3-2.4, 4.2-4.3, 5.2, 6.2)",
    "infra": "Tables on disk and parallel jobs",
    "learning": "Datasets, surrogates and networks (4.4.3.3, 7.3-7.4)",
    "control": "OCLF and fitted policies (2.4, 3.3, 4.3-4.4, 6.5-6.6)",
    "agility": "ROAs, funnels and RRT (5.4, 6.5.2)",
    "planning": "Stepping-stone MPC (7.3-7.4)",
    "studies": "Robustness studies (2.5, 3.5, 4.4.3.5)",
}

SYMBOLIC = ("ModelBuilder", "model.PhaseBuilder", "Model", "ModelError", "drawing.declare")
#: stepmap's own front door and the vocabulary of every result
PACKAGE = ("stepmap.load_model", "stepmap.errors.InputError", "stepmap.errors.DamagedFileError")
#: enums, documented with their members (an autosummary stub would list str's and int's methods)
ENUMS = ("stepmap.status.Status", "stepmap.failures.Failure")
ANIMATION = ("animate_trajectory", "animate_funnel", "animate_stepping_stones", "stepping_stone_run", "output_path")


def _layer(obj) -> str:
    parts = obj.__module__.split(".")
    return parts[2] if len(parts) > 3 and parts[:2] == ["stepmap", "optim"] else "core"


def _autosummary(names) -> list[str]:
    return [".. autosummary::", "   :toctree: generated", ""] + [f"   {n}" for n in names] + [""]


def _title(text: str, underline: str = "=") -> list[str]:
    return [text, underline * len(text), ""]


def optim_page() -> str:
    so = importlib.import_module("stepmap.optim")
    groups: dict[str, list[str]] = {k: [] for k in LAYERS}
    for name in so.__all__:
        groups.setdefault(_layer(getattr(so, name)), []).append(name)
    lines = _title("stepmap.optim") + [
        ".. automodule:: stepmap.optim", "   :no-members:", "", ".. currentmodule:: stepmap.optim", "",
        "Every name below is importable as ``stepmap.optim.NAME`` (``import stepmap.optim as so``).", ""]
    for layer, names in groups.items():
        if names:
            lines += _title(f"{layer}: {LAYERS.get(layer, '')}", "-") + _autosummary(sorted(names))
    return "\n".join(lines)


def result_classes() -> list[str]:
    """The dotted names of the result classes of ``stepmap.optim``: classes defined in one of its
    modules with an ``ok`` property and a ``status`` (a field or a property), except those of the
    front door (``stepmap.optim.__all__``, documented on its page)."""
    so = importlib.import_module("stepmap.optim")
    front = {id(getattr(so, n)) for n in so.__all__}
    found = set()
    for info in pkgutil.walk_packages(so.__path__, "stepmap.optim."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if (inspect.isclass(obj) and obj.__module__ == info.name and not name.startswith("_")
                    and isinstance(inspect.getattr_static(obj, "ok", None), property)
                    and ("status" in getattr(obj, "__dataclass_fields__", {}) or hasattr(obj, "status"))
                    and id(obj) not in front):
                found.add(f"{info.name}.{name}")
    return sorted(found, key=lambda n: (n.rsplit(".", 1)[1].lower(), n))


def package_page() -> str:
    lines = _title("stepmap: loading a model, statuses and failures") + [
        "``stepmap.load_model`` turns any model -- a built-in name, a user's file or module, a frozen",
        "declaration -- into the object every function of ``stepmap.optim`` takes.  Every result says how",
        "it ended with one :class:`~stepmap.status.Status` (``result.ok`` is ``status is Status.SOLVED``);",
        "a step that fails says why with one :class:`~stepmap.failures.Failure` code.  Bad input raises",
        ":class:`~stepmap.errors.InputError` (a ``ValueError``), which the command line reports as one line",
        "and exit code 2.", ""] + _autosummary(PACKAGE)
    for enum in ENUMS:
        lines += [f".. autoclass:: {enum}", "   :members:", "   :undoc-members:", ""]
    lines += _title("Results", "-") + [
        "The classes a solve, a plan or a fit returns: each has a ``status`` and an ``ok`` property, and",
        "most an ``as_json()`` for the reports.  The front door's own results are on the",
        ":doc:`stepmap.optim <optim>` page (:class:`~stepmap.optim.StepResult`,",
        ":class:`~stepmap.optim.LimitCycle`, :class:`~stepmap.optim.Continuation`).", ""] + _autosummary(result_classes())
    return "\n".join(lines)


def symbolic_page() -> str:
    lines = _title("stepmap.symbolic") + [
        ".. automodule:: stepmap.symbolic.model", "   :no-members:", "", ".. currentmodule:: stepmap.symbolic", ""]
    lines += _title("Declaring a model", "-") + _autosummary(SYMBOLIC)
    lines += _title("How a model draws itself", "-") + [
        ".. automodule:: stepmap.symbolic.drawing", "   :no-members:", ""]
    return "\n".join(lines)


def tools_page() -> str:
    lines = _title("stepmap.tools: animations and the command") + [
        ".. automodule:: stepmap.tools.animate", "   :no-members:", "",
        ".. currentmodule:: stepmap.tools.animate", ""] + _autosummary(ANIMATION)
    lines += _title("The command's parser", "-") + [
        ".. currentmodule:: stepmap.tools.cli", "",
        "The :doc:`command-line reference <../cli>` is generated from it.", ""] + _autosummary(("parser", "main"))
    return "\n".join(lines)


PAGES = {"stepmap": package_page, "optim": optim_page, "symbolic": symbolic_page, "tools": tools_page}


def write(folder: Path) -> None:
    folder.mkdir(exist_ok=True)
    index = "\n".join(_title("API reference") + [
        "Generated from the front doors: ``stepmap.load_model`` and the results, ``stepmap.optim.__all__``,",
        "the model builder of ``stepmap.symbolic``, and the animations of ``stepmap.tools``.", "",
        ".. toctree::", "   :maxdepth: 1", ""] + [f"   {name}" for name in PAGES] + [""])
    for name, text in (("index.rst", index), *((f"{n}.rst", page()) for n, page in PAGES.items())):
        path = folder / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
