"""Figures (matplotlib, PNG), apart from the algorithms.  Each module draws one kind of figure.

matplotlib is imported inside the functions with the non-interactive Agg backend.
"""

from pathlib import Path

import numpy as np

from .. import geo
from ..gaps import stream_gaps
from ..references import reference_positions
from ._common import envelope, mask_runs  # display decimation, shared with the HTML report
from .distance import plot_distance
from .heading import plot_heading
from .paths import plot_paths
from .pedometer import plot_pedometer

__all__ = ["figures_for", "plot_distance", "plot_heading", "plot_paths", "plot_pedometer", "envelope", "mask_runs"]


def figures_for(res, out_dir) -> list:
    """Draw every figure a pipeline result supports into ``out_dir``; returns the PNG paths.

    ``pedometer.png`` (filtered magnitude with heel and toe strikes; also for 0 steps, with the data
    gaps shaded), ``distance.png`` (distance over time by estimator), ``heading.png`` (heading
    comparison) and ``paths.png`` (walked tracks over GPS and the recording's reference positions) -
    the equivalents of the seed report's Figures 1-5.

    Parameters
    ----------
    res : RunResult
        From :func:`pdrkit.pipeline.run`.  The pedometer figure draws ``res.steps``' filtered signal
        (``signal_t_s``, ``signal_mps2``), which ``keep_step_signals=False`` empties.
    out_dir : str or Path
        Existing folder the PNGs are written into (files of the same names are replaced).

    Returns
    -------
    list of Path
        The PNGs written, in the order above: ``pedometer.png`` when there is a step detection,
        ``distance.png`` when it has steps, ``heading.png`` with a heading, ``paths.png`` with
        tracks.
    """
    out = Path(out_dir)
    name = Path(res.recording.source).name
    written = []
    st = res.steps
    if st is not None:  # 0 steps too: that is when a user needs to see the signal (and its gaps)
        gaps = [g.as_tuple() for g in stream_gaps(res.recording) if g.stream in ("accelerometer", "linear_acceleration")]
        written.append(plot_pedometer(st.signal_t_s, st.signal_mps2, st.toe_t_s, st.heel_t_s, out / "pedometer.png",
                                      title=f"Pedometer: {st.count} steps ({name})", gaps=gaps))
    if st is not None and st.count:
        t_by = {m: np.concatenate([[0.0], st.t_s]) for m in res.lengths_m}
        d_by = {m: np.concatenate([[0.0], np.cumsum(v)]) for m, v in res.lengths_m.items()}
        if res.integrated_m is not None:
            t_by["integrated"], d_by["integrated"] = res.integrated_t_s, res.integrated_m
        if getattr(res, "distance_source", None) == "gps-calibrated":
            key = f"{res.default_method}, GPS-calibrated"
            t_by[key], d_by[key] = t_by[res.default_method], np.concatenate([[0.0], np.cumsum(res.step_lengths_m)])
        written.append(plot_distance(t_by, d_by, out / "distance.png", title=f"Distance by estimator ({name})"))
    if res.heading is not None:
        written.append(plot_heading(res.heading, out / "heading.png", title=f"Heading ({name})"))
    if res.tracks:
        written.append(_paths_figure(res, out, name))
    return written


def _paths_figure(res, out: Path, name: str) -> Path:
    gps_en = gps_acc = None
    gps = res.recording.gps
    if gps is not None and len(gps) and res.origin:
        o = res.origin
        _, e, n, gps_acc = geo.gps_local(gps, (o["lat_deg"], o["lon_deg"], o["alt_m"]))
        gps_en = np.column_stack([e, n])
    first = next(iter(res.tracks.values()))
    refs = reference_positions(res.recording, res.tracks.get("fused", first), origin=res.origin,
                               heading_reference=getattr(res.heading, "reference", None))
    marks = None if refs is None else refs.en_m
    label = "landmarks" if refs is None else f"{refs.label} ({refs.frame}; median error {np.median(refs.error_m):.1f} m"
    if refs is not None and refs.anchored_error_m is not None:
        label += f", {np.median(refs.anchored_error_m):.1f} m with the track started at the first"
    label += ")" if refs is not None else ""
    relative = getattr(res.heading, "reference", None) == "relative"
    return plot_paths(res.tracks, out / "paths.png", gps_en=gps_en, gps_accuracy=gps_acc,
                      landmarks_en=marks, landmark_label=label, title=f"Walked paths ({name})",
                      relative_heading=relative)
