"""The interactive HTML report of a run (``report.html``) and of a corpus evaluation (``summary.html``).

Built with Bokeh, its JavaScript inlined, so a report is one file that opens with no network.
:func:`write_report` writes ``report_data.json`` and ``report.html`` for a
:class:`~pdrkit.pipeline.RunResult`; :func:`build_report` (``pdrkit report OUT_DIR``) rebuilds
``report.html`` from a run folder's files alone.
"""

from __future__ import annotations

from pathlib import Path

from .data import REPORT_DATA, report_data, write_report_data
from .files import RunFiles, list_outputs, load_run
from .html import render_report
from .summary import write_summary_html

__all__ = ["REPORT_HTML", "REPORT_DATA", "build_report", "write_report", "report_data", "render_report",
           "load_run", "RunFiles", "write_summary_html"]

REPORT_HTML = "report.html"


def build_report(out_dir, *, path=None) -> Path:
    """(Re)build ``report.html`` from the files of a ``pdrkit run`` output folder.

    Parameters
    ----------
    out_dir : path-like
        The run's output folder (``summary.json``, ``steps.csv``, ``track*.csv``, ``report_data.json``).
    path : path-like, optional
        Where to write; default ``out_dir/report.html``.

    Returns
    -------
    Path
    """
    files = load_run(out_dir)
    p = Path(path) if path is not None else Path(out_dir) / REPORT_HTML
    p.write_text(render_report(files), encoding="utf-8")
    if p.resolve() == (Path(out_dir) / REPORT_HTML).resolve():
        list_outputs(out_dir, [REPORT_HTML])  # the run's folder: a later run there replaces or removes it
    return p


def write_report(res, out_dir) -> list[Path]:
    """Write ``report_data.json`` and ``report.html`` for a run whose other outputs are already in
    ``out_dir`` (:func:`pdrkit.outputs.write_outputs` calls it last); returns both paths.

    ``report_data.json`` is added to the ``outputs`` list of the folder's ``summary.json``.

    Parameters
    ----------
    res : RunResult
        The run (:func:`pdrkit.run`).
    out_dir : str or path-like
        The run's output folder, holding its ``summary.json`` and CSV files.

    Returns
    -------
    list of pathlib.Path
        ``report_data.json`` and ``report.html``.

    Raises
    ------
    PdrkitError
        The folder's run files cannot be read (:func:`pdrkit.report.files.load_run`).
    """
    data = write_report_data(res, out_dir)
    list_outputs(out_dir, [data.name])
    return [data, build_report(out_dir)]
