"""``stepmap bench --ab REV``: this checkout's step map against another git revision's, in one run.

Each side is a process of its own (:mod:`stepmap.tools.ab_worker`) that imports one revision's
package: this checkout's (a link to it) or ``git archive REV`` extracted into a temporary folder.
Both get the same inputs (20,000 perturbed hopper steps by default); the parent asks them in
turn (A B B A ...), so that a change of the machine's load hits both alike, and keeps each
side's best of ``rounds``.  Ratios are this checkout / the revision.  With ``callgrind`` each side
calls its compiled single-step function on the same rows from a small C driver
(:file:`ab_driver.c`) under ``valgrind --tool=callgrind``, counting the instructions executed inside
that function only: a figure that the load does not change.  Nothing is asserted; the figures are measured here, now.

A saved baseline instead of a revision: ``--ab FILE.json`` (a ``stepmap bench --json`` output)
gives the ratios of this run's figures to the file's (taken at another time: only as good as the
two loads were alike).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

#: the revision the issue measured the regression against (62-67k hopper steps/s batched)
AB_BASELINE = "46ce775"
#: the step map before guards were armed (integrate/7, issue 25 items 1 and 5): the numbers every
#: built-in model keeps (:func:`compare_results`)
ENGINE_BASELINE = "6f6313c"
#: single steps each side makes under callgrind (only the compiled function's instructions count)
CALLGRIND_STEPS = 2000


def hopper_inputs(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Apex states and controls around the {5, 1.3} cycle (the ROA of thesis 4.4.2)."""
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(4.0, 6.0, n), rng.uniform(1.0, 1.6, n)]
    U = np.c_[rng.uniform(0.25, 0.42, n), rng.uniform(0, 1500, n), rng.uniform(0, 1500, n)]
    return X, U


def package_root() -> Path:
    """The folder of the ``stepmap`` package this process runs (the repository's root)."""
    import stepmap

    return Path(stepmap.__file__).resolve().parent


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(package_root()), *args], check=False, capture_output=True, text=True)


def is_checkout() -> bool:
    """Whether this package is a git checkout (with git on the PATH)."""
    return shutil.which("git") is not None and _git("rev-parse", "HEAD").returncode == 0


def describe_checkout() -> str:
    """``HEAD <hash>``, with ``+ uncommitted changes`` when the working tree differs from it."""
    head = _git("rev-parse", "--short", "HEAD")
    if head.returncode:
        return f"{package_root()} (not a git checkout)"
    dirty = _git("status", "--porcelain", "--untracked-files=no").stdout.strip()
    return f"HEAD {head.stdout.strip()}" + (" + uncommitted changes" if dirty else "")


def revision_tree(revision: str, folder: Path) -> Path:
    """``folder``/stepmap holding ``revision``'s files (``git archive``); returns ``folder``.

    Raises
    ------
    InputError
        When this package is not a git checkout, or ``revision`` names no commit in it.
    """
    if shutil.which("git") is None:
        raise InputError("--ab REV needs git on the PATH (or give a saved baseline FILE.json)")
    commit = _git("rev-parse", "--verify", "--quiet", f"{revision}^{{commit}}")
    if commit.returncode:
        raise InputError(f"--ab: {revision!r} is not a commit of the git checkout {package_root()} "
                         "(give a revision, e.g. 46ce775, or a saved baseline FILE.json)")
    target = folder / "stepmap"
    target.mkdir(parents=True)
    with tempfile.TemporaryFile() as archive:
        subprocess.run(["git", "-C", str(package_root()), "archive", commit.stdout.strip()], stdout=archive,
                       check=True)
        archive.seek(0)
        with tarfile.open(fileobj=archive) as tar:
            tar.extractall(target, filter="data")
    return folder


def checkout_tree(folder: Path) -> Path:
    """``folder``/stepmap linking to this checkout's package; returns ``folder``."""
    folder.mkdir(parents=True)
    (folder / "stepmap").symlink_to(package_root(), target_is_directory=True)
    return folder


class Worker:
    """A running :mod:`~stepmap.tools.ab_worker` for the package in ``folder``/stepmap (with
    ``environment`` added to this process's)."""

    def __init__(self, label: str, folder: Path, environment: dict | None = None):
        self.label, self.folder = label, folder
        self.script = folder / "ab_worker.py"
        shutil.copy(Path(__file__).with_name("ab_worker.py"), self.script)
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | dict(environment or {})
        self.process = subprocess.Popen([sys.executable, str(self.script)], cwd=folder, env=env, text=True,
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE)

    def ask(self, **command) -> dict:
        self.process.stdin.write(json.dumps(command) + "\n")
        self.process.stdin.flush()
        line = self.process.stdout.readline()
        if not line:
            raise RuntimeError(f"bench --ab: the worker for {self.label} ({self.folder}) exited "
                               f"(code {self.process.wait()}); its error is above")
        reply = json.loads(line)
        if "error" in reply:
            raise RuntimeError(f"bench --ab: {self.label}: {reply['error']}")
        return reply

    def close(self) -> None:
        self.process.stdin.close()
        self.process.wait(timeout=60)


def driver(folder: Path) -> Path | None:
    """:file:`ab_driver.c` compiled into ``folder`` (None without a C compiler)."""
    from ..optim.core.compile import compiler

    cc = compiler()
    if cc is None:
        return None
    exe = folder / "ab_driver"
    subprocess.run([cc, "-O2", str(Path(__file__).with_name("ab_driver.c")), "-o", str(exe), "-ldl"], check=True,
                   capture_output=True)
    return exe


def instructions_per_step(worker: Worker, exe: Path, calls: int = CALLGRIND_STEPS) -> float | None:
    """Instructions executed inside the worker's compiled single-step function per call, over
    ``calls`` calls on the rows of the shared inputs (callgrind, :file:`ab_driver.c`), or None
    without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    rows = worker.folder / "rows.bin"
    lib = worker.ask(op="library", out=str(rows))
    out = worker.folder / "callgrind.out"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--collect-atstart=no",
                    f"--toggle-collect={lib['function']}", str(exe), lib["path"], lib["function"], str(rows),
                    str(calls)], check=True, capture_output=True)
    for line in out.read_text().splitlines():
        if line.startswith(("summary:", "totals:")):
            return int(line.split()[1]) / calls
    raise RuntimeError(f"bench --ab: no instruction count in {out}")


@dataclass(frozen=True)
class RevisionComparison:
    """This checkout's step map beside a revision's on the same inputs (best of ``rounds``)."""

    revision: str
    checkout: str
    steps: int
    rounds: int
    batched: tuple[float, float]          # steps/s: (this checkout, the revision)
    single: tuple[float, float]
    instructions: tuple[float, float] | None
    max_next_state_difference: float      # over the steps both succeed in
    failure_disagreements: int            # steps whose failure codes differ

    def figures(self) -> dict:
        """The flat figures of ``stepmap bench`` (ratios: this checkout / the revision)."""
        out = {"ab_revision": self.revision, "ab_checkout": self.checkout, "ab_steps": self.steps,
               "ab_rounds": self.rounds,
               "ab_hopper_steps_per_s_batched": self.batched[0], "ab_hopper_steps_per_s_batched_revision": self.batched[1],
               "ab_hopper_batched_ratio": self.batched[0] / self.batched[1],
               "ab_hopper_steps_per_s_single": self.single[0], "ab_hopper_steps_per_s_single_revision": self.single[1],
               "ab_hopper_single_ratio": self.single[0] / self.single[1],
               "ab_max_next_state_difference": self.max_next_state_difference,
               "ab_failure_disagreements": self.failure_disagreements}
        if self.instructions is not None:
            out.update({"ab_hopper_instructions_per_step": self.instructions[0],
                        "ab_hopper_instructions_per_step_revision": self.instructions[1],
                        "ab_hopper_instructions_ratio": self.instructions[0] / self.instructions[1]})
        return out


def compare_revision(revision: str = AB_BASELINE, steps: int = 20_000, single: int = 2_000, rounds: int = 3,
                     callgrind: bool = False, model: str = "hopper") -> RevisionComparison:
    """Time this checkout's step map and ``revision``'s on the same perturbed hopper steps, in
    turn, in this run (see the module's docstring).

    Parameters
    ----------
    revision : str
        A git revision of this checkout.
    steps, single : int
        Batched steps per timing, and single steps per timing (the first ``single`` of them).
    rounds : int
        Timings per side; each side's best is kept.
    callgrind : bool
        Also count each side's instructions per step under callgrind (slow: minutes).
    model : str
        A built-in model both revisions have, with the hopper's state and controls.

    Returns
    -------
    RevisionComparison
        Rates, ratios and how far the two revisions' results differ.

    Examples
    --------
    >>> c = compare_revision("46ce775", steps=2000, single=200, rounds=1)   # doctest: +SKIP
    >>> c.figures()["ab_hopper_batched_ratio"]                              # doctest: +SKIP
    """
    checkout = describe_checkout()
    with tempfile.TemporaryDirectory(prefix="stepmap-ab-") as tmp:
        tmp = Path(tmp)
        X, U = hopper_inputs(steps)
        inputs = tmp / "inputs.npz"
        np.savez(inputs, X=X, U=U)
        workers = [Worker("this checkout", checkout_tree(tmp / "here")),
                   Worker(revision, revision_tree(revision, tmp / "revision"))]
        try:
            for w in workers:
                w.ask(op="setup", model=model, inputs=str(inputs))
            best = {"batch": [np.inf, np.inf], "single": [np.inf, np.inf]}
            for r in range(rounds):
                for op, extra in (("batch", {}), ("single", {"n": single})):
                    order = (0, 1) if r % 2 == 0 else (1, 0)
                    for i in order:
                        best[op][i] = min(best[op][i], workers[i].ask(op=op, **extra)["seconds"])
            for i, w in enumerate(workers):
                w.ask(op="results", out=str(tmp / f"results{i}.npz"))
            counts, exe = None, driver(tmp) if callgrind else None
            if exe is not None:
                counted = [instructions_per_step(w, exe) for w in workers]
                counts = None if None in counted else tuple(counted)
        finally:
            for w in workers:
                w.close()
        a, b = (np.load(tmp / f"results{i}.npz") for i in range(2))
        both = (a["failure"] == 0) & (b["failure"] == 0)
        diff = np.abs(a["next_state"][both] - b["next_state"][both])
        return RevisionComparison(revision, checkout, steps, rounds,
                          (steps / best["batch"][0], steps / best["batch"][1]),
                          (single / best["single"][0], single / best["single"][1]), counts,
                          float(diff.max()) if diff.size else float("nan"),
                          int(np.sum(a["failure"] != b["failure"])))


def compare_baseline(figures: dict, path: Path) -> dict:
    """Ratios of this run's ``figures`` to the same figures in a saved ``stepmap bench --json``
    output ``path`` (``baseline_<key>`` and ``<key>_over_baseline``), for the step rates.

    Raises
    ------
    InputError
        When ``path`` is not a JSON object of bench figures.
    """
    try:
        saved = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"--ab {path}: not a readable bench JSON file ({exc})") from None
    if not isinstance(saved, dict):
        raise InputError(f"--ab {path}: expected a JSON object of bench figures")
    keys = [k for k in ("hopper_steps_per_s_batched", "hopper_steps_per_s_single", "walker_steps_per_s_single")
            if isinstance(saved.get(k), (int, float)) and isinstance(figures.get(k), (int, float))]
    if not keys:
        raise InputError(f"--ab {path}: it has none of the step rates this run measured")
    out = {"ab_baseline_file": str(path)}
    for k in keys:
        out[f"baseline_{k}"] = saved[k]
        out[f"{k}_over_baseline"] = figures[k] / saved[k]
    return out


def built_in_models() -> dict[str, tuple[str, dict]]:
    """Every built-in model variant: generated module name -> (model name, options), from
    ``generated/MANIFEST.json``."""
    manifest = json.loads((package_root() / "generated" / "MANIFEST.json").read_text())
    return {name: (entry["model"], dict(entry["options"])) for name, entry in manifest["models"].items()}


def model_inputs(model, n: int, seed: int = 0, spread: float = 0.05,
                 ranges: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``n`` section states around the model's declared guess (each coordinate moved by up to
    ``spread`` of its size, at least ``spread``) and controls uniform in its declared control
    ranges, or in ``ranges`` (control name -> (low, high)) where given (the default value where
    a range is unbounded)."""
    rng = np.random.default_rng(seed)
    guess = model.state_guess
    X = guess + spread * np.maximum(np.abs(guess), 1.0) * rng.uniform(-1, 1, (n, model.nx))
    U = np.repeat(model.control_vector()[None, :], n, axis=0)
    for j, name in enumerate(model.control_names):
        lo, hi = dict(model.defaults.control_ranges, **(ranges or {})).get(name, (-np.inf, np.inf))
        if np.isfinite(lo) and np.isfinite(hi):
            U[:, j] = rng.uniform(lo, hi, n)
    return X, U


@dataclass(frozen=True)
class Agreement:
    """This checkout's step map beside a revision's on the same steps of one model."""

    revision: str
    model: str
    steps: int
    successes: int                        # steps both succeed in
    failure_disagreements: int            # steps whose failure codes differ
    max_difference: float                 # next states, outputs and durations, relative to max(1, |value|)


def compare_results(revision: str, name: str, steps: int = 60, seed: int = 0, ranges: dict | None = None,
                    baseline_options: dict | None = None) -> Agreement:
    """Step the built-in model variant ``name`` (a generated module, :func:`built_in_models`)
    with this checkout's package and with ``revision``'s, on the same :func:`model_inputs`, both
    in CasADi's virtual machine (``STEPMAP_JIT=0``: nothing compiles), and compare the results.

    Parameters
    ----------
    revision : str
        A git revision of this checkout.
    name : str
        The generated module's name, e.g. ``hopper_switch_ldot``.
    steps : int
        Steps compared.
    seed : int
        Of the inputs.
    ranges : dict, optional
        Control ranges instead of the declared ones (:func:`model_inputs`).
    baseline_options : dict, optional
        The model's options on the revision's side where they were spelled otherwise there
        (e.g. ``{}`` for a rule that was the only one at the revision); default the same.

    Returns
    -------
    Agreement

    Examples
    --------
    >>> a = compare_results(ENGINE_BASELINE, "simplest_walker", steps=20)   # doctest: +SKIP
    >>> a.failure_disagreements, a.max_difference <= 1e-12                 # doctest: +SKIP
    (0, True)
    """
    from ..models import load_model

    model_name, options = built_in_models()[name]
    model = load_model(model_name, **options)
    X, U = model_inputs(model, steps, seed, ranges=ranges)
    with tempfile.TemporaryDirectory(prefix="stepmap-ab-") as tmp:
        tmp = Path(tmp)
        np.savez(tmp / "inputs.npz", X=X, U=U)
        workers = [Worker("this checkout", checkout_tree(tmp / "here"), {"STEPMAP_JIT": "0"}),
                   Worker(revision, revision_tree(revision, tmp / "revision"), {"STEPMAP_JIT": "0"})]
        try:
            for i, w in enumerate(workers):
                side = options if i == 0 or baseline_options is None else baseline_options
                w.ask(op="setup", model=model_name, options=side, inputs=str(tmp / "inputs.npz"), warm=0)
                w.ask(op="results", out=str(tmp / f"results{i}.npz"))
        finally:
            for w in workers:
                w.close()
        a, b = (dict(np.load(tmp / f"results{i}.npz")) for i in range(2))
    both = (a["failure"] == 0) & (b["failure"] == 0)
    diffs = [np.where(a[k][both] == b[k][both], 0.0,
                      np.abs(a[k][both] - b[k][both]) / np.maximum(1.0, np.abs(b[k][both])))
             for k in ("next_state", "outputs", "durations")]
    largest = max((float(d.max()) for d in diffs if d.size), default=0.0)
    return Agreement(revision, name, steps, int(both.sum()), int(np.sum(a["failure"] != b["failure"])), largest)
