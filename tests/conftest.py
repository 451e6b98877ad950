"""Shared fixtures.  Compiled step maps are cached per process (stepmap.optim.core.step_map.step_map)."""

import os

import numpy as np
import pytest

os.environ.setdefault("STEPMAP_PROGRESS", "0")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def built():
    """Every model variant built from its SymPy declaration (slow: once per session)."""
    from stepmap.symbolic.models import MODELS, VARIANTS

    return {module: MODELS[name](**opts) for module, (name, opts) in VARIANTS.items()}


@pytest.fixture(scope="session")
def table_ii_library():
    """The five limit cycles of thesis Table II (5.5.3) with their ROA estimates (5.4.3), without
    actuator bounds, energy-switched forces (serial: ~10 s)."""
    from stepmap.tools.experiments.funnels import TABLE_II, hopper_library

    lib = hopper_library(TABLE_II)
    lib.estimate_roas()
    return lib


@pytest.fixture(scope="session")
def thesis_dataset():
    """The 100,000 steps of thesis 7.4.2.1 (exact map, in this process: ~1 s)."""
    from stepmap.tools.experiments.surrogate import thesis_dataset

    return thesis_dataset()


@pytest.fixture(scope="session")
def planning_fit(thesis_dataset):
    from stepmap.optim.learning.surrogate import fit_planning_surrogate

    return fit_planning_surrogate(thesis_dataset, seed=0)


@pytest.fixture(scope="session")
def classifier(thesis_dataset):
    from stepmap.optim.learning.feasibility import fit_success_classifier

    return fit_success_classifier(thesis_dataset, seed=0)


@pytest.fixture
def renders_from_data(tmp_path):
    """``check(name, out)``: the report of target ``name`` computed into folder ``out`` is rendered
    again from a copy of its ``data.json`` alone, in a fresh folder and another context, and must
    give the same Markdown."""
    import shutil

    from stepmap.tools.reproduce import Context, render_target

    def check(name, out):
        fresh = tmp_path / "rendered-again" / name
        fresh.mkdir(parents=True)
        shutil.copy(out / "data.json", fresh / "data.json")
        again = render_target(name, Context(out=fresh, quick=False, seed=99))
        assert (fresh / "report.md").read_text() == (out / "report.md").read_text()
        return again

    return check
