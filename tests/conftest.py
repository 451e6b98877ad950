"""Shared fixtures.  Compiled step maps are cached per process (stepmap.optim.stepmap.step_map)."""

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
