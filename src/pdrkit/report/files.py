"""Read back what a run wrote (``summary.json``, ``steps.csv``, ``track*.csv``, ``report_data.json``)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from ..errors import PdrkitError
from .data import read_report_data

__all__ = ["RunFiles", "load_run"]


@dataclass(frozen=True)
class RunFiles:
    """A run folder's outputs as the report needs them.

    Attributes
    ----------
    out_dir : Path
    summary : dict
        ``summary.json``.
    steps : pandas.DataFrame
        ``steps.csv`` (no rows for a 0-step run).
    tracks : dict of str to pandas.DataFrame
        ``track.csv`` as ``"fused"`` (first) and each ``track_<source>.csv`` as ``<source>``.
    data : dict or None
        ``report_data.json`` (:mod:`pdrkit.report.data`); None for a run written without it.
    """

    out_dir: Path
    summary: dict
    steps: pd.DataFrame
    tracks: dict
    data: dict | None


def _csv(path: Path) -> pd.DataFrame:
    try:
        return pd.read_csv(path)
    except (ValueError, pd.errors.ParserError) as e:
        raise PdrkitError(f"{path}: cannot read ({e})") from e


def load_run(out_dir) -> RunFiles:
    """Read a ``pdrkit run`` output folder.

    Parameters
    ----------
    out_dir : str or path-like
        The folder: ``summary.json`` is required; ``steps.csv``, ``track.csv``,
        ``track_<source>.csv`` and ``report_data.json`` are read when present.

    Returns
    -------
    RunFiles

    Raises
    ------
    PdrkitError
        The folder has no ``summary.json`` (not a run folder), or a file cannot be read.
    """
    out = Path(out_dir)
    p = out / "summary.json"
    if not out.is_dir():
        raise PdrkitError(f"{out}: " + ("a file, not a run's output folder" if out.exists() else "no such folder"))
    if not p.is_file():
        raise PdrkitError(f"{out}: no summary.json: not the output folder of 'pdrkit run'")
    try:
        summary = json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise PdrkitError(f"{p}: not valid JSON ({e})") from e
    if not isinstance(summary, dict):
        raise PdrkitError(f"{p}: expected a JSON object")
    steps = _csv(out / "steps.csv") if (out / "steps.csv").is_file() else pd.DataFrame({"t_s": [], "length_m": []})
    tracks = {}
    if (out / "track.csv").is_file():
        tracks["fused"] = _csv(out / "track.csv")
    for f in sorted(out.glob("track_*.csv")):
        tracks[f.stem[len("track_"):]] = _csv(f)
    for name, df in tracks.items():
        missing = {"t_s", "east_m", "north_m"} - set(df.columns)
        if missing:
            raise PdrkitError(f"{out}: the {name} track lacks the columns {', '.join(sorted(missing))}")
    return RunFiles(out_dir=out, summary=summary, steps=steps, tracks=tracks, data=read_report_data(out))


def list_outputs(out_dir, names) -> None:
    """Add ``names`` to the ``outputs`` list of the run's ``summary.json`` in ``out_dir``
    (:func:`pdrkit.outputs.write_outputs`), for files written into a run folder after it (the
    report), so that a later run into the folder removes them when it does not write them.  A
    folder without such a summary is left alone.

    Parameters
    ----------
    out_dir : str or path-like
        The run's output folder.
    names : iterable of str
        File names (relative to ``out_dir``); those already listed are not added again.

    Returns
    -------
    None
        ``summary.json`` is rewritten only when a name was added.
    """
    p = Path(out_dir) / "summary.json"
    try:
        summary = json.loads(p.read_text())
    except (OSError, ValueError):
        return
    listed = summary.get("outputs") if isinstance(summary, dict) else None
    if not isinstance(listed, list):
        return
    new = [n for n in names if n not in listed]
    if new:
        summary["outputs"] = listed + new
        p.write_text(json.dumps(summary, indent=2) + "\n")
