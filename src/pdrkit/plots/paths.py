"""Walked paths over GPS (the seed's Figure 5), in local east/north metres."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from ..arrays import as_en
from ..errors import PdrkitError
from ..path import Track
from ._common import assign_colors, new_figure, save
from .limits import coarse_fixes, view_limits

__all__ = ["plot_paths"]


def _en(name, value) -> np.ndarray | None:
    if value is None:
        return None
    return as_en(name, value)


def _limit_view(ax, tracks, gps, acc, marks) -> None:
    """Axis limits from the tracks, the landmarks and the fixes whose accuracy is plausible (and
    their circles): a coarse network fix no longer shrinks the walk to a dot; it is drawn clipped."""
    parts = [tr.en_m for tr in tracks.values()]
    if marks is not None:
        parts.append(marks)
    if gps is not None and gps.shape[0]:
        keep = np.ones(gps.shape[0], bool) if acc is None else ~coarse_fixes(acc, np.vstack(parts or [np.empty((0, 2))]))
        parts.append(gps[keep])
        if acc is not None:
            r = np.where(np.isfinite(acc[keep]), acc[keep], 0.0)[:, None]
            parts += [gps[keep] - r, gps[keep] + r]
    lim = view_limits(parts, margin=0.0)
    if lim is not None:  # the data limits, not fixed axis limits: the equal aspect may still widen one axis
        ax.dataLim.set_points(np.array([[lim[0][0], lim[1][0]], [lim[0][1], lim[1][1]]]))
        ax.autoscale_view()


def plot_paths(
    tracks: Mapping[str, Track],
    path,
    *,
    gps_en=None,
    gps_accuracy=None,
    landmarks_en=None,
    landmark_label: str = "landmarks",
    title: str | None = None,
    relative_heading: bool = False,
) -> Path:
    """Plot walked tracks (and GPS fixes, landmarks) on equal east/north axes in metres.

    Parameters
    ----------
    tracks : mapping of str to Track
        Tracks to draw, e.g. ``{"fused": ..., "magnetometer": ...}``; the first is drawn boldest.
    path : str or Path
        PNG to write.
    gps_en : array_like, shape (m, 2), or None
        GPS fixes in the same local frame, metres.
    gps_accuracy : array_like, shape (m,), or None
        Reported horizontal accuracy per fix, metres; drawn as faint circles of that radius.
    landmarks_en : array_like, shape (k, 2), or None
        Reference positions (landmarks, waypoints), metres; numbered in order when there are few.
    landmark_label : str
        Legend label for the landmarks.
    title : str or None
    relative_heading : bool
        The tracks' heading is relative to the start (no north): the axes are named across and along
        the start direction instead of east and north.

    Returns
    -------
    Path
    """
    if not isinstance(tracks, Mapping):
        raise PdrkitError("'tracks' must be a mapping of name to Track")
    for k, v in tracks.items():
        if not isinstance(v, Track):
            raise PdrkitError(f"tracks[{k!r}] must be a Track, got {type(v).__name__}")
    gps = _en("gps_en", gps_en)
    marks = _en("landmarks_en", landmarks_en)
    acc = None if gps_accuracy is None else np.asarray(gps_accuracy, dtype=float).reshape(-1)
    if acc is not None and (gps is None or acc.size != gps.shape[0]):
        raise PdrkitError("'gps_accuracy' needs 'gps_en' and one value per fix")

    from matplotlib.collections import EllipseCollection
    from matplotlib.lines import Line2D

    colors = assign_colors(tracks)
    fig = new_figure(11.0, 7.5)
    ax = fig.add_subplot()
    handles = []
    if gps is not None and gps.shape[0]:
        if acc is not None and np.any(np.isfinite(acc)):
            ok = np.isfinite(acc) & (acc > 0)
            ax.add_collection(EllipseCollection(2 * acc[ok], 2 * acc[ok], np.zeros(int(ok.sum())), units="xy",
                                                offsets=gps[ok], offset_transform=ax.transData,
                                                facecolor="0.55", edgecolor="none", alpha=0.05, zorder=1))
            # The circles' extent is not in the data limits by itself.
            ax.update_datalim(np.vstack([gps[ok] - acc[ok, None], gps[ok] + acc[ok, None]]))
            med = float(np.nanmedian(acc))
            gps_label = f"GPS fixes (circles: reported accuracy, median {med:.1f} m)"
            coarse = coarse_fixes(acc, np.vstack([tr.en_m for tr in tracks.values()] or [np.empty((0, 2))]))
            if coarse.any():
                gps_label += (f"; {int(coarse.sum())} coarse (accuracy over {float(np.nanmin(acc[coarse])):.0f} m) "
                              "not used for the view")
        else:
            gps_label = "GPS fixes"
        ax.plot(gps[:, 0], gps[:, 1], "-", color="0.35", lw=0.8, zorder=2)
        ax.plot(gps[:, 0], gps[:, 1], ".", color="0.2", ms=4, zorder=2)
        handles.append(Line2D([], [], color="0.35", marker=".", lw=0.8, label=gps_label))
    for i, (name, tr) in enumerate(tracks.items()):
        col = colors[name]
        lw = 2.2 if i == 0 else 1.3
        ax.plot(tr.east_m, tr.north_m, "-", color=col, lw=lw, zorder=4 if i == 0 else 3, alpha=1.0 if i == 0 else 0.85)
        ax.plot(tr.east_m[-1], tr.north_m[-1], "s", color=col, ms=7, mec="k", mew=0.6, zorder=5)
        handles.append(Line2D([], [], color=col, lw=lw, label=f"{name} ({tr.path_length_m:.0f} m)"))
    if marks is not None and marks.shape[0]:
        ax.plot(marks[:, 0], marks[:, 1], "X", color="#e377c2", ms=8, mec="k", mew=0.5, ls="none", zorder=6)
        if marks.shape[0] <= 40:
            for j, (e, n) in enumerate(marks):
                ax.annotate(str(j + 1), (e, n), textcoords="offset points", xytext=(5, 5), fontsize=8, zorder=7)
        handles.append(Line2D([], [], color="#e377c2", marker="X", mec="k", ls="none", ms=8, label=landmark_label))
    starts = [(tr.east_m[0], tr.north_m[0]) for tr in tracks.values()]
    if gps is not None and gps.shape[0]:
        starts.append(tuple(gps[0]))
    if starts:
        s = np.asarray(starts[0])
        ax.plot(s[0], s[1], "o", color="white", mec="k", mew=1.5, ms=10, zorder=8)
        handles.append(Line2D([], [], color="white", marker="o", mec="k", mew=1.5, ms=10, ls="none", label="start"))
    if tracks:
        handles.append(Line2D([], [], color="0.5", marker="s", mec="k", mew=0.6, ms=7, ls="none",
                              label="end of each track"))
    ax.set_aspect("equal", adjustable="datalim")
    _limit_view(ax, tracks, gps, acc, marks)
    ax.set_xlabel("across the start direction (m)" if relative_heading else "east (m)")
    ax.set_ylabel("along the start direction (m): heading relative to the start" if relative_heading else "north (m)")
    ax.set_title(title or "Walked paths (dead reckoning) over GPS")
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=9, frameon=False)
    return save(fig, path)
