"""Readers: one module per format, each translating names, units, time base and axes only.

:func:`read` sniffs a file, folder or zip and dispatches to the first reader that claims it.
Each reader module exposes ``NAME`` (format name), ``sniff(path) -> bool`` and
``read(path) -> Recording``.

The reader protocol, shared by every reader's ``read``:

* ``path`` (:class:`pathlib.Path`) is the file or folder its ``sniff`` accepted (a zip is
  extracted by :func:`read` first);
* it returns a :class:`~pdrkit.recording.Recording` built with
  :func:`~pdrkit.recording.build_recording`: streams in package units and Android axes on one
  ``t_s`` base, GPS fixes, ``reference`` data (landmarks, waypoints, the phone's own step counts)
  and ``metadata["notes"]`` on what could not be read; each module's docstring gives its translation;
* damaged or empty input raises :class:`~pdrkit.errors.RecordingError` naming the file and the problem.
"""

from __future__ import annotations

import importlib
import os
import tempfile
import warnings
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..errors import PdrkitError, RecordingError, UnknownFormatError, one_line
from ..recording import Recording
from ..sanity import SanityAction, cut_lines, unreadable_entries
from ._common import listing

__all__ = ["read", "FORMATS"]

#: Reader modules in the order they are tried (most specific first).
_READERS = [
    "matlab_mobile",
    "sensorlogger",
    "phyphox",
    "getsensordata",
    "ms_indoor",
    "ipin_xml",
    "oxiod",
    "oxford_step",
    "hcu_hamburg",
    "tyrex",
    "hyperimu",
    "ronin",
    "sensorlog",
    "generic_csv",
]

#: Formats whose writers do not end files with a newline (phyphox), or may not (SensorLog: not
#: documented, and no real file seen): a missing one alone is not a cut.
_NO_FINAL_NEWLINE = ("phyphox", "sensorlog")

#: Human-readable list of the formats read (``pdrkit info --formats``).
FORMATS = {
    "matlab_mobile": "MATLAB Mobile .mat (timetables) and its CSV exports",
    "sensorlogger": "Sensor Logger CSV folder/zip (schema v2, v3) or JSON export",
    "phyphox": "phyphox CSV folder/zip/file (comma, tab, semicolon; decimal comma) or Excel .xls/.xlsx",
    "getsensordata": "GetSensorData logfile (ACCE/GYRO/MAGN/AHRS/PRES/GNSS/POSI lines)",
    "ms_indoor": "Microsoft Indoor Location 2020 log (tab-separated TYPE_* lines)",
    "ipin_xml": "IPIN 2019 XML log (<a>, <g>, <m> elements)",
    "oxiod": "Oxford Inertial Odometry Dataset (OxIOD) imu<j>.csv (+ vi<j>.csv Vicon reference) or data<k>/syn|raw folder",
    "oxford_step": "Oxford step-counter CSV (t_ns,ax,ay,az[,steps]) or folder (accelerometer.csv + stepcounter.csv)",
    "hcu_hamburg": "HCU Hamburg folder (acc.csv, gyr.csv, mag.csv, bar.csv: t_ms x y z)",
    "tyrex": "Tyrex folder (accelerometer.txt, gyroscope*.txt, magnetometer*.txt, attitude/rotation-vector)",
    "hyperimu": "HyperIMU CSV (@ header lines) or a folder of them",
    "ronin": "RoNIN sequence folder (data.hdf5 + info.json; needs pdrkit[ronin]) or its data.hdf5",
    "sensorlog": "SensorLog (iOS/watchOS) wide CSV (comma, semicolon, tab or pipe) or JSON export",
    "generic_csv": "generic CSV (a time column such as t_s and axis columns such as acc_x_mps2)",
}


def _reader(name: str):
    return importlib.import_module(f"{__name__}.{name}")


def read(path) -> Recording:
    """Read a phone recording, detecting its format.

    Parameters
    ----------
    path : str or path-like
        A file, an export folder, or a zip of either.

    Returns
    -------
    Recording
        All streams on one time base (``t_s``, s since the first sample of any sensor), in package
        units and Android device axes; ``format`` is the reader's name and ``source`` the path
        (the zip's path for a zip).  A folder that holds a single data file besides notes
        (README, ``*.truth.json``, images) is read as that file.

    Raises
    ------
    pdrkit.PdrkitError
        ``path`` is not a str or path-like, or is empty.
    pdrkit.RecordingError
        The path does not exist, is an empty file or a truncated zip, a reader finds it damaged,
        or it holds no sensor samples; the message is ``"<path>: <problem>"`` (for a zip, the
        problem starts with the member at fault).
    pdrkit.errors.UnknownFormatError
        No reader recognises it; the message says what the file or folder holds and points to
        ``pdrkit info --formats`` (:data:`FORMATS`).  A subclass of :class:`~pdrkit.errors.RecordingError` (so
        ``except pdrkit.RecordingError`` catches it too), not exported at top level: import it
        from :mod:`pdrkit.errors`.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise PdrkitError(f"'path' must be a file or folder name (str or path-like); got {type(path).__name__}")
    if os.fspath(path) == "":
        raise PdrkitError("'path' is empty (give a file or folder name; '.' is the current folder)")
    p = Path(os.fspath(path))
    if not p.exists():
        raise RecordingError(p, "no such file or folder")
    if p.is_file() and p.stat().st_size == 0:
        raise RecordingError(p, "the file is empty")
    if p.is_file() and p.suffix.lower() != ".xlsx":
        if zipfile.is_zipfile(p):
            return _read_zip(p)
        with open(p, "rb") as fh:
            if fh.read(4) == b"PK\x03\x04":
                raise RecordingError(p, "truncated or damaged zip archive (no central directory)")
    for name in _READERS:
        mod = _reader(name)
        try:
            claimed = mod.sniff(p)
        except RecordingError:
            raise
        except Exception:  # a sniffer that trips on foreign input just declines
            claimed = False
        if claimed:
            rec = _read_with(mod, p)
            if not rec.streams or not any(len(s) for s in rec.streams.values()):
                raise RecordingError(p, f"no sensor samples found ({mod.NAME})")
            rec.metadata["sanity"] = tuple(rec.metadata.get("sanity", ())) + cut_lines(p, strict=mod.NAME not in _NO_FINAL_NEWLINE) + unreadable_entries(p)
            return rec
    if p.is_dir():
        inner = _single_recording_file(p)
        if inner is not None:
            return read(inner)
    raise UnknownFormatError(
        p, f"unrecognised recording format ({one_line(_why_unknown(p), 70)}); 'pdrkit info --formats' lists the formats read")


def _read_with(mod, p: Path) -> Recording:
    """``mod.read(p)`` with numpy/pandas warnings silenced and any failure on the file's content
    turned into one :class:`RecordingError` naming the file (a reader that trips on damaged input
    must not end the program with an internal error)."""
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            return mod.read(p)
    except RecordingError:
        raise
    except (MemoryError, RecursionError) as e:
        raise RecordingError(p, f"{mod.NAME}: the file is too large or too deeply nested to read ({type(e).__name__})") from e
    except Exception as e:  # noqa: BLE001 - damaged content: one line naming the file, not exit 1
        msg = str(e).splitlines()[0] if str(e) else ""
        raise RecordingError(p, f"damaged {mod.NAME} file ({type(e).__name__}: {msg})") from e


def _why_unknown(p: Path) -> str:
    if p.is_dir():
        broken = [x.name for x in sorted(p.iterdir()) if (x.is_symlink() and not x.exists())
                  or (x.is_dir() and x.suffix.lower() in (".csv", ".txt", ".tsv"))]
        if broken:
            return "not readable files: " + ", ".join(broken) + "; folder holding " + listing(p)
        return "folder holding " + (listing(p) or "nothing")
    with open(p, "rb") as fh:
        head = fh.read(64)
    if _binary(head):
        return f"binary file starting {head[:16]!r}"
    first = head.decode("utf-8", "replace").splitlines()[0] if head else ""
    return f"first line {first[:40]!r}"


def _binary(head: bytes) -> bool:
    """True when a file's first bytes are not text: a NUL or another control byte (tab and line ends
    aside), or bytes that are not UTF-8 (a character cut at the end of ``head`` aside)."""
    if any(b < 32 and b not in (9, 10, 13) for b in head) or b"\x7f" in head:
        return True
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as e:
        return e.start < len(head) - 3
    return False


def _extract(p: Path, tmp: str) -> list[str]:
    """Extract the members of zip ``p`` into ``tmp`` one by one; the names of damaged members
    (bad CRC, corrupt deflate data, unreadable) are returned and those members skipped."""
    damaged = []
    try:
        with zipfile.ZipFile(p) as zf:
            for info in zf.infolist():
                try:
                    zf.extract(info, tmp)
                except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError):
                    damaged.append(info.filename)
                    bad = Path(tmp) / info.filename
                    if bad.is_file():
                        bad.unlink()
    except (zipfile.BadZipFile, zlib.error, OSError, ValueError) as e:
        raise RecordingError(p, f"damaged zip archive ({e})") from e
    return damaged


def _read_zip(p: Path) -> Recording:
    with tempfile.TemporaryDirectory(prefix="pdrkit-zip-") as tmp:
        damaged = _extract(p, tmp)
        skipped = f" (damaged member(s) skipped: {', '.join(damaged)})" if damaged else ""
        root = Path(tmp)
        entries = [x for x in root.iterdir() if not x.name.startswith("__MACOSX")]
        if len(entries) == 1:
            root = entries[0]
        try:
            rec = read(root)
        except RecordingError as e:
            inner = Path(e.path)
            try:
                where = inner.relative_to(tmp).as_posix()
            except ValueError:
                where = inner.name
            problem = e.problem if where in ("", ".") else f"{where} in the archive: {e.problem}"
            raise type(e)(p, skipped.strip() + " " + problem if skipped else problem) from e
        rec.source = str(p)
        rec.metadata["sanity"] = tuple(rec.metadata.get("sanity", ())) + tuple(
            SanityAction("file", "damaged member", 1, detail=f"{name} in the archive: bad data, skipped")
            for name in damaged)
        return rec


def _single_recording_file(folder: Path) -> Path | None:
    """The one data file of a folder that otherwise holds only notes (README, truth sidecars)."""
    files = [
        x
        for x in folder.iterdir()
        if x.is_file()
        and not x.name.startswith(".")
        and not x.name.lower().startswith("readme")
        and not x.name.endswith(".truth.json")
        and x.suffix.lower() not in (".md", ".pdf", ".png", ".jpg")
    ]
    dirs = [x for x in folder.iterdir() if x.is_dir() and not x.name.startswith((".", "__"))]
    return files[0] if len(files) == 1 and not dirs else None
