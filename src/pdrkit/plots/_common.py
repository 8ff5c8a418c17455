"""Shared figure helpers.

Figures are built with :class:`matplotlib.figure.Figure` and drawn by the Agg canvas directly, so
nothing touches pyplot's global state or the user's chosen backend.
"""

from __future__ import annotations

from pathlib import Path

COLORS = {
    "fused": "#1f77b4",
    "kalman": "#1f77b4",
    "magnetometer": "#d62728",
    "gyroscope": "#2ca02c",
    "orientation": "#9467bd",
    "fixed": "#1f77b4",
    "adaptive": "#ff7f0e",
    "integrated": "#8c564b",
    "gps": "#444444",
}
_CYCLE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf"]


def assign_colors(names) -> dict[str, str]:
    """Distinct colours for method names; the known names keep theirs across figures."""
    names = list(names)
    out = {n: COLORS[n.lower()] for n in names if n.lower() in COLORS}
    free = [c for c in _CYCLE if c not in out.values()] or list(_CYCLE)
    k = 0
    for n in names:
        if n not in out:
            out[n] = free[k % len(free)]
            k += 1
    return out


def new_figure(width_in: float, height_in: float):
    """A Figure with an Agg canvas attached."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save(fig, path) -> Path:
    """Save a figure as PNG at 130 dpi."""
    path = Path(path)
    fig.savefig(path, dpi=130, format="png")
    return path
