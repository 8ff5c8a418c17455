"""Batch runs: the pipeline over every recording below a folder, locally or on a Dask cluster.

:func:`run_batch` finds the recordings (:func:`find_batch_recordings`), skips those whose outputs
are complete and whose input is unchanged (:func:`plan_batch`), runs the others on local worker
processes or on an existing Dask distributed cluster, writes each run's files under
``out_dir/<relative path>/`` and one results table (``results.parquet`` through pyarrow, and
``results.csv``) with a row per recording.  A recording that fails is a row with its one-line error,
never the end of the batch.

Scheduling, retries and the loss of a worker are Dask's: a task is a pure function of its inputs
(:func:`process_task`), so a task lost with its worker is simply run again elsewhere, and only the
client writes the resume state and the table, once per recording.

Dask (``dask[distributed]``) and pyarrow are the optional extra ``pdrkit[cluster]``; they are
imported only when a scheduler is given or the table is written.
"""

from __future__ import annotations

import importlib
import io as _stdio
import json
import math
import os
import shutil
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from . import evaluation, io as readers
from .io import mocap, oxiod
from ._version import __version__
from .errors import PdrkitError
from .outputs import write_outputs
from .step_length import METHODS, StepLengthProfile

__all__ = [
    "BatchSettings", "BatchEntry", "BatchTask", "BatchReport", "STATE_NAME", "TABLE_NAMES",
    "find_batch_recordings", "input_signature", "plan_batch", "process_task", "run_batch",
    "connect", "wait_for_workers", "map_on_dask", "evaluate_corpus_on_dask", "write_table", "batch_columns",
]

#: The per-recording resume state, written last into ``out_dir/<rel>/``.
STATE_NAME = "batch.json"
#: The results table, in ``out_dir``.
TABLE_NAMES = ("results.parquet", "results.csv")
#: Files never taken for recordings when looking for them without a sidecar.
_NOT_DATA = (".md", ".pdf", ".png", ".jpg", ".jpeg", ".html", ".py", ".m", ".gitignore")
#: Seconds to wait for a Dask scheduler to answer.
CONNECT_TIMEOUT_S = 10.0


@dataclass(frozen=True)
class BatchSettings:
    """What every run of a batch uses.

    Attributes
    ----------
    figures : bool
        Draw the PNG figures of every run.
    profile : StepLengthProfile
        Step-length profile (default: the built-in defaults).
    """

    figures: bool = True
    profile: StepLengthProfile = field(default_factory=StepLengthProfile)

    def key(self) -> str:
        """A text that changes when a setting that changes the outputs changes (for resume)."""
        return json.dumps({"figures": self.figures, "profile": repr(self.profile), "pdrkit": __version__})


@dataclass(frozen=True)
class BatchEntry:
    """A recording found below the corpus folder.

    ``rel`` is its path relative to the corpus folder (``/``-separated), ``source`` its top folder,
    ``truth_path`` the ``<name>.truth.json`` beside it, or None.
    """

    recording: Path
    rel: str
    source: str
    truth_path: Path | None


@dataclass(frozen=True)
class BatchTask:
    """One unit of work, everything a worker needs (picklable).

    ``data`` holds the recording's bytes (a folder, or a file with the companions its reader takes
    from beside it, as a zip) when they are shipped to the worker; then ``out_dir`` is ignored by
    the worker, which returns the files instead of writing them.  ``member`` is the path inside
    that zip to read (empty: the recording's own name).
    """

    entry: BatchEntry
    out_dir: str
    truth: dict | None
    truth_error: str
    settings: BatchSettings
    data: bytes | None = None
    folder: bool = False
    member: str = ""


@dataclass(frozen=True)
class BatchReport:
    """What :func:`run_batch` did.

    ``rows`` are in the order of :func:`find_batch_recordings`; ``ran`` and ``reused`` count the
    recordings run now and those whose earlier outputs were kept; ``unclaimed`` lists the files not
    taken for recordings (no reader recognised them, or they are a recording's motion-capture
    reference); ``tables`` are the paths written.
    """

    rows: list
    ran: int
    reused: int
    unclaimed: list
    tables: tuple
    elapsed_s: float


# --------------------------------------------------------------------------------------------------
# Finding recordings


def _claimed(path: Path) -> bool:
    """True when one of the readers' ``sniff`` recognises the file or folder."""
    for name in readers.FORMATS:
        try:
            if importlib.import_module(f"{readers.__name__}.{name}").sniff(path):
                return True
        except Exception:  # noqa: BLE001 - a sniffer that trips on foreign input declines
            continue
    return False


def _collection(folder: Path) -> bool:
    """True when a folder that a reader recognises holds recordings of its own instead of being
    one: it holds ``<name>.truth.json`` sidecars (its entries are the recordings they name), or two
    or more subfolders that a reader recognises (phyphox's sniffer claims a folder for any export
    below it, so a folder of phyphox exports looked like one export)."""
    try:
        children = list(folder.iterdir())
    except OSError:
        return False
    if any(c.name.endswith(evaluation.TRUTH_SUFFIX) for c in children):
        return True
    claimed = 0
    for c in sorted(children):
        if c.is_dir() and not c.name.startswith((".", "__")) and _claimed(c):
            claimed += 1
            if claimed >= 2:
                return True
    return False


def _is_candidate_file(p: Path) -> bool:
    n = p.name.lower()
    return not (n.startswith(".") or n.startswith("readme") or n.endswith(evaluation.TRUTH_SUFFIX)
                or n.endswith(_NOT_DATA))


def find_batch_recordings(corpus_dir, *, exclude=None) -> tuple[list[BatchEntry], list[str]]:
    """Every recording below ``corpus_dir``, with or without a truth sidecar.

    A file or folder is a recording when a ``<name>.truth.json`` lies beside it (also when the
    recording itself is missing: its row says so), when a reader's sniffer recognises it, or when it
    is a zip or ``.mat`` file (read, or failed, as one); a folder
    that is a recording is not searched further; a recording folder's motion-capture export (Tyrex's
    ``qualisys/<name>.mat``, :func:`pdrkit.io.mocap.qualisys_mat_path`) is its reference, not a
    recording, and is counted with the other files.  A recognised folder that holds truth sidecars, or
    two or more recognised subfolders, is a folder of recordings and is searched (a folder of
    MATLAB Mobile files with their sidecars looked like one CSV export, a folder of phyphox exports
    like one export).  An OxIOD ``data<k>`` folder is not one recording
    but several: each of its synchronised ``syn/imu<j>.csv`` sequences is an entry (scored against
    its Vicon track, :func:`pdrkit.evaluation.implied_truth`), and its ``raw/`` copies of the same
    sequences are not run.  ``exclude`` (a folder, e.g. the batch's output folder when it lies
    inside the corpus) is not searched.

    Parameters
    ----------
    corpus_dir : str or path-like
        The corpus folder, searched recursively (folders whose names start with ``.`` or ``__``
        are skipped).
    exclude : str or path-like, optional
        A folder not to search.

    Returns
    -------
    entries : list of BatchEntry
        Sorted by relative path.
    unclaimed : list of str
        Relative paths of the other data files (no reader recognises them, or they are a
        recording's motion-capture reference), sorted.

    Raises
    ------
    PdrkitError
        ``corpus_dir`` is not a folder (:func:`pdrkit.evaluation.corpus_root`).
    """
    root = evaluation.corpus_root(corpus_dir)
    entries, unclaimed = [], []
    skip = Path(exclude).resolve() if exclude is not None else None
    sequences: dict[Path, list[Path]] = {}  # OxIOD data<k> and syn/ folders -> their syn/ sequences
    for imu in oxiod.synchronised_sequences(root):
        for parent in (imu.parent, imu.parent.parent):
            sequences.setdefault(parent, []).append(imu)

    def add(p: Path, sidecar: Path | None) -> None:
        rel = p.relative_to(root).as_posix()
        entries.append(BatchEntry(p, rel, rel.split("/")[0] if "/" in rel else ".", sidecar))

    def visit(folder: Path) -> None:
        for p in sorted(folder.iterdir()):
            sidecar = p.with_name(p.name + evaluation.TRUTH_SUFFIX)
            if p.is_dir() and (p.name.startswith((".", "__")) or p.resolve() == skip):
                continue
            if p.is_dir() and p in sequences and not sidecar.is_file():
                for imu in sequences[p]:
                    own = imu.with_name(imu.name + evaluation.TRUTH_SUFFIX)
                    add(imu, own if own.is_file() else None)
                continue
            if p.is_dir() and p.name.lower() == "raw" and (p.parent / "syn") in sequences:
                continue  # the same sequences as syn/, on two unsynchronised clocks
            if sidecar.is_file() or (p.is_dir() and _claimed(p) and not _collection(p)) or (
                    p.is_file() and _is_candidate_file(p)
                    and (p.suffix.lower() in (".zip", ".mat") or _claimed(p))):
                add(p, sidecar if sidecar.is_file() else None)
            elif p.is_dir():
                visit(p)
            elif p.name.endswith(evaluation.TRUTH_SUFFIX) and not p.with_name(
                    p.name[: -len(evaluation.TRUTH_SUFFIX)]).exists():  # its recording is missing: a row says so
                rec = p.with_name(p.name[: -len(evaluation.TRUTH_SUFFIX)])
                rel = rec.relative_to(root).as_posix()
                entries.append(BatchEntry(rec, rel, rel.split("/")[0] if "/" in rel else ".", p))
            elif p.is_file() and _is_candidate_file(p):
                unclaimed.append(p.relative_to(root).as_posix())

    visit(root)
    # A recording's motion-capture export (the Tyrex layout's qualisys/<name>.mat) is its reference,
    # not a recording: counted with the other files, not a row.
    refs = {mocap.qualisys_mat_path(e.recording) for e in entries if e.recording.is_dir()} - {None}
    unclaimed += [e.rel for e in entries if e.recording in refs]
    entries = [e for e in entries if e.recording not in refs]
    return sorted(entries, key=lambda x: x.rel), sorted(unclaimed)


# --------------------------------------------------------------------------------------------------
# Resume


def input_signature(entry: BatchEntry) -> dict:
    """Size, latest modification time (ns) and file count of the recording and its sidecar.

    Parameters
    ----------
    entry : BatchEntry
        A recording file, or a folder (every file below it counts).

    Returns
    -------
    dict
        ``size`` (bytes), ``mtime_ns`` (0 without files) and ``files`` (count).

    Raises
    ------
    OSError
        A file cannot be examined (e.g. the sidecar is missing).
    """
    files = [entry.recording] if entry.recording.is_file() else sorted(
        x for x in entry.recording.rglob("*") if x.is_file())
    if entry.truth_path is not None:
        files.append(entry.truth_path)
    stats = [x.stat() for x in files]
    return {"size": sum(s.st_size for s in stats), "mtime_ns": max((s.st_mtime_ns for s in stats), default=0),
            "files": len(files)}


def _state_path(out_dir: Path, entry: BatchEntry) -> Path:
    return out_dir / entry.rel / STATE_NAME


def _done_row(out_dir: Path, entry: BatchEntry, settings: BatchSettings) -> dict | None:
    """The stored row when the outputs are complete and the input unchanged, else None."""
    sp = _state_path(out_dir, entry)
    try:
        state = json.loads(sp.read_text())
        sig = input_signature(entry)
    except (OSError, ValueError):
        return None
    if state.get("signature") != sig or state.get("settings") != settings.key():
        return None
    if not all((sp.parent / name).is_file() for name in state.get("files", [])):
        return None
    return state.get("row")


def plan_batch(entries, out_dir, settings: BatchSettings) -> tuple[list[int], dict[int, dict]]:
    """Split ``entries`` into those to run (indices) and those already done (index -> stored row).

    An entry is done when its ``batch.json`` state below ``out_dir`` is readable, was written with
    the same input signature (:func:`input_signature`) and settings (:meth:`BatchSettings.key`),
    and every output file it lists exists.

    Parameters
    ----------
    entries : list of BatchEntry
    out_dir : str or path-like
        The batch's output folder.
    settings : BatchSettings

    Returns
    -------
    todo : list of int
        Indices into ``entries`` to run, in order.
    done : dict of int to dict
        The stored results-table row of each entry that is done.
    """
    todo, done = [], {}
    for i, e in enumerate(entries):
        row = _done_row(Path(out_dir), e, settings)
        if row is None:
            todo.append(i)
        else:
            done[i] = row
    return todo, done


# --------------------------------------------------------------------------------------------------
# One recording


def batch_columns() -> list:
    """The columns every results table starts with, in order (the evaluation's metrics follow)."""
    return (["path", "source", "status", "error", "format", "has_truth", "duration_s", "steps",
             "distance_m", "distance_method"] + [f"distance_{m}_m" for m in (*METHODS, "integrated")]
            + ["heading_reference", "outputs", "elapsed_s"])


def _core_row(res) -> dict:
    s = res.summary()
    row = {"format": s["format"], "duration_s": s["duration_s"], "steps": s["steps"],
           "distance_m": s["distance_m"], "distance_method": s["distance_method"],
           "heading_reference": s["heading_reference"] or ""}
    for m, d in s["distance_by_method_m"].items():
        row[f"distance_{m}_m"] = d
    return {k: (math.nan if v is None else v) for k, v in row.items()}


def _unpack(task: BatchTask, tmp: Path) -> Path:
    """Write shipped bytes into ``tmp`` under the recording's own name; returns the path to read."""
    name = task.entry.recording.name
    if task.folder:
        with zipfile.ZipFile(_stdio.BytesIO(task.data)) as zf:
            zf.extractall(tmp)
    else:
        (tmp / name).write_bytes(task.data)
    return tmp / (task.member or name)


def process_task(task: BatchTask) -> tuple[dict, dict | None]:
    """Run one recording: read, pipeline, outputs, and the metrics when it has truth.

    Never raises for a bad recording: the row's ``status`` is ``"error"`` and ``error`` holds the
    one-line message, naming the recording by its relative path.

    Parameters
    ----------
    task : BatchTask
        The recording, its truth, the settings and, when shipped, its bytes.

    Returns
    -------
    row : dict
        The results-table row.
    files : dict of str to bytes, or None
        With shipped data, the output files (name -> content) for the client to write; else None
        (the worker wrote them into ``task.out_dir``).
    """
    tick = time.perf_counter()
    e = task.entry
    core: dict = {}
    files = None
    with tempfile.TemporaryDirectory(prefix="pdrkit-batch-") as tmp:
        shipped = task.data is not None
        path = _unpack(task, Path(tmp)) if shipped else e.recording
        out = Path(tmp) / "out" if shipped else Path(task.out_dir)

        def on_run(rec, res):
            rec.source = str(e.recording)
            written = write_outputs(res, out, figures=task.settings.figures)
            core.update(_core_row(res), outputs=len(written), files=sorted(p.name for p in written))

        # A sidecar that cannot be used leaves the recording run without truth (its outputs are
        # still written); the row's error column says which sidecar was not used and why.
        ev = evaluation.evaluate_recording(path, task.truth or {}, source=e.source, rel=e.rel,
                                           profile=task.settings.profile, on_run=on_run)
        ev_row = ev.row
        if task.truth_error and ev_row["status"] == "ok":
            ev_row = {**ev_row, "error": f"truth sidecar not used: {task.truth_error}"}
        if shipped and core:
            files = {name: (out / name).read_bytes() for name in core["files"]}
    names = core.pop("files", [])
    row = _merge_row(e, task, ev_row, core, names)
    row["elapsed_s"] = time.perf_counter() - tick
    return row, files


def _merge_row(e: BatchEntry, task: BatchTask, ev_row: dict, core: dict, names: list) -> dict:
    row = {c: math.nan for c in batch_columns()}
    if task.truth is not None:
        row.update({k: v for k, v in ev_row.items() if k not in ("elapsed_s", "skipped")})
    row.update(path=e.rel, source=e.source, status=ev_row["status"],
               has_truth=task.truth is not None,
               error=str(ev_row.get("error", "")).replace(str(e.recording), e.rel))
    if task.data is not None:
        row["error"] = _strip_temp(row["error"], e)
    row.update(core)
    row["outputs"] = len(names)
    row["_files"] = names
    return row


def _strip_temp(text: str, e: BatchEntry) -> str:
    """Name the recording by its relative path in a message that names the worker's copy."""
    marker = "pdrkit-batch-"
    while marker in text:
        start = text.index(marker)
        start = text.rfind(" ", 0, start) + 1
        end = text.find(e.recording.name, start)
        if end < 0:
            break
        text = text[:start] + e.rel + text[end + len(e.recording.name):]
    return text


# --------------------------------------------------------------------------------------------------
# Running many


def _task(entry: BatchEntry, out_dir: Path, settings: BatchSettings, ship: bool) -> BatchTask:
    truth, truth_error = None, ""
    if entry.truth_path is not None:
        try:
            truth = evaluation.load_truth(entry.truth_path)
        except Exception as ex:  # noqa: BLE001 - a bad sidecar: run without truth and say so
            truth_error = str(ex).replace(str(entry.recording), entry.rel)
    else:  # a recording that carries its own reference (RoNIN, OxIOD syn/) is scored against it
        truth = evaluation.implied_truth(entry.recording)
    data, member = None, ""
    companions = oxiod.companions(entry.recording) if ship else []
    if companions:  # an OxIOD sequence and its Vicon file, in its syn/ folder (which the reader reads too)
        folder = entry.recording.parent.name
        member = f"{folder}/{entry.recording.name}"
        data = _zip([(x, f"{folder}/{x.name}") for x in [entry.recording, *companions]])
    elif ship:
        data = _pack(entry.recording)
    return BatchTask(entry, str(out_dir / entry.rel), truth, truth_error, settings, data,
                     entry.recording.is_dir() or bool(member), member)


def _pack(path: Path) -> bytes | None:
    """The recording's bytes: a file as is, a folder as a zip holding the folder; None when missing
    (the worker then reports the missing path as a local run does)."""
    if path.is_file():
        return path.read_bytes()
    if not path.is_dir():
        return None
    return _zip([(x, (Path(path.name) / x.relative_to(path)).as_posix()) for x in sorted(path.rglob("*")) if x.is_file()])


def _zip(members: list) -> bytes:
    """A zip holding each ``(file, name in the zip)`` of ``members``."""
    buf = _stdio.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for x, name in members:
            zf.write(x, name)
    return buf.getvalue()


def _crash_row(entry: BatchEntry, message: str) -> dict:
    row = {c: math.nan for c in batch_columns()}
    row.update(path=entry.rel, source=entry.source, status="error", error=message,
               has_truth=entry.truth_path is not None, outputs=0, _files=None)
    return row


def _store(out_dir: Path, entry: BatchEntry, settings: BatchSettings, row: dict, files: dict | None) -> dict:
    """Write shipped files and the resume state (the client's job, once per recording)."""
    names = row.pop("_files", None)
    folder = out_dir / entry.rel
    if files is not None:
        if folder.is_dir():
            shutil.rmtree(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for name, content in files.items():
            (folder / name).write_bytes(content)
    if names is None:  # not a result of the recording: a worker or cluster failure, run it again next time
        return row
    folder.mkdir(parents=True, exist_ok=True)
    state = {"signature": input_signature(entry), "settings": settings.key(), "files": names, "row": row}
    (folder / STATE_NAME).write_text(json.dumps(state, indent=1, default=str) + "\n")
    return row


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, file=sys.stderr, disable=not enabled, unit="rec", desc="batch", dynamic_ncols=True)


def _run_local(tasks: list, jobs: int, bar):
    """Yield ``(index, (row, files) or an error message)`` as local workers finish."""
    if jobs == 1:
        for i, t in tasks:
            bar.set_postfix_str(t.entry.rel[-40:], refresh=False)
            yield i, process_task(t)
        return
    from concurrent.futures import as_completed

    with evaluation.local_pool(jobs) as pool:
        futures = {pool.submit(process_task, t): i for i, t in tasks}
        for fut in as_completed(futures):
            try:
                yield futures[fut], fut.result()
            except Exception as ex:  # noqa: BLE001 - a dead worker is a row
                yield futures[fut], f"worker failed: {type(ex).__name__}: {ex}"


def connect(scheduler: str):
    """A ``distributed.Client`` on the scheduler at ``scheduler`` (``tcp://HOST:PORT``).

    Parameters
    ----------
    scheduler : str
        The scheduler's address.

    Returns
    -------
    distributed.Client
        Not set as Dask's default client; close it when done.

    Raises
    ------
    PdrkitError
        Dask is not installed, or the scheduler does not answer within :data:`CONNECT_TIMEOUT_S`.
    """
    try:
        from distributed import Client
        from distributed.comm import parse_address
        from distributed.comm.addressing import parse_host_port
    except ImportError as ex:
        raise PdrkitError("--scheduler needs Dask distributed: pip install 'pdrkit[cluster]'") from ex
    try:
        # A malformed address is refused before a Client exists: a Client that fails in its
        # constructor prints a traceback from its finaliser 20 s later.
        protocol, location = parse_address(scheduler)
        if protocol in ("tcp", "tls"):
            parse_host_port(location)
    except (ValueError, TypeError) as ex:
        raise PdrkitError(f"{scheduler}: not a Dask scheduler address, e.g. tcp://HOST:8786 ({ex})") from None
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as ex:
        why = " ".join(str(ex).split()) or type(ex).__name__
        raise PdrkitError(f"{scheduler}: cannot reach the Dask scheduler ({why})") from ex


def wait_for_workers(scheduler: str, n_workers: int, timeout_s: float) -> None:
    """Wait until a scheduler just started at ``scheduler`` answers and has ``n_workers`` workers
    (connections refused while it starts are retried every 0.5 s).

    Parameters
    ----------
    scheduler : str
        The scheduler's address (``tcp://HOST:PORT``).
    n_workers : int
        Workers to wait for.
    timeout_s : float
        Overall time limit, s.

    Returns
    -------
    None

    Raises
    ------
    OSError or TimeoutError
        Not reached, or too few workers, within ``timeout_s``.
    """
    from distributed import Client

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with Client(scheduler, timeout=5) as c:
                c.wait_for_workers(n_workers, timeout=max(1.0, deadline - time.monotonic()))
            return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def map_on_dask(fn, items: list, scheduler: str, *, keys: list | None = None):
    """Yield ``(index, fn(item) or an error message)`` as the cluster finishes them.

    Each item is one Dask task (``pure=False``); Dask reschedules the tasks of a lost worker
    (``distributed.scheduler.allowed-failures`` times) and a task that still fails is yielded as
    its error message, never raised.

    Parameters
    ----------
    fn : callable
        Called as ``fn(item)`` on a worker; it and the items must be picklable.
    items : list
    scheduler : str
        The scheduler's address (``tcp://HOST:PORT``, :func:`connect`).
    keys : list of str, optional
        One name per item for the Dask task keys (made unique with the process id and time).

    Yields
    ------
    (int, object)
        The item's index and ``fn``'s result, or a ``"cluster task failed: ..."`` message, in the
        order the tasks finish.

    Raises
    ------
    PdrkitError
        The scheduler cannot be reached (:func:`connect`), when the iteration starts.
    """
    from distributed import as_completed

    client = connect(scheduler)
    try:
        futures = {}
        for i, item in enumerate(items):
            key = None if keys is None else f"pdrkit-{keys[i]}-{os.getpid()}-{time.time_ns()}"
            futures[client.submit(fn, item, pure=False, key=key)] = i
        for fut in as_completed(futures, loop=client.loop):
            try:
                yield futures[fut], fut.result()
            except Exception as ex:  # noqa: BLE001 - KilledWorker and the like are rows
                yield futures[fut], f"cluster task failed: {type(ex).__name__}: {' '.join(str(ex).split())}"
    finally:
        client.close()


def run_batch(corpus_dir, out_dir, *, settings: BatchSettings | None = None, jobs: int = 2,
              scheduler: str | None = None, ship_data: bool = False, progress: bool = True) -> BatchReport:
    """Run the pipeline on every recording below ``corpus_dir``; see the module docstring.

    Parameters
    ----------
    corpus_dir, out_dir : path-like
    settings : BatchSettings, optional
    jobs : int
        Local worker processes (1: in this process); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://HOST:8786``).
    ship_data : bool
        Send each recording's bytes to the worker (and its outputs back) instead of sharing paths.
    progress : bool
        A progress bar on stderr.
    """
    tick = time.perf_counter()
    settings = settings or BatchSettings()
    if not (isinstance(jobs, int) and jobs >= 1):
        raise PdrkitError(f"'jobs' must be a positive integer; got {jobs!r}")
    out = Path(out_dir)
    entries, unclaimed = find_batch_recordings(corpus_dir, exclude=out)
    if not entries:
        raise PdrkitError(f"{corpus_dir}: no recording found below this folder")
    todo, rows = plan_batch(entries, out, settings)
    if scheduler is not None:
        connect(scheduler).close()  # fail fast, before any work, when the scheduler is not there
    bar = _progress(len(todo), progress and bool(todo))
    try:
        if scheduler is not None:
            tasks = [_task(entries[i], out, settings, ship_data) for i in todo]
            done = map_on_dask(process_task, tasks, scheduler, keys=[entries[i].rel.replace("/", "_") for i in todo])
            done = ((todo[k], r) for k, r in done)
        else:
            done = _run_local([(i, _task(entries[i], out, settings, ship_data)) for i in todo], jobs, bar)
        for i, result in done:
            row, files = (_crash_row(entries[i], result), None) if isinstance(result, str) else result
            rows[i] = _store(out, entries[i], settings, row, files)
            bar.update()
    finally:
        bar.close()
    ordered = [rows[i] for i in range(len(entries))]
    tables = write_table(ordered, out)
    return BatchReport(ordered, len(todo), len(entries) - len(todo), unclaimed, tables, time.perf_counter() - tick)


def write_table(rows: list, out_dir) -> tuple:
    """Write ``results.parquet`` (pyarrow) and ``results.csv``; returns the paths written.

    Without pyarrow only the CSV is written.

    Columns: :func:`batch_columns`, then the evaluation's metric columns that some row has, then the
    rest sorted; keys starting with ``_`` are left out, and None or nan in text columns is written
    as an empty string.

    Parameters
    ----------
    rows : list of dict
        The results-table rows, in order.
    out_dir : str or path-like
        Created (with its parents) when missing; existing tables are overwritten.

    Returns
    -------
    tuple of pathlib.Path
        ``results.parquet`` (with pyarrow) and ``results.csv``.
    """
    import pandas as pd

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base = batch_columns()
    extra = [c for c in evaluation.columns() if c not in base and any(c in r for r in rows)]
    df = pd.DataFrame([{k: v for k, v in r.items() if not k.startswith("_")} for r in rows])
    df = df.reindex(columns=base + extra + sorted(set(df.columns) - set(base) - set(extra)))
    for c in df.columns:
        if df[c].dtype == object:
            df[c] = df[c].map(lambda v: "" if v is None or (isinstance(v, float) and math.isnan(v)) else str(v))
    written = []
    try:
        importlib.import_module("pyarrow")
    except ImportError:
        pass
    else:
        df.to_parquet(out / TABLE_NAMES[0], index=False, engine="pyarrow")
        written.append(out / TABLE_NAMES[0])
    df.to_csv(out / TABLE_NAMES[1], index=False, float_format="%.6g")
    written.append(out / TABLE_NAMES[1])
    return tuple(written)


# --------------------------------------------------------------------------------------------------
# pdrkit evaluate --scheduler


def evaluate_corpus_on_dask(corpus_dir, scheduler: str, *, profile=None, heading_options: dict | None = None,
                            progress: bool = True) -> list:
    """:func:`pdrkit.evaluation.evaluate_corpus` with the recordings run on a Dask cluster.

    Returns the same rows in the same order (workers read the recordings from the same paths).

    Parameters
    ----------
    corpus_dir : str or path-like
    scheduler : str
        The Dask scheduler's address (``tcp://HOST:PORT``).
    profile : StepLengthProfile, optional
    heading_options : dict, optional
        As in :func:`pdrkit.evaluation.evaluate_corpus`.
    progress : bool
        A progress bar on stderr.

    Returns
    -------
    list of Evaluation
        In the order of :func:`pdrkit.evaluation.find_recordings`; a task the cluster could not run
        is an error row.

    Raises
    ------
    PdrkitError
        ``corpus_dir`` is not a folder or holds no recording, or the scheduler cannot be reached.
    """
    entries = evaluation.find_recordings(corpus_dir)
    if not entries:
        raise evaluation.no_recordings_error(corpus_dir)
    connect(scheduler).close()
    results = {}
    bar = _progress(len(entries), progress)
    try:
        items = [(e, profile, heading_options) for e in entries]
        for i, got in map_on_dask(evaluation.evaluate_entry, items, scheduler):
            if isinstance(got, str):
                row = {c: math.nan for c in evaluation.columns()}
                row.update(path=entries[i].rel, source=entries[i].source, status="error", error=got, notes="")
                got = evaluation.Evaluation(row)
            results[i] = got
            bar.update()
    finally:
        bar.close()
    return [results[i] for i in range(len(entries))]

