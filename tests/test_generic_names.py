"""Generic code knows no model (issue 24, docs/architecture.md): no module under ``optim/`` or
``tools/`` names a built-in model's section state, control or output.

The names are read from the generated META of every built-in model (``model_names()``), with the
next-state columns ``next_<state>`` of the datasets.  A module *names* one where a string in its
code (not a docstring, not a comment) holds it as a whole identifier (``"xdot"``, ``f"... {xdot} ..."``,
``"xdot < 0"``, but not ``"xdot_ref"``), or where a keyword argument is called by it
(``dict(mcot=...)``).  What is model-specific is declared in the model and read from its META.

Three allow-lists, each entry with its reason; an entry that no longer matches anything is
reported, so that the lists shrink as modules become generic:

* :data:`MODEL_SPECIFIC`: modules about particular models by design (the thesis's reports and
  references);
* :data:`PLANNING_PENDING`: modules that issue 24's planning items make generic on another branch;
* :data:`OTHER_MEANING`: (module, word) pairs where the word names something else.
"""

import ast
import re
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ("optim", "tools")

#: modules about particular models by design, and why
MODEL_SPECIFIC = {
    "optim/core/reference.py": "independent scipy references of each built-in model's step (test oracles)",
    "optim/control/walker_control.py": "the mid-stance walkers' controllers of ch. 2-3, by their declared names",
    "optim/studies/walker_robustness.py": "the mid-stance walkers' terrain study of ch. 2-3",
    "tools/bench.py": "times the thesis's workloads on the built-in models beside their baselines",
    "tools/experiments/fixed_points.py": "reproduces ch. 2-3's fixed points and the hopper's cycles (thesis report)",
    "tools/experiments/walkers.py": "reproduces ch. 2-3's walker figures and tables (thesis report)",
    "tools/experiments/hopper_policy.py": "reproduces ch. 4's hopper policies (thesis report)",
    "tools/experiments/peer_solutions.py": "the published SNOPT solutions of the hopper's OCLF (data/peer)",
    "tools/experiments/peer_oclf.py": "reproduces ch. 4's comparison with the published OCLF solutions (thesis report)",
    "tools/experiments/funnels.py": "reproduces ch. 5's hopper funnels, Tables I-III (thesis report)",
    "tools/experiments/rrt.py": "reproduces ch. 6's hopper RRT (thesis report)",
    "tools/experiments/surrogate.py": "reproduces ch. 7's hopper dataset and surrogate, 7.4.1-7.4.2 (thesis report)",
    "tools/experiments/stepping_stones.py": "reproduces ch. 7's hopper stepping-stone runs, 7.4.3 (thesis report)",
}
#: modules the planning items of issue 24 (1, 2 and 5, branch planning) make generic; remove each
#: when its generic version lands
PLANNING_PENDING: dict[str, str] = {}     # empty since the planning branch made them generic
#: (module, word): a word that is a built-in model's name but names something else there
OTHER_MEANING = {
    ("optim/core/step_map.py", "y"): "the generated functions' output vector is called y (codegen)",
    ("optim/core/step_map.py", "P"): "a batch's parameter matrix P (one row of parameters per step)",
    ("optim/core/shooting.py", "y"): "the generated functions' output vector is called y (codegen)",
    ("optim/control/oclf/transcription.py", "P"): "the OCLF NLP's parameter vector P (x_k, x*, S, ...)",
    ("optim/learning/neural.py", "y"): "an MLP's CasADi output is called y",
    ("optim/learning/surrogate.py", "y"): "a least-squares fit's targets y (X beta = y)",
    ("optim/planning/interface.py", "foothold"): "the planning declaration's role 'foothold' (which output it is)",
}
#: a whole identifier inside a string
IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


@lru_cache(maxsize=1)
def built_in_names() -> frozenset[str]:
    """The section states, controls and outputs every built-in model declares (from its META),
    and the dataset columns ``next_<state>``."""
    from stepmap.optim.core.model import builtin_model, model_names

    names = set()
    for name in model_names():
        m = builtin_model(name)
        names |= {*m.state_names, *m.control_names, *m.output_names, *(f"next_{s}" for s in m.state_names)}
    return frozenset(names)


def named(source: str, banned) -> list[tuple[int, str]]:
    """(line, name) of every banned name the code of ``source`` holds: as a whole identifier in a
    string that is not a docstring, or as a keyword argument's name."""
    tree = ast.parse(source)
    docstrings = {id(n.value) for n in ast.walk(tree)
                  if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant) and isinstance(n.value.value, str)}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            found += [(node.lineno, w) for w in IDENTIFIER.findall(node.value) if w in banned]
        elif isinstance(node, ast.keyword) and node.arg in banned:
            found.append((node.value.lineno, node.arg))
    return found


def _modules() -> list[str]:
    return sorted(str(p.relative_to(ROOT)) for folder in FOLDERS for p in (ROOT / folder).rglob("*.py"))


def _hits() -> dict[str, list[tuple[int, str]]]:
    banned = built_in_names()
    return {rel: named((ROOT / rel).read_text(), banned) for rel in _modules()}


def test_generic_code_names_no_built_in_model_quantity():
    """No module under optim/ or tools/ (but those listed with their reason) names a built-in
    model's section state, control or output."""
    bad = [f"{rel}:{line} {word!r}" for rel, hits in _hits().items()
           if rel not in MODEL_SPECIFIC and rel not in PLANNING_PENDING
           for line, word in hits if (rel, word) not in OTHER_MEANING]
    assert not bad, f"built-in model names in generic modules: {bad}"


def test_every_allowance_is_still_needed():
    """Each listed module still names a built-in model (else it is generic now: drop it from the
    list), and each (module, word) still occurs; entries for modules another branch adds are
    checked once the module is here."""
    hits = _hits()
    stale = [rel for rel in (*MODEL_SPECIFIC, *PLANNING_PENDING) if rel in hits and not hits[rel]]
    stale += [f"{rel} {word!r}" for rel, word in OTHER_MEANING
              if rel in hits and word not in {w for _, w in hits[rel]}]
    assert not stale, f"allowances no longer needed: {stale}"
    assert all((ROOT / rel).exists() for rel in MODEL_SPECIFIC)


@pytest.mark.parametrize("source, expected", [
    ('CONTROLS = ("theta", "Pb", "Pt")', {"theta", "Pb", "Pt"}),
    ('raise ValueError(f"{x} is not xdot < 0")', {"xdot"}),
    ('row = dict(mcot=1.0)', {"mcot"}),
    ('def f():\n    """theta and xdot, in a docstring."""\n    return "theta_ref", "xdotted"  # theta', set()),
])
def test_the_check_sees_a_name_where_there_is_one(source, expected):
    """The check finds names in strings, f-strings and keyword arguments, and not in docstrings,
    comments or longer identifiers (a regression guard on the check)."""
    assert {w for _, w in named(source, built_in_names())} == expected


def test_the_names_come_from_every_built_in_model():
    names = built_in_names()
    assert {"xdot", "theta", "Pb", "Pt", "mcot", "next_xdot"} <= names            # the hoppers
    assert {"theta_dot", "phi_minus", "P", "push_off_work", "speed"} <= names     # the walkers
    assert "tau" in names                                                         # the compass gait
