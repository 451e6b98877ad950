"""A fitted surrogate and its success classifier as one data file, for the model it was fitted to.

``save_surrogate(path, surrogate, classifier)`` writes ``path.npz`` (the polynomials' arrays, with
the SHA-256 checksum of :func:`~stepmap.optim.infra.store.save_table`) and ``path.json`` (what they
are: the model, its formulation hash, the inputs, the outputs, the fit); ``load_surrogate(path,
model)`` reads them back for ``model`` and refuses a file of another model or formulation.
Loading never runs code: the file holds numbers and names only (``stepmap plan --surrogate FILE``
reads such a file).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...errors import InputError
from ..core.model import generated_model
from .feasibility import SuccessClassifier
from .surrogate import Polynomial, StepSurrogate, load_polynomials, save_polynomials

KIND = "stepmap.SavedSurrogate"


@dataclass(frozen=True)
class SavedSurrogate:
    """What :func:`load_surrogate` returns: the surrogate step map and, if saved with it, the
    success classifier fitted to the same dataset."""

    surrogate: StepSurrogate
    classifier: SuccessClassifier | None


def save_surrogate(path, surrogate: StepSurrogate, classifier: SuccessClassifier | None = None) -> Path:
    """Write a surrogate (and its classifier) as ``path``.npz + ``path``.json.

    Parameters
    ----------
    path : path-like
        The file's name (suffixes replaced).
    surrogate : StepSurrogate
        A fitted surrogate (:func:`~stepmap.optim.learning.surrogate.fit_step_surrogate`); its
        metadata names the model and formulation hash.
    classifier : SuccessClassifier, optional
        The success classifier of the same inputs (:func:`fit_success_classifier`).

    Returns
    -------
    Path
        The ``.npz`` written.

    Raises
    ------
    InputError
        A surrogate without a formulation hash; a classifier of other inputs.

    See Also
    --------
    load_surrogate : reads it back, for its model only.
    fit_step_surrogate, fit_success_classifier : what it saves.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import stepmap.optim as so
    >>> grid = so.dataset_grid("hopper_nondim", {"xdot": (0.5, 2), "y": (1.01, 1.5), "Pb": (0, 7), "Pt": (0, 7)}, 5)
    >>> data = so.step_dataset("hopper_nondim", grid.points())
    >>> fit, (clf, _) = so.fit_step_surrogate(data, seed=0), so.fit_success_classifier(data)
    >>> folder = Path(tempfile.mkdtemp())
    >>> so.save_surrogate(folder / "hopper-surrogate", fit.surrogate, clf).name
    'hopper-surrogate.npz'
    >>> saved = so.load_surrogate(folder / "hopper-surrogate", "hopper_nondim")
    >>> saved.surrogate.input_names == fit.surrogate.input_names, saved.classifier is not None
    (True, True)
    """
    meta = surrogate._meta()
    if not meta.get("formulation_hash"):
        raise InputError("surrogate: its metadata names no formulation hash (fit it with fit_step_surrogate)")
    cols = {}
    for n, p in surrogate.polynomials.items():
        cols.update(p.columns(f"{n}__"))
    cols["domain_lower"], cols["domain_upper"] = surrogate.domain_lower, surrogate.domain_upper
    if classifier is not None:
        if classifier.logit.input_names != surrogate.input_names:
            raise InputError(f"classifier: inputs {classifier.logit.input_names}, the surrogate's "
                             f"{surrogate.input_names}")
        cols.update(classifier.logit.columns("classifier__"))
        meta["classifier"] = dict(classifier.metadata, threshold=classifier.threshold)
    return save_polynomials(path, KIND, cols, meta, surrogate.input_names)


def load_surrogate(path, model) -> SavedSurrogate:
    """The surrogate (and classifier) saved by :func:`save_surrogate`, for ``model``.

    Parameters
    ----------
    path : path-like
        The file's name (``.npz`` and ``.json`` are read; the checksum is verified).
    model : str, GeneratedModel or StepMap
        The model the file must be of.

    Returns
    -------
    SavedSurrogate

    Raises
    ------
    InputError
        Not a saved surrogate; a file of another model, formulation (hash) or inputs.
    DamagedFileError
        A file whose checksum does not match.

    See Also
    --------
    save_surrogate : writes the file (its Examples save and load one).
    surrogate_model : the planners' model from the surrogate.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import stepmap.optim as so
    >>> grid = so.dataset_grid("hopper_nondim", {"xdot": (0.5, 2), "y": (1.01, 1.5), "Pb": (0, 7), "Pt": (0, 7)}, 4)
    >>> fit = so.fit_step_surrogate(so.step_dataset("hopper_nondim", grid.points()), seed=0)
    >>> path = so.save_surrogate(Path(tempfile.mkdtemp()) / "hopper-surrogate", fit.surrogate)
    >>> so.load_surrogate(path, "hopper_nondim").classifier is None
    True
    >>> so.load_surrogate(path, "hopper")          # a surrogate serves only the model it was fitted to
    Traceback (most recent call last):
    ...
    stepmap.errors.InputError: ...
    """
    m = generated_model(getattr(model, "model", model))
    cols, meta, names = load_polynomials(path, KIND)
    if meta.get("formulation_hash") != m.formulation_hash:
        raise InputError(f"{path}: a surrogate of {meta.get('model')!r} (formulation "
                         f"{str(meta.get('formulation_hash'))[:12]}), not of {m.name} ({m.formulation_hash[:12]})")
    if tuple(names) != m.state_names + m.control_names:
        raise InputError(f"{path}: inputs {tuple(names)}, {m.name}'s are {m.state_names + m.control_names}")
    clf_meta = meta.pop("classifier", None)
    surrogate = StepSurrogate.from_columns(cols, meta, names)
    classifier = None
    if clf_meta is not None:
        threshold = float(clf_meta.pop("threshold"))
        classifier = SuccessClassifier(Polynomial.from_columns(cols, names, "classifier__"), threshold, clf_meta)
    return SavedSurrogate(surrogate, classifier)


__all__ = ["SavedSurrogate", "load_surrogate", "save_surrogate"]
