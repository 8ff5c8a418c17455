"""Heading comparison figure (the seed report's Figure 4): fused, magnetometer, gyroscope and the phone's
orientation against time, in degrees."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ._common import envelope, mask_runs, new_figure, save

_STYLE = {
    "fused": dict(label="fused", color="black", lw=1.8, zorder=4),
    "magnetometer": dict(label="magnetometer (tilt-compensated)", color="tab:blue", lw=0.9, alpha=0.8, zorder=2),
    "gyroscope": dict(label="gyroscope (integrated)", color="tab:orange", lw=1.1, zorder=3),
    "orientation": dict(label="phone orientation", color="tab:green", lw=1.0, ls="--", zorder=1),
}


def plot_heading(estimate, path, *, title: str | None = None) -> Path:
    """Draw a :class:`~pdrkit.heading.HeadingEstimate` as a PNG.

    The curves are unwrapped (continuous) and shifted by whole turns so the fused heading starts in
    [0, 360); the others are placed on the turn nearest the fused heading, so they overlap where they
    agree.  Where the fusion did not use the compass (disturbed, or turning fast) is shaded.

    Parameters
    ----------
    estimate : HeadingEstimate
    path : str or Path
        Output PNG file.
    title : str, optional

    Returns
    -------
    Path
    """
    t = estimate.t_s
    fused = np.degrees(estimate.fused_rad)
    shift = 360.0 * math.floor(fused[0] / 360.0) if fused.size else 0.0
    fig = new_figure(12.0, 4.8)
    ax = fig.add_subplot()
    for which, style in _STYLE.items():
        arr = getattr(estimate, f"{which}_rad")
        if arr is None:
            continue
        deg = np.degrees(arr) - shift
        if which != "fused" and deg.size:
            k = np.round(np.median(deg - (fused - shift)) / 360.0)
            deg = deg - 360.0 * k
        method = getattr(estimate, "method", None)
        if which == "fused" and method:  # which estimator fused it: "rts smoother", "kalman filter", ...
            style = {**style, "label": f"fused ({method})"}
        ax.plot(*envelope(t, deg), **style)
    if estimate.compass_valid is not None and t.size > 1 and not estimate.compass_valid.all():
        # Runs closer than a pixel column merge: a few rectangles instead of one per sample.
        runs = mask_runs(t, ~estimate.compass_valid, min_gap=(t[-1] - t[0]) / 2000.0)
        ax.broken_barh(list(zip(runs[:, 0], runs[:, 1] - runs[:, 0])), (0, 1), transform=ax.get_xaxis_transform(),
                       color="tab:red", alpha=0.08, lw=0, label="compass not used (disturbed, turning fast, upright or unusable)")
    ref = {"true": "true north", "magnetic": "magnetic north", "relative": "relative to start"}[estimate.reference]
    ax.set_xlabel("time t_s (s)")
    ax.set_ylabel(f"heading (deg clockwise, {ref})")
    ax.set_title(title or "Heading comparison")
    ax.grid(True, alpha=0.3)
    # Outside the axes: never over a curve (and no search for the emptiest corner).
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    return save(fig, path)
