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

    Examples
    --------
    >>> save_surrogate(out / "walker-surrogate", fit.surrogate, clf)          # doctest: +SKIP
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
