"""The streaming pipelines of the sessions, in worker processes.

The detector reruns hold the interpreter for tens of milliseconds per batch; in the server's own
process they stalled every push (20 phones: p99 push latency 0.5-1.4 s, measured with
``benchmarks/live_load.py``).  The server sends each stored message's rows to the session's worker
process through a queue and reads back, per session, a small snapshot (count, track, latency) at
most every 0.5 s while its batches come in (the server drains them when it sends the live page an
event, and every second).  :class:`StreamWorkers` spreads the sessions over several such processes
(each session stays in one, so its batches keep their order): one process is one core, and a
whole-history rerun of one session then holds up only the sessions beside it in that process.
"""

from __future__ import annotations

import gc
import itertools
import math
import multiprocessing
import os
import queue
import signal
import threading
import time

import numpy as np

from .messages import SENSOR_FIELDS
from .stream import FED_SENSORS, StreamingPipeline, StreamSettings, latency_summary, rows_to_arrays, valid_fix

#: Orientation rows of a message passed on (the sign test needs a few).
ORIENTATION_ROWS = 20
#: Positions of time and the quaternion's w, x, y, z in a stored ``orientation`` row.
_QUATERNION_COLUMNS = tuple(1 + SENSOR_FIELDS["orientation"][1].index(k) for k in ("qw", "qx", "qy", "qz"))
#: Longest track sent back (the last positions), points.
MAX_TRACK_POINTS = 2000
#: Niceness added to the worker process where the idle scheduling class is not available.
WORKER_NICE = 10
#: Most queued items taken at once (batches of one session among them are fed as one).
MAX_COALESCED = 200


def _snapshot(p: StreamingPipeline, flushed: bool) -> dict:
    table = p.step_table()  # the heading and lengths of every step, computed once
    east, north = p.positions(table)
    t0 = None if p.t0_ns is None else p.t0_ns / 1e9
    ts, h, length = (x[-MAX_TRACK_POINTS:] for x in table)
    heading_deg = np.degrees(h) % 360.0
    return {"steps": p.steps, "steps_provisional": len(p.track.provisional_t_s) + len(p.track.early_t_s),
            "east_m": east[-MAX_TRACK_POINTS - 1:], "north_m": north[-MAX_TRACK_POINTS - 1:],
            "step_t_s": np.round(ts, 3).tolist(), "length_m": np.round(length, 3).tolist(),
            "heading_deg": np.round(heading_deg, 1).tolist(),
            "step_latency": latency_summary(p.step_latencies(), p.settings.bound_s, t0),
            "heading_reference": p.track.heading_reference, "flushed": flushed,
            "newest_s": p.newest_s if math.isfinite(p.newest_s) else None, "t0_ns": p.t0_ns,
            "latencies": _latencies(p) if flushed else None}


def _latencies(p: StreamingPipeline) -> dict:
    """Every step's latency records (:meth:`StreamingPipeline.step_latencies`), as lists."""
    lat = p.step_latencies()
    return {"t_s": lat.t_s.tolist(), "data_s": lat.data_s.tolist(), "wall_unix_s": lat.wall_unix_s.tolist()}


def _merge(feeds: list) -> dict:
    """The rows of several batches of one session as one batch (sensor -> (times, values); ``fix``
    -> the earliest fix)."""
    out = {}
    for name in ("orientation", *FED_SENSORS):  # the orientation first, for the sign of accelerometer + gravity
        parts = [f[name] for f in feeds if name in f]
        if parts:
            out[name] = (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
    fixes = [f["fix"] for f in feeds if "fix" in f]
    if fixes:
        out["fix"] = min(fixes)
    return out


#: Positions of time, latitude, longitude and altitude in a stored ``location`` row.
_FIX_COLUMNS = tuple(1 + SENSOR_FIELDS["location"][1].index(k) for k in ("latitude", "longitude", "altitude"))


def earliest_fix(rows) -> tuple | None:
    """``(time_ns, lat_deg, lon_deg, alt_m)`` of the earliest ``location`` row whose position is a
    :func:`~pdrkit.live.stream.valid_fix` (rows as :class:`~pdrkit.live.messages.PushMessage`
    holds them), or None.

    Parameters
    ----------
    rows : sequence of tuple or None
        ``location`` rows ``(time_ns, bearingAccuracy, ..., altitude, longitude, latitude)`` in
        :data:`~pdrkit.live.messages.SENSOR_FIELDS` order, time in UTC epoch ns; None or empty:
        no fix.

    Returns
    -------
    tuple or None
        ``(time_ns, lat_deg, lon_deg, alt_m)`` (``alt_m`` nan when the row has none; of two rows
        at the same time, the first), or None when no row has a valid position.
    """
    ilat, ilon, ialt = _FIX_COLUMNS
    best = None
    for r in rows or ():
        lat, lon = r[ilat], r[ilon]
        if not valid_fix(lat, lon):
            continue
        if best is None or r[0] < best[0]:
            best = (r[0], lat, lon, math.nan if r[ialt] is None else r[ialt])
    return best


def _drain(inq, first, max_items: int) -> list:
    """``first`` and whatever else is already waiting (at most ``max_items``)."""
    items = [first]
    while first is not None and len(items) < max_items:
        try:
            items.append(inq.get_nowait())
        except queue.Empty:
            break
        if items[-1] is None:
            break
    return items


def _lower_priority() -> None:
    """Run this process below the server: in Linux's idle scheduling class where there is one (it
    gets a core only when nothing else wants one, so a push waits for a detector rerun only until
    the kernel preempts it), else at ``os.nice(WORKER_NICE)``."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        return
    except (AttributeError, OSError):
        pass
    if hasattr(os, "nice"):
        os.nice(WORKER_NICE)


def _exit_with_the_server() -> None:
    """End this process as soon as the server's process is gone.  A server that is killed
    (SIGKILL, a crash) cannot stop its worker, which would otherwise wait forever as an orphan:
    blocked reading a message the server was killed while writing, or writing snapshots no one
    reads.  Nothing is lost: the samples are on disk, and this process holds only its view."""
    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch():
        parent.join()  # waits on the parent's sentinel, which closes when it dies
        os._exit(0)

    threading.Thread(target=watch, name="pdrkit-live-stream-parent", daemon=True).start()


def _worker_main(settings: StreamSettings, inq, outq, period_s: float) -> None:
    """Run the pipelines; send a session's snapshot at most every ``period_s`` while batches come
    in, when the input is idle for ``period_s``, and at once on a flush (so what waits in the
    output queue stays bounded, whether or not anyone reads it).

    The worker runs at a lower priority than the server (:func:`_lower_priority`): storing a push
    comes before its live view.  When batches wait in the queue (the machine is busy), each session's waiting
    batches are fed as one, so the detector reruns once for them: the live view falls behind by
    the wait, instead of the queue growing.
    """
    # Ctrl-C, and a SIGTERM sent to the whole process group (a service manager's stop), stop the
    # server, which then stops this process once its work in hand is done (StreamWorker.close).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _lower_priority()
    gc.collect()
    gc.freeze()  # the imported modules leave the collector's generations (see pdrkit.cli.live)
    pipelines: dict = {}
    dirty: set = set()
    sent_at: dict = {}
    _exit_with_the_server()
    while True:
        try:
            first = inq.get(timeout=period_s if dirty else None)
        except queue.Empty:
            for key in dirty:
                outq.put((key, _snapshot(pipelines[key], False)))
                sent_at[key] = time.monotonic()
            dirty.clear()
            continue
        pending: dict = {}  # session -> its batches waiting, in arrival order
        for item in _drain(inq, first, MAX_COALESCED):
            if item is None:
                return
            kind, key, rows = item
            p = pipelines.setdefault(key, StreamingPipeline(settings))
            if kind == "feed":
                pending.setdefault(key, []).append(rows)
                continue
            if key in pending:
                _feed(p, _merge(pending.pop(key)))
            p.flush()
            outq.put((key, _snapshot(p, True)))
            # An ended session takes no more batches (the server answers 409): its history goes.
            del pipelines[key]
            sent_at.pop(key, None)
            dirty.discard(key)
        for key, feeds in pending.items():
            _feed(pipelines[key], _merge(feeds) if len(feeds) > 1 else feeds[0])
            dirty.add(key)
            if time.monotonic() - sent_at.get(key, -math.inf) >= period_s:
                outq.put((key, _snapshot(pipelines[key], False)))
                sent_at[key] = time.monotonic()
                dirty.discard(key)


def _feed(p: StreamingPipeline, rows: dict) -> None:
    if "fix" in rows:
        p.add_fix(*rows["fix"])
    if "orientation" in rows:
        p.add_orientation(*rows["orientation"])
    for name in FED_SENSORS:
        if name in rows:
            p.add_arrays(name, *rows[name])


class StreamWorker:
    """A process holding one :class:`~pdrkit.live.stream.StreamingPipeline` per session.

    Parameters
    ----------
    settings : StreamSettings
    snapshot_period_s : float
        A session's snapshot is sent back at most this often while its batches come in, s.
    """

    def __init__(self, settings: StreamSettings, snapshot_period_s: float = 0.5):
        ctx = multiprocessing.get_context("spawn")
        self._in, self._out = ctx.Queue(), ctx.Queue()
        self._proc = ctx.Process(target=_worker_main, args=(settings, self._in, self._out, snapshot_period_s),
                                 name="pdrkit-live-stream", daemon=True)
        self._proc.start()
        self.latest: dict = {}
        self.received = 0  # snapshots taken so far

    def feed(self, key, rows: dict) -> None:
        """Queue a message's rows (sensor name -> rows ``(time_ns, z, y, x)``, and ``location`` rows)
        for session ``key``, as arrays (a few objects to pickle, not one per sample), with the
        message's earliest valid fix (:func:`earliest_fix`).

        Parameters
        ----------
        key : hashable, picklable
            The session (the server's ``(device_id, session_id)``).
        rows : dict of str to list of tuple
            Sensor name -> rows as :class:`~pdrkit.live.messages.PushMessage`'s ``rows`` holds
            them (time UTC epoch ns first).  The rows of :data:`~pdrkit.live.stream.FED_SENSORS`
            are sent; the first :data:`ORIENTATION_ROWS` ``orientation`` quaternions too, unless
            the message has ``totalacceleration`` rows; of ``location``, only the earliest valid
            fix.  Other sensors are left out.
        """
        feed = {k: rows_to_arrays(rows[k]) for k in FED_SENSORS if rows.get(k)}
        if rows.get("orientation") and "totalacceleration" not in feed:
            q = rows["orientation"][:ORIENTATION_ROWS]
            feed["orientation"] = (np.fromiter((r[0] for r in q), dtype=np.int64, count=len(q)),
                                   np.array([[r[i] for i in _QUATERNION_COLUMNS] for r in q], dtype=float))
        fix = earliest_fix(rows.get("location"))
        if fix is not None:
            feed["fix"] = fix
        self._in.put(("feed", key, feed))

    def flush(self, key) -> None:
        """Queue the end of session ``key`` (its last detector run counts every step).

        Parameters
        ----------
        key : hashable, picklable
            The session.  The worker then sends its snapshot with ``flushed`` true and drops its
            pipeline.
        """
        self._in.put(("flush", key, None))

    def poll(self) -> dict:
        """Take every snapshot that arrived; session key -> its latest snapshot."""
        while True:
            try:
                key, snap = self._out.get_nowait()
            except queue.Empty:
                return self.latest
            self.latest[key] = snap
            self.received += 1

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop the process once it has done the work queued (killed after ``timeout_s``).

        Parameters
        ----------
        timeout_s : float, optional
            Longest wait for the process to end, s (wall clock); the snapshots arriving meanwhile
            are taken (:meth:`poll`).  Then the queues are closed.
        """
        self._request_stop()
        self._wait_stopped(time.monotonic() + timeout_s)

    def _request_stop(self) -> None:
        self._in.put(None)

    def _wait_stopped(self, deadline: float) -> None:
        while self._proc.is_alive() and time.monotonic() < deadline:
            self.poll()
            self._proc.join(0.1)
        if self._proc.is_alive():
            self._proc.kill()  # it ignores SIGTERM (see _worker_main)
            self._proc.join(10.0)
        for q in (self._in, self._out):
            q.close()
            q.join_thread()


class StreamWorkers:
    """Sessions spread over ``n`` :class:`StreamWorker` processes, with the same interface.

    A session goes to the process with the fewest open sessions when its first batch comes (ties:
    the first), and stays there, also after it is flushed (should it be fed again, its snapshots
    then keep their order in that process's queue), so its batches are fed in order.

    Parameters
    ----------
    settings : StreamSettings
    n : int
        Worker processes (at least 1).
    snapshot_period_s : float
        As :class:`StreamWorker`.
    """

    def __init__(self, settings: StreamSettings, n: int = 1, snapshot_period_s: float = 0.5):
        if not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
            raise ValueError(f"the number of stream workers must be an integer >= 1; got {n!r}")
        self.workers: list = []
        try:
            for _ in range(n):
                self.workers.append(StreamWorker(settings, snapshot_period_s))
        except BaseException:
            self.close()  # the ones already started
            raise
        self._of: dict = {}  # session -> index of its worker (kept after a flush)
        self._open: set = set()  # sessions fed and not flushed since
        self._live = [0] * n  # open sessions of each worker

    def _worker(self, key) -> StreamWorker:
        i = self._of.get(key)
        if i is None:
            i = self._of[key] = min(range(len(self.workers)), key=self._live.__getitem__)
        if key not in self._open:
            self._open.add(key)
            self._live[i] += 1
        return self.workers[i]

    def feed(self, key, rows: dict) -> None:
        """:meth:`StreamWorker.feed` on the session's worker.

        Parameters
        ----------
        key : hashable, picklable
            The session; its first feed places it on the worker with the fewest open sessions.
        rows : dict of str to list of tuple
            As :meth:`StreamWorker.feed`.
        """
        self._worker(key).feed(key, rows)

    def flush(self, key) -> None:
        """:meth:`StreamWorker.flush` on the session's worker, which then drops the session's
        pipeline.

        Parameters
        ----------
        key : hashable, picklable
            The session; it stays on its worker, and no longer counts as open there.
        """
        self._worker(key).flush(key)
        self._open.discard(key)
        self._live[self._of[key]] -= 1

    @property
    def received(self) -> int:
        """Snapshots taken so far, from every worker."""
        return sum(w.received for w in self.workers)

    @property
    def latest(self) -> dict:
        """Session key -> its latest snapshot taken (by :meth:`poll`), from every worker."""
        return dict(itertools.chain.from_iterable(w.latest.items() for w in self.workers))

    def poll(self) -> dict:
        """Take every snapshot that arrived; session key -> its latest snapshot."""
        for w in self.workers:
            w.poll()
        return self.latest

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop every worker (:meth:`StreamWorker.close`), all asked at once, within ``timeout_s``.

        Parameters
        ----------
        timeout_s : float, optional
            Longest wait for all of them together, s (wall clock); a worker still running then is
            killed.
        """
        for w in self.workers:
            w._request_stop()
        deadline = time.monotonic() + timeout_s
        for w in self.workers:
            w._wait_stopped(deadline)
