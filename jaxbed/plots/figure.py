"""The Figure every jaxbed plot returns: matplotlib's object API (no pyplot state, no GUI backend) that
still shows itself in Jupyter."""

from __future__ import annotations

import io

from matplotlib import figure as mpl_figure


class Figure(mpl_figure.Figure):
    """A `matplotlib.figure.Figure` with a PNG rich display: the last expression of a notebook cell (or
    `IPython.display.display(fig)`) renders it as an image whatever the backend, where a bare Figure made
    without pyplot would print as `<Figure size … with … Axes>`."""

    def _repr_png_(self) -> bytes:
        buffer = io.BytesIO()
        self.savefig(buffer, format="png", dpi=100)
        return buffer.getvalue()
