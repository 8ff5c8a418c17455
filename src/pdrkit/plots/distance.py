"""Distance walked over time for several estimators (the seed's distance comparison)."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from ..errors import PdrkitError
from ._common import assign_colors, envelope, new_figure, save

__all__ = ["plot_distance"]

_OFF_SCALE_FACTOR = 3.0  # a method ending above 3x the median final distance gets its own log panel


def plot_distance(
    t_s_by_method: Mapping[str, np.ndarray],
    cumdist_by_method: Mapping[str, np.ndarray],
    path,
    *,
    reference_m: float | None = None,
    reference_label: str = "reference distance",
    title: str | None = None,
) -> Path:
    """Plot cumulative distance against time for each estimator.

    When one estimator drifts far beyond the others (double integration of acceleration does), the
    top panel keeps a linear scale fitted to the others (the drifting curve leaves the top edge,
    with its final value in the legend) and a second panel shows every estimator on a log scale.

    Parameters
    ----------
    t_s_by_method : mapping of str to array_like, shape (n_k,)
        Times per method, s.
    cumdist_by_method : mapping of str to array_like, shape (n_k,)
        Cumulative distance per method, metres (same keys).
    path : str or Path
        PNG to write.
    reference_m : float or None
        A reference total distance (truth or GPS), drawn as a horizontal line.
    reference_label : str
        Legend label of the reference line.
    title : str or None

    Returns
    -------
    Path
    """
    if set(t_s_by_method) != set(cumdist_by_method) or not t_s_by_method:
        raise PdrkitError("'t_s_by_method' and 'cumdist_by_method' must have the same non-empty set of keys")
    series = {}
    for name in t_s_by_method:
        t = np.asarray(t_s_by_method[name], dtype=float).reshape(-1)
        d = np.asarray(cumdist_by_method[name], dtype=float).reshape(-1)
        if t.shape != d.shape:
            raise PdrkitError(f"method {name!r}: times and distances differ in length ({t.size} vs {d.size})")
        series[name] = (t, d)
    finals = {k: (float(np.nanmax(d)) if d.size and np.any(np.isfinite(d)) else 0.0) for k, (_, d) in series.items()}
    ref_final = float(np.median(list(finals.values())))
    if ref_final <= 0 and reference_m is not None and np.isfinite(reference_m):
        ref_final = float(reference_m)
    off = {k for k, v in finals.items() if ref_final > 0 and v > _OFF_SCALE_FACTOR * ref_final}
    colors = assign_colors(series)
    fig = new_figure(9.0, 7.0 if off else 4.5)
    axes = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2]) if off else [fig.add_subplot()]
    ax = axes[0]
    for name, (t, d) in series.items():
        label = f"{name}: {finals[name]:.1f} m" + (" (off scale, see log panel)" if name in off else "")
        ax.plot(*envelope(t, d), color=colors[name], lw=1.6, label=label)
    if reference_m is not None and np.isfinite(reference_m):
        ax.axhline(reference_m, color="k", ls="--", lw=1.0, label=f"{reference_label}: {reference_m:.1f} m")
    if off:
        top = max([v for k, v in finals.items() if k not in off] + [reference_m or 0.0])
        ax.set_ylim(0.0, 1.15 * top if top > 0 else 1.0)
    else:
        ax.set_ylim(bottom=0.0)
    ax.set_ylabel("distance walked (m)")
    ax.set_title(title or "Distance walked over time by estimator")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=9, framealpha=0.9)
    if off:
        lx = axes[1]
        for name, (t, d) in series.items():
            pos = d > 0
            lx.plot(*envelope(t[pos], d[pos]), color=colors[name], lw=1.4, label=name)
        if reference_m is not None and reference_m > 0:
            lx.axhline(reference_m, color="k", ls="--", lw=1.0)
        lx.set_yscale("log")
        lx.set_ylabel("distance (m, log scale)")
        lx.grid(True, which="both", alpha=0.3)
        lx.set_title("All estimators on a log scale (double integration drifts)", fontsize=10)
    axes[-1].set_xlabel("time since start of recording (s)")
    return save(fig, path)
