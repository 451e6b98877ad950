"""Write the API reference pages from the front doors: ``stepmap.optim.__all__`` (grouped by
layer) and ``stepmap.symbolic``'s model builder.  Called by conf.py before Sphinx reads sources."""

from __future__ import annotations

import importlib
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


def _layer(obj) -> str:
    parts = obj.__module__.split(".")
    return parts[2] if len(parts) > 3 and parts[:2] == ["stepmap", "optim"] else "core"


def optim_page() -> str:
    so = importlib.import_module("stepmap.optim")
    groups: dict[str, list[str]] = {k: [] for k in LAYERS}
    for name in so.__all__:
        groups.setdefault(_layer(getattr(so, name)), []).append(name)
    lines = ["stepmap.optim", "=============", "",
             ".. automodule:: stepmap.optim", "   :no-members:", "", ".. currentmodule:: stepmap.optim", "",
             "Every name below is importable as ``stepmap.optim.NAME`` (``import stepmap.optim as so``).", ""]
    for layer, names in groups.items():
        if not names:
            continue
        title = f"{layer}: {LAYERS.get(layer, '')}"
        lines += [title, "-" * len(title), "", ".. autosummary::", "   :toctree: generated", ""]
        lines += [f"   {n}" for n in sorted(names)] + [""]
    return "\n".join(lines)


def symbolic_page() -> str:
    lines = ["stepmap.symbolic", "================", "",
             ".. automodule:: stepmap.symbolic.model", "   :no-members:", "", ".. currentmodule:: stepmap.symbolic", "",
             "Declaring a model", "-----------------", "", ".. autosummary::", "   :toctree: generated", ""]
    lines += [f"   {n}" for n in SYMBOLIC] + ["", "How a model draws itself", "------------------------", "",
                                               ".. automodule:: stepmap.symbolic.drawing", "   :no-members:", ""]
    return "\n".join(lines)


def write(folder: Path) -> None:
    folder.mkdir(exist_ok=True)
    index = "\n".join(["API reference", "=============", "",
                       "Generated from the front doors: ``stepmap.optim.__all__`` and the model builder of",
                       "``stepmap.symbolic``.", "", ".. toctree::", "   :maxdepth: 1", "", "   optim", "   symbolic", ""])
    for name, text in (("index.rst", index), ("optim.rst", optim_page()), ("symbolic.rst", symbolic_page())):
        path = folder / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
