"""Test-only stand-in for the public ``stepmap.load_model`` on a frozen user model.

Prints the model with the codegen's own printer, executes the text as a module and wraps it in
the optim ``Model``, as ``stepmap codegen`` and ``load_model`` do for the built-in models.
(At merge, replace the uses of :func:`load_user_model` by ``stepmap.load_model``.)
"""

from __future__ import annotations

import types

from stepmap.optim.core.model import Model
from stepmap.symbolic import codegen


def load_user_model(frozen_model) -> Model:
    """The generated, loaded optim model of a frozen symbolic model (``ModelBuilder.freeze()``)."""
    module = f"user_{frozen_model.name}_{frozen_model.formulation_hash()[:12]}"
    source = codegen.module_source(frozen_model, module)
    mod = types.ModuleType(module)
    exec(compile(source, f"<generated {module}>", "exec"), mod.__dict__)
    return Model(name=frozen_model.name, module=module, meta=mod.META, functions=mod.build())
