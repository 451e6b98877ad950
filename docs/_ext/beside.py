"""For the chapter pages' ``beside`` blocks (docs/_ext/comparisons.py): a row of the table of a
number computed while the site is built, beside the value the thesis prints."""

from __future__ import annotations


def row(quantity: str, ours, thesis_text: str, units: str = "", where: str = "") -> dict:
    """One row in the shape of the reports' comparison rows (without a verdict: the reports
    judge each number at full size; the chapter pages compute a quick version).

    Parameters
    ----------
    quantity : str
        What the row shows.
    ours : float, int, str or None
        The value computed now.
    thesis_text : str
        The thesis's value exactly as printed ("" when it prints none).
    units : str
        The units of ``ours``.
    where : str
        Where the thesis prints it (a section, figure or table).

    Returns
    -------
    dict
        quantity, where, thesis_text, ours and units.

    Examples
    --------
    >>> row("largest |eigenvalue|", 0.58906, "0.5891", where="2.5")["thesis_text"]
    '0.5891'
    """
    return {"quantity": quantity, "where": where, "thesis_text": thesis_text, "ours": ours, "units": units}
