"""For the chapter pages' plots: a figure with its numbers beside the thesis's, in one image."""

from __future__ import annotations

import matplotlib.pyplot as plt


def figure_with_table(rows, source: str, width: float = 10.0, height: float = 3.6, plots: int = 1):
    """A figure of ``plots`` axes and, on the right, a table of (quantity, stepmap, thesis) rows.

    Parameters
    ----------
    rows
        (quantity, value computed now, the thesis's printed value) triples; numbers are formatted
        with 4 significant digits.
    source
        Where the thesis's values are printed (e.g. "thesis 2.5").
    plots
        How many plot axes come before the table.

    Returns
    -------
    (fig, axes)
        The figure and its plot axes (a list of ``plots``).
    """
    fig, axes = plt.subplots(1, plots + 1, figsize=(width, height),
                             gridspec_kw={"width_ratios": [1.4] * plots + [1.25]})
    table = axes[-1]
    table.axis("off")
    cells = [[q, _fmt(v), _fmt(t)] for q, v, t in rows]
    tab = table.table(cellText=cells, colLabels=["", "stepmap", source], loc="center",
                      cellLoc="center", colLoc="center")
    tab.auto_set_font_size(False)
    tab.set_fontsize(9)
    tab.auto_set_column_width([0, 1, 2])
    tab.scale(1.0, 1.5)
    for (r, c), cell in tab.get_celld().items():
        if r == 0:
            cell.set_text_props(weight="bold")
        if c == 0:
            cell.set_text_props(ha="left")
    return fig, list(axes[:-1])


def _fmt(v) -> str:
    if isinstance(v, str):
        return v
    return f"{v:.4g}"
