"""One side of ``stepmap bench --ab``: a process that times one revision's step map.

Run as a script (``python ab_worker.py``) from a folder that holds the revision's package as
``stepmap/`` (``git archive`` of the revision, see :mod:`stepmap.tools.ab`), or from any other
folder for the installed package.  It imports nothing of the package's but its step map, so that
it runs against revisions whose modules were laid out differently; it is copied beside the
revision's tree because that revision need not have this file.

Protocol: one JSON object per line on stdin, one JSON reply per line on stdout (everything the
package prints goes to stderr).  Commands (``op``):

* ``setup`` (``model``, ``inputs``: an .npz with X and U; optional ``options``: the built-in model's
  options, ``warm``: rows of the warm-up batch, default 300): load and compile the step map, warm it up;
* ``batch``: seconds for one ``F.batch(X, U)``;
* ``single`` (``n``): seconds for ``F(X[i], U[i])``, i < n;
* ``results`` (``out``): save the batch's next states, failure codes, outputs and phase durations
  to the .npz ``out``;
* ``library`` (``out``): the compiled library of the single step and its function's name; writes
  the rows (x, u, p) of the inputs as doubles to ``out`` for :file:`ab_driver.c` (the run that
  callgrind counts, :func:`stepmap.tools.ab.instructions_per_step`).
"""

import json
import sys
import time

import numpy as np


def load_step_map():
    """``step_map`` of the package found first on the path, in any of its layouts."""
    try:
        from stepmap.optim.core.step_map import step_map
    except ImportError:
        from stepmap.optim.stepmap import step_map  # before the layer folders (46ce775)
    return step_map


def library_path(F) -> str:
    """The file of the compiled single-step library, once compiled: an ``Evaluator`` with a
    ``library`` path (compiling in the background first, since the first-use change), or the
    compiled function itself with its ctypes library (before)."""
    if hasattr(F, "wait_for_compilation"):
        F.wait_for_compilation()
    single = F._fast["single"]
    if getattr(single, "library", None) is not None:
        return str(single.library)
    return single._lib._name


def serve(replies) -> None:
    step_map = load_step_map()
    F = X = U = None
    for line in sys.stdin:
        cmd = json.loads(line)
        op = cmd["op"]
        if op == "setup":
            import stepmap

            data = np.load(cmd["inputs"])
            X, U = data["X"], data["U"]
            t0 = time.perf_counter()
            F = step_map(cmd["model"], **cmd.get("options", {}))
            warm = int(cmd.get("warm", 300))
            if warm:
                F.batch(X[:warm], U[:warm])
                F(X[0], U[0])
            reply = {"package": stepmap.__file__, "seconds": time.perf_counter() - t0}
        elif op == "batch":
            t0 = time.perf_counter()
            F.batch(X, U)
            reply = {"seconds": time.perf_counter() - t0}
        elif op == "single":
            n = int(cmd["n"])
            t0 = time.perf_counter()
            for i in range(n):
                F(X[i], U[i])
            reply = {"seconds": time.perf_counter() - t0}
        elif op == "library":
            p = F.parameters() if hasattr(F, "parameters") else F.model.parameter_vector()
            rows = np.c_[X, U, np.repeat(np.atleast_2d(p), len(X), axis=0)]
            rows.astype(np.float64).tofile(cmd["out"])
            reply = {"path": library_path(F), "function": F.function.name()}
        elif op == "results":
            b = F.batch(X, U)
            np.savez(cmd["out"], next_state=b.next_state, failure=b.failure, outputs=b.outputs,
                     durations=b.durations)
            reply = {}
        else:
            reply = {"error": f"unknown op {op!r}"}
        replies.write(json.dumps(reply) + "\n")
        replies.flush()


if __name__ == "__main__":
    replies, sys.stdout = sys.stdout, sys.stderr
    serve(replies)
