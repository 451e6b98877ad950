"""The typed, versioned META (meta.py): every generated module's META parses into the schema and
back, a wrong, missing or unknown field or another schema version is refused naming it, and
nothing under optim/ or tools/ reads META by string key."""

import ast
import copy
import importlib
import types
from pathlib import Path

import pytest

from stepmap.errors import InputError
from stepmap.meta import SCHEMA_VERSION, DeclaredPhase, ModelMeta
from stepmap.optim.core.model import GeneratedModel, builtin_model, manifest

ROOT = Path(__file__).resolve().parent.parent
MODULES = sorted(manifest()["models"])
EXAMPLES = sorted((ROOT / "examples" / "models").glob("*.py"))


@pytest.mark.parametrize("module", MODULES)
def test_every_generated_meta_parses_into_the_schema_and_back(module):
    raw = importlib.import_module(f"stepmap.generated.{module}").META
    meta = ModelMeta.from_dict(raw, module)
    assert meta.to_dict() == raw                    # nothing lost, nothing added
    m = builtin_model(manifest()["models"][module]["model"], **manifest()["models"][module]["options"])
    assert isinstance(m.meta, ModelMeta) and m.meta == meta
    assert all(isinstance(ph, DeclaredPhase) for ph in meta.phases)
    assert m.state_names == tuple(q["name"] for q in raw["section"])
    assert meta.formulation_hash == manifest()["models"][module]["formulation_hash"]


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_the_examples_models_meta_parses_into_the_schema_and_back(path):
    from stepmap.models import declaration
    from stepmap.symbolic.codegen import metadata

    meta = metadata(declaration(str(path)))
    assert ModelMeta.from_dict(meta.to_dict(), path.name) == meta


def _hopper_meta() -> dict:
    return copy.deepcopy(importlib.import_module("stepmap.generated.hopper").META)


def _refused(raw, *words):
    with pytest.raises(InputError) as err:
        ModelMeta.from_dict(raw, "hopper.py")
    msg = str(err.value)
    assert "hopper.py" in msg and "stepmap codegen" in msg, msg
    for w in words:
        assert w in msg, (w, msg)
    return msg


def test_another_schema_version_or_none_is_refused_with_how_to_regenerate():
    raw = _hopper_meta()
    del raw["schema_version"]
    _refused(raw, "schema version None", "predates versions", f"version {SCHEMA_VERSION}")
    raw["schema_version"] = SCHEMA_VERSION + 1
    _refused(raw, f"schema version {SCHEMA_VERSION + 1}")


def test_a_wrong_missing_or_unknown_field_is_refused_naming_it():
    raw = _hopper_meta()
    raw["phases"][1]["events"][0]["terminal"] = "no"
    _refused(raw, "META.phases[1].events[0].terminal", "True or False")
    raw = _hopper_meta()
    del raw["phases"][1]["events"][2]["doc"]
    _refused(raw, "META.phases[1].events[2].doc", "missing")
    raw = _hopper_meta()
    raw["phases"][0]["max_steps"] = 3
    _refused(raw, "META.phases[0]", "unknown field", "max_steps")
    raw = _hopper_meta()
    raw["controls"][0]["bounds"] = [0.0]
    _refused(raw, "META.controls[0].bounds", "2 entries")
    raw = _hopper_meta()
    raw["phases"][1]["steps_per_scale"] = 5.5
    _refused(raw, "META.phases[1].steps_per_scale", "an integer")
    raw = _hopper_meta()
    del raw["formulation_hash"]
    _refused(raw, "META.formulation_hash", "missing")


def test_cross_references_that_do_not_hold_are_refused():
    raw = _hopper_meta()
    raw["phases"][1]["path_failures"] = ["BELOW_GROUND", "NO_SUCH_CODE"]
    raw["defaults"]["S"] = {"xdot": 1.0, "z": 2.0}
    raw["defaults"]["free_controls"] = ["tilt"]
    raw["drawing"]["anchor"] = "head"
    raw["phases"][1]["events"][2]["terminal"] = False
    raw["phases"][2]["final_states"] = [0, 9]
    raw["planning"]["placement"] = "tilt_angle"
    raw["section_outputs"] = ["apex_time"]
    msg = _refused(raw, "NO_SUCH_CODE", "defaults S", "tilt", "head", "exactly one terminal event", "[9]",
                   "planning controls names ['tilt_angle']", "section_outputs names ['apex_time']")
    assert "does not hold together" in msg


def test_optional_sections_are_left_out_at_their_default():
    raw = importlib.import_module("stepmap.generated.compass_gait").META
    assert "failure_codes" not in raw and "defaults" not in raw
    meta = ModelMeta.from_dict(raw, "compass_gait")
    assert meta.failure_codes == () and meta.defaults.cost is None and meta.defaults.free_controls == ()
    closed = next(ph for ph in ModelMeta.from_dict(_hopper_meta(), "hopper").phases if not ph.is_numeric)
    assert closed.events == () and closed.max_duration is None and "events" not in closed.to_dict()


def test_a_generated_module_of_another_schema_version_is_refused_on_load():
    raw = _hopper_meta()
    del raw["schema_version"]
    old = types.SimpleNamespace(META=raw, build=dict, __name__="old_hopper")
    with pytest.raises(InputError, match="stepmap codegen"):
        GeneratedModel.from_module(old)


# -- no numerics read META by string key ------------------------------------------------------------
#: keys that only META has (the phase schedule, events, failures): a string subscript with one of
#: them under optim/ or tools/ is a META look-up by string ("exit_failures" is also a generated function's name)
META_ONLY_KEYS = {"phases", "events", "final_states", "transition_failures", "path_failures", "path_outputs",
                  "max_duration", "steps_per_scale", "timeout_failure", "terminal", "once", "has_reset",
                  "entry_failures", "quadratures", "section_doc", "failure_codes"}


def meta_string_reads(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, text) of every ``x.meta[...]``, ``x.meta.get(...)``, ``META[...]`` and string
    subscript with a META-only key in ``tree``."""
    def is_meta(node) -> bool:
        return (isinstance(node, ast.Attribute) and node.attr in ("meta", "META")) or \
            (isinstance(node, ast.Name) and node.id == "META")

    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and (is_meta(node.value) or (
                isinstance(node.slice, ast.Constant) and node.slice.value in META_ONLY_KEYS)):
            found.append((node.lineno, ast.unparse(node)))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get" \
                and is_meta(node.func.value):
            found.append((node.lineno, ast.unparse(node)))
    return found


@pytest.mark.parametrize("package", ["optim", "tools"])
def test_no_module_under_optim_or_tools_reads_meta_by_string_key(package):
    bad = [f"{p.relative_to(ROOT)}:{line}: {text}" for p in sorted((ROOT / package).rglob("*.py"))
           for line, text in meta_string_reads(ast.parse(p.read_text()))]
    assert not bad, "read META by attribute (stepmap.meta): " + "; ".join(bad)


def test_the_string_key_check_sees_the_old_reads():
    old = ('m.meta["phases"]\nph["kind"] == "numeric"\nmodel.meta.get("drawing")\nfor e in ph["events"]: pass\n'
           'table.metadata["model"]\nmeta = load(); meta["model"]\n')
    found = sorted(text for _, text in meta_string_reads(ast.parse(old)))
    assert found == ["m.meta['phases']", "model.meta.get('drawing')", "ph['events']"]
