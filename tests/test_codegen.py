"""Code generation: staleness and generated-vs-symbolic equivalence."""

import importlib
import json

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from stepmap.symbolic import codegen
from stepmap.symbolic.model import t
from stepmap.symbolic.models import MODELS, VARIANTS

GENERATED = codegen.Path(__file__).resolve().parent.parent / "generated"




def test_manifest_hashes_match_fresh_models(built):
    manifest = json.loads((GENERATED / "MANIFEST.json").read_text())
    assert set(manifest["models"]) == set(VARIANTS)
    for module, model in built.items():
        gen = importlib.import_module(f"stepmap.generated.{module}")
        assert manifest["models"][module]["formulation_hash"] == model.formulation_hash(), module
        assert gen.FORMULATION_HASH == model.formulation_hash(), f"generated/{module}.py is stale"
        assert manifest["models"][module]["options"] == dict(VARIANTS[module][1])


def test_generated_modules_are_what_the_models_print_now(built):
    """Byte for byte what `stepmap codegen --check` compares (a printer change that keeps the
    formulation hash shows here): every generated/<module>.py is the text printed from its model."""
    stale = [module for module, model in built.items()
             if codegen.module_source(model, module) != (GENERATED / f"{module}.py").read_text()]
    assert not stale, f"stale generated modules (run `stepmap codegen`): {stale}"


def test_manifest_records_versions():
    manifest = json.loads((GENERATED / "MANIFEST.json").read_text())
    assert manifest["sympy"] == sp.__version__
    assert manifest["casadi"] == ca.__version__
    assert manifest["generator"] == codegen.GENERATOR


def test_hash_changes_with_the_formulation():
    a = MODELS["hopper"]()
    b = MODELS["hopper"](switch="ldot")
    assert a.formulation_hash() != b.formulation_hash()
    assert a.formulation_hash() == MODELS["hopper"]().formulation_hash()


def _outs(res):
    return res if isinstance(res, tuple) else (res,)


def _random_point(syms, rng):
    return {s: rng.uniform(0.2, 1.2) for s in syms}


@pytest.mark.parametrize("module", list(VARIANTS))
def test_generated_functions_equal_symbolic_values_and_jacobians(module, built, rng):
    """Every generated function against lambdified SymPy, values and Jacobians, at random points."""
    model = built[module]
    gen = importlib.import_module(f"stepmap.generated.{module}")
    fns = gen.build()
    specs = {s.name: s for s in codegen.function_specs(model)}
    assert set(specs) == set(fns)
    for name, spec in specs.items():
        syms = [s for _, group in spec.inputs for s in group]
        exprs = [e for _, out in spec.outputs for e in out]
        if not exprs:
            continue
        point = _random_point(syms, rng)
        args = [np.array([point[s] for s in group], dtype=float) for _, group in spec.inputs]
        got = np.concatenate([np.asarray(o, dtype=float).ravel() for o in _outs(fns[name](*args))])
        values = [point[s] for s in syms]
        want = np.array(sp.lambdify(syms, exprs, "numpy", cse=True)(*values), dtype=float).ravel()
        ok = np.isfinite(want)
        np.testing.assert_allclose(got[ok], want[ok], rtol=1e-10, atol=1e-10, err_msg=f"{module}.{name}")
        # Jacobian with respect to the first input group, symbolically vs CasADi AD
        first = spec.inputs[0][1]
        if not first:
            continue
        # (a Max/Min guard differentiates to Heaviside and then DiracDelta: zero at a random point)
        J_sym = sp.Matrix(exprs).jacobian(sp.Matrix(first)).replace(sp.DiracDelta, lambda *a: sp.S.Zero)
        J_sym = np.array(sp.lambdify(syms, J_sym, "numpy", cse=True)(*values), dtype=float).reshape(len(exprs), -1)
        sx = [ca.SX.sym(g, len(grp)) for g, grp in spec.inputs]
        out = ca.vertcat(*_outs(fns[name](*sx)))
        J_ad = ca.Function("J", sx, [ca.jacobian(out, sx[0])])(*args)
        J_ad = np.asarray(J_ad, dtype=float)
        okj = np.isfinite(J_sym)
        np.testing.assert_allclose(J_ad[okj], J_sym[okj], rtol=1e-8, atol=1e-8, err_msg=f"d {module}.{name}")


def test_check_passes_on_the_committed_hopper_and_detects_a_stale_file(tmp_path):
    """(CI runs the full `stepmap codegen --check`; this checks the checker on one model.)"""
    assert codegen.check(GENERATED, only="hopper") == []
    codegen.generate(tmp_path, only="hopper")
    target = tmp_path / "hopper.py"
    target.write_text(target.read_text().replace("DO NOT EDIT", "edited"))
    assert codegen.check(tmp_path, only="hopper") == ["hopper.py"]


def test_generated_phase_time_symbol_is_the_model_t():
    assert t == sp.Symbol("t", real=True)
