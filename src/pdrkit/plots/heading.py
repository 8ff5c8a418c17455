"""Heading comparison figure (the seed report's Figure 4): fused, magnetometer, gyroscope and the phone's
orientation against time, in degrees."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

_STYLE = {
    "fused": dict(label="Kalman fused", color="black", lw=1.8, zorder=4),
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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = estimate.t_s
    fused = np.degrees(estimate.fused_rad)
    shift = 360.0 * math.floor(fused[0] / 360.0) if fused.size else 0.0
    fig, ax = plt.subplots(figsize=(10, 4.8), dpi=110)
    try:
        for which, style in _STYLE.items():
            arr = getattr(estimate, f"{which}_rad")
            if arr is None:
                continue
            deg = np.degrees(arr) - shift
            if which != "fused" and deg.size:
                k = np.round(np.median(deg - (fused - shift)) / 360.0)
                deg = deg - 360.0 * k
            ax.plot(t, deg, **style)
        if estimate.compass_valid is not None and not estimate.compass_valid.all():
            bad = ~estimate.compass_valid
            ax.fill_between(t, 0, 1, where=bad, transform=ax.get_xaxis_transform(), color="tab:red", alpha=0.08, lw=0, label="compass not used (disturbed or turning fast)")
        ref = {"true": "true north", "magnetic": "magnetic north", "relative": "relative to start"}[estimate.reference]
        ax.set_xlabel("time t_s (s)")
        ax.set_ylabel(f"heading (deg clockwise, {ref})")
        ax.set_title(title or "Heading comparison")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        out = Path(path)
        fig.savefig(out, format="png")
    finally:
        plt.close(fig)
    return out
