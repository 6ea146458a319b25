"""What every figure of the package shares: matplotlib on its file-only backend, the colours of the
sections, and the writing of a figure to a PNG."""
from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np

DPI = 110   # dots per inch of the PNG figures unless a caller says otherwise


def pyplot():
    """matplotlib.pyplot on the Agg backend (figures go to files; no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def section_colors(plt, n: int):
    """One colour per section: tab10 up to ten sections, a viridis ramp beyond."""
    return plt.get_cmap("tab10")(np.arange(n) % 10) if n <= 10 else plt.get_cmap("viridis")(np.linspace(0, 1, n))


def write_figure(fig, path: str | PathLike, dpi: int = DPI) -> Path:
    """Write `fig` to `path` (its folders made), close it, and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path
