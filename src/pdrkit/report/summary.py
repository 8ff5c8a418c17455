"""``summary.html`` of ``pdrkit evaluate``: the corpus table (one row per recording, its main metrics)
with a link to each recording's ``report.html`` where one was written (``OUT/reports/<path>/``)."""

from __future__ import annotations

import math
import os
from html import escape
from pathlib import Path

__all__ = ["SUMMARY_HTML", "REPORTS_DIR", "SUMMARY_COLUMNS", "write_summary_html", "report_dir_for"]

SUMMARY_HTML = "summary.html"
#: Per-recording run outputs (with their report.html) live in ``OUT/reports/<recording path>/``.
REPORTS_DIR = "reports"
#: The results.csv columns shown (those present), in this order.
SUMMARY_COLUMNS = ("source", "placement", "activity", "status", "duration_s", "steps_true", "steps_est",
                   "steps_error_pct", "distance_true_m", "dist_weinberg_m", "dist_weinberg_error_pct",
                   "turn_mean_abs_error_deg", "gps_pos_rmse_m", "gps_aligned_p75_m", "pos_p75_m", "aligned_p75_m",
                   "heading_reference")

_STYLE = """<style>
 body { font-family: system-ui, sans-serif; margin: 1em 2em; }
 table { border-collapse: collapse; font-size: 0.85em; }
 td, th { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
 td:first-child, th:first-child { text-align: left; }
 tr:nth-child(even) { background: #f6f6f6; }
</style>"""


def report_dir_for(out_dir, rel_path: str) -> Path:
    """Where ``pdrkit evaluate`` keeps the run outputs (and report) of the recording at ``rel_path``.

    Parameters
    ----------
    out_dir : str or path-like
        The evaluation's output folder.
    rel_path : str
        The recording's path relative to the corpus folder (``/``-separated).

    Returns
    -------
    pathlib.Path
        ``out_dir / REPORTS_DIR / rel_path`` (not created here).
    """
    return Path(out_dir) / REPORTS_DIR / rel_path


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, float):
        return f"{v:.2f}"
    return escape(str(v))


def write_summary_html(df, out_dir, *, command: str = "", reports=None) -> Path:
    """Write ``summary.html`` (the corpus table) into ``out_dir``.

    Parameters
    ----------
    df : pandas.DataFrame
        ``results.csv`` rows (:func:`pdrkit.evaluation.results_frame`).
    out_dir : path-like
        The evaluation's output folder; a row links to ``REPORTS_DIR/<path>/report.html`` when that
        file exists and, given ``reports``, when its path is one of them.
    command : str
        The command that produced it, shown on the page.
    reports : collection of str, optional
        The recording paths whose reports this evaluation wrote (an earlier run's reports in the
        same folder are not linked: their numbers may be another profile's).

    Returns
    -------
    Path
    """
    out = Path(out_dir)
    cols = [c for c in SUMMARY_COLUMNS if c in df.columns]
    head = "<tr><th>recording</th>" + "".join(f"<th>{escape(c)}</th>" for c in cols) + "<th>report</th></tr>"
    rows = []
    n_links = 0
    for rec in df.to_dict("records"):
        rel = str(rec.get("path", ""))
        report = report_dir_for(out, rel) / "report.html"
        link = ""
        if rel and report.is_file() and (reports is None or rel in reports):
            href = Path(os.path.relpath(report, out)).as_posix()
            link = f'<a href="{escape(href)}">report</a>'
            n_links += 1
        rows.append(f"<tr><td>{escape(rel)}</td>" + "".join(f"<td>{_fmt(rec.get(c))}</td>" for c in cols)
                    + f"<td>{link}</td></tr>")
    n_ok = int((df["status"] == "ok").sum()) if "status" in df.columns else len(df)
    body = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8"><title>pdrkit evaluation</title>', _STYLE,
        "</head><body>", "<h1>pdrkit evaluation</h1>",
        f"<p>{n_ok} of {len(df)} recordings evaluated; {n_links} with a report. Columns as in results.csv "
        "(definitions in docs/metrics.md).</p>",
        f"<p>Command: <code>{escape(command)}</code></p>" if command else "",
        '<table id="corpus">', head, *rows, "</table>", "</body></html>",
    ]
    p = out / SUMMARY_HTML
    p.write_text("\n".join(body) + "\n", encoding="utf-8")
    return p
