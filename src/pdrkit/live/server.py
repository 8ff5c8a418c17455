"""The live server: Sensor Logger HTTP push in, sessions on disk, live tracks out.

Routes (every one checks the token when the server has one: ``?token=T`` or
``Authorization: Bearer T``):

* ``POST /push``: one Sensor Logger message (:mod:`pdrkit.live.messages`); 200 with the counts,
  401 without the right token, 413 over ``max_body_bytes``, 400 with a one-line reason for a
  malformed message, 409 for a session that has ended; every rejection is counted by reason;
* ``GET /status``: JSON counters (sessions, samples received and stored, rejections by reason,
  unknown sensors by name, the push handler's time: median, p99, max);
* ``GET /``: the live page; ``GET /events``: its server-sent events (a snapshot of the sessions and
  their live tracks when they changed, at most every ``event_min_gap_s``, and at least every
  ``event_period_s``); ``GET /figure?device=D&session=S``: the report's track figure of a
  session's live track (Bokeh JSON, :mod:`pdrkit.live.page`), which the page embeds and then
  streams the events' new points into.

With ``phyphox`` URLs, each phone's remote-access interface is polled every ``phyphox_period_s``
(:mod:`pdrkit.live.phyphox`) and its samples go through the same store and streaming pipeline,
under ``out/phyphox-<host>-<port>/phyphox-<phyphox session>/``.

A session ends on a message with ``"end": true`` or after ``idle_s`` without a message; then the
offline pipeline (:func:`pdrkit.pipeline.run`, :func:`pdrkit.outputs.write_outputs`) runs on the
stored recording, in a worker thread (one session at a time), and writes its outputs into the
session folder.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import math
import sys
import time
from collections import Counter, deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, StreamingResponse
from starlette.routing import Route

from ..io import read
from ..outputs import write_outputs
from ..pipeline import run
from .messages import SENSOR_FIELDS, PushError, PushMessage, parse_message
from .page import live_page, session_figure_item
from .phyphox import PhyphoxError, PhyphoxPoller
from .store import ENDED_MARK, SessionStore, existing_sessions
from .stream import FED_SENSORS, StreamSettings
from .worker import StreamWorkers


@dataclass(frozen=True)
class ServerSettings:
    """Settings of :class:`LiveServer`.

    Parameters
    ----------
    token : str or None
        Required on every request when set.
    idle_s : float
        A session without a message for this long ends, s.
    max_body_bytes : int
        Larger request bodies get 413.
    figures : bool
        The session's final outputs include the PNG figures.
    event_period_s : float
        The live page gets an event at least this often, s ...
    event_min_gap_s : float
        ... and as soon as a session's live count or track changed, but at most once per this
        many seconds, s (so a step reaches the page this long, plus ``EVENT_TICK_S``, after the
        streaming pipeline counted it).
    stream : StreamSettings
        The streaming pipeline's settings.
    phyphox : tuple of str
        phyphox phones to poll (``http://HOST:PORT``), :mod:`pdrkit.live.phyphox`.
    phyphox_period_s : float
        Time between two polls of a phone, s.
    stream_workers : int
        Processes running the streaming pipelines (:class:`~pdrkit.live.worker.StreamWorkers`);
        each session runs in one of them.  One process takes at most one core: about 30 ms of CPU
        per 1 s batch and session, so one keeps up with some 30 phones on a core of its own.  On a
        2-core machine that also runs the server and the phones, two were no clear gain and, on
        a busy moment, slowed the pushes (docs/performance.md): the default is 1.
    """

    token: str | None = None
    idle_s: float = 30.0
    max_body_bytes: int = 4 * 1024 * 1024
    figures: bool = True
    event_period_s: float = 1.0
    event_min_gap_s: float = 0.25
    stream: StreamSettings = field(default_factory=StreamSettings)
    phyphox: tuple = ()
    phyphox_period_s: float = 0.5
    stream_workers: int = 1

    def __post_init__(self):
        if not self.phyphox_period_s > 0:
            raise ValueError(f"phyphox_period_s must be > 0 s; got {self.phyphox_period_s!r}")
        if not (self.idle_s > 0 and math.isfinite(self.idle_s)):
            raise ValueError(f"idle_s must be a finite number of seconds > 0; got {self.idle_s!r}")
        if not self.max_body_bytes > 0:
            raise ValueError(f"max_body_bytes must be > 0; got {self.max_body_bytes!r}")
        if self.token is not None and not self.token:
            raise ValueError("token must not be empty")
        if not (isinstance(self.stream_workers, int) and not isinstance(self.stream_workers, bool)
                and self.stream_workers >= 1):
            raise ValueError(f"stream_workers must be an integer >= 1; got {self.stream_workers!r}")


@dataclass
class Session:
    """One device's recording session while the server runs."""

    store: SessionStore
    last_seen: float
    state: str = "live"  # live, finishing, done, failed
    samples_received: int = 0
    messages: int = 0
    duplicates: int = 0
    result: dict = field(default_factory=dict)
    live: dict = field(default_factory=dict)

    def snapshot(self, with_track: bool = True) -> dict:
        """The session as ``GET /status`` and the live page's events show it.

        Parameters
        ----------
        with_track : bool, optional
            Include ``track``, the live track of the streaming pipeline's latest snapshot.

        Returns
        -------
        dict
            ``device_id``, ``session_id``, ``state`` (``live``, ``finishing``, ``done``,
            ``failed``), ``messages``, ``duplicates``, ``samples_received``, ``samples_stored``,
            ``steps_live``, ``heading_reference_live``, ``steps_provisional``, ``step_latency``
            and ``result``; with ``with_track``, ``track``: ``east_m``, ``north_m`` (m, ``[0.0]``
            before a snapshot), ``t_s`` (s), ``length_m`` (m) and ``heading_deg`` (degrees).
        """
        live = self.live
        d = {
            "device_id": self.store.device_id, "session_id": self.store.session_id, "state": self.state,
            "messages": self.messages, "duplicates": self.duplicates,
            "samples_received": self.samples_received,
            "samples_stored": int(sum(self.store.samples_stored.values())),
            "steps_live": live.get("steps", 0), "heading_reference_live": live.get("heading_reference"),
            "steps_provisional": live.get("steps_provisional", 0),
            "step_latency": live.get("step_latency"),
            "result": self.result,
        }
        if with_track:
            d["track"] = {"east_m": live.get("east_m", [0.0]), "north_m": live.get("north_m", [0.0]),
                          "t_s": live.get("step_t_s", []), "length_m": live.get("length_m", []),
                          "heading_deg": live.get("heading_deg", [])}
        return d


#: How often the live page's event stream looks for new live snapshots, s.
EVENT_TICK_S = 0.05
#: Push handling times kept for ``GET /status`` (the last ones).
PUSH_TIMES_KEPT = 100_000


def _percentiles_ms(times_s) -> dict:
    """Count, median, p99 and max of handling times (s), in ms; the time a push spends in the
    server's handler once it runs (not its wait for the event loop, nor the network)."""
    x = sorted(times_s)
    if not x:
        return {"n": 0}
    at = lambda q: round(1000 * x[min(len(x) - 1, int(q * (len(x) - 1)))], 3)  # noqa: E731
    return {"n": len(x), "median": at(0.5), "p99": at(0.99), "max": at(1.0)}


def _finished(store: SessionStore) -> dict | None:
    """The result of an ended session whose outputs are complete (its ``summary.json`` parses and
    every file it lists is there), else None: the offline run was cut short (the server killed
    while it wrote them) and must run again."""
    try:
        done = json.loads((store.path / "summary.json").read_text())
        files = done["outputs"]
        if not all(isinstance(f, str) and (store.path / f).is_file() for f in files):
            return None
        return {"steps": done["steps"], "distance_m": done["distance_m"], "files": sorted(files)}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _stored_rows(store: SessionStore) -> dict:
    """A restarted session's stored samples of the streaming sensors and its fixes, for a new
    streaming pipeline."""
    out = {}
    for name in ("orientation", *FED_SENSORS, "location"):  # orientation: the acceleration sum's sign; fixes: the declination
        fname, fields, _ = SENSOR_FIELDS[name]
        f = store.recording / fname
        if f.is_file():
            with open(f, encoding="ascii") as fh:
                next(fh, None)
                out[name] = [r for r in (_stored_row(line, len(fields)) for line in fh) if r is not None]
    return out


def _stored_row(line: str, n_fields: int):
    """``(time_ns, value or None, ...)`` of one stored CSV line, or None for a line a kill cut
    short (or any line that does not parse: it is skipped, not fatal to the restart)."""
    cells = line.rstrip("\n").split(",")
    if len(cells) != n_fields + 1:
        return None
    try:
        return (int(cells[0]), *(float(c) if c else None for c in cells[1:]))
    except ValueError:
        return None


class LiveServer:
    """The state of one ``pdrkit live`` server and its Starlette application (:attr:`app`).

    Parameters
    ----------
    out : path-like
        Sessions go to ``out/<deviceId>/<sessionId>/``; sessions found there that have not ended
        are resumed.
    settings : ServerSettings, optional
    """

    def __init__(self, out, settings: ServerSettings | None = None):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.settings = settings or ServerSettings()
        self.sessions: dict[tuple[str, str], Session] = {}
        self.rejections: Counter = Counter()
        self.unknown_sensors: Counter = Counter()
        self.samples_received = 0
        self.stopping = False
        self._tasks: set = set()
        self._unfinished: list = []  # ended sessions without outputs, found on start: run at start-up
        self.pollers = [PhyphoxPoller(u) for u in self.settings.phyphox]
        self.poll_errors: dict = {}
        self.push_handler_s: deque = deque(maxlen=PUSH_TIMES_KEPT)
        # Sessions' offline runs one at a time: many sessions ending together (the end of a class
        # walk) would otherwise hold one recording's whole pipeline in memory each, at once.
        self._finish_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pdrkit-finish")
        # Worker processes run the sessions' streaming pipelines, each session's in arrival order,
        # off the request path: a push is answered once its samples are on disk.
        self.worker = StreamWorkers(self.settings.stream, self.settings.stream_workers)
        for dev, ses in existing_sessions(self.out):
            self._resume(dev, ses)
        self.app = Starlette(routes=[
            Route("/push", self.push, methods=["POST"]),
            Route("/status", self.status, methods=["GET"]),
            Route("/events", self.events, methods=["GET"]),
            Route("/figure", self.figure, methods=["GET"]),
            Route("/", self.page, methods=["GET"]),
        ], lifespan=self._lifespan)

    def _resume(self, dev: str, ses: str) -> None:
        store = SessionStore(self.out, dev, ses)
        s = Session(store, time.monotonic())
        s.messages = len(store.message_ids)
        done = _finished(store) if store.ended else None
        if done is not None:
            s.state, s.result = "done", done
        else:
            self.worker.feed((dev, ses), _stored_rows(store))
            if store.ended:  # a server stopped (killed) between a session's end and its outputs
                s.state = "finishing"
                self._unfinished.append(s)
        self.sessions[(dev, ses)] = s

    @contextlib.asynccontextmanager
    async def _lifespan(self, app):
        loops = [asyncio.create_task(self._idle_watcher())]
        while self._unfinished:  # their offline runs, again
            task = asyncio.create_task(self._finish(self._unfinished.pop()))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)
        loops += [asyncio.create_task(self._poll_phyphox(p)) for p in self.pollers]
        try:
            yield
        finally:
            self.stopping = True
            for task in loops:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
            if self._tasks:
                await asyncio.wait(self._tasks, timeout=60)
            self._finish_pool.shutdown(wait=False, cancel_futures=True)
            self.worker.close()

    async def _idle_watcher(self) -> None:
        period = min(1.0, self.settings.idle_s / 4)
        while True:
            await asyncio.sleep(period)
            self._poll_live()  # the worker's snapshots do not pile up when no page is open
            now = time.monotonic()
            for s in list(self.sessions.values()):
                if s.state == "live" and now - s.last_seen > self.settings.idle_s:
                    self._end(s)

    async def _poll_phyphox(self, poller: PhyphoxPoller) -> None:
        """Poll one phone every ``phyphox_period_s`` and store what it measured."""
        while True:
            try:
                msg = await asyncio.to_thread(poller.poll)
                if msg is not None:
                    self.ingest_polled(msg, poller)
            except (PhyphoxError, OSError, ValueError, KeyError, TypeError, AttributeError) as e:
                # The phone is unreachable or answered something unexpected: said once, retried.
                text = str(e) if isinstance(e, PhyphoxError) else f"{poller.url}: {type(e).__name__}: {e}"
                if self.poll_errors.get(poller.url) != text:
                    print(f"pdrkit live: phyphox {text}", file=sys.stderr, flush=True)
                self.poll_errors[poller.url] = text
            else:
                self.poll_errors.pop(poller.url, None)
            await asyncio.sleep(self.settings.phyphox_period_s)

    def ingest_polled(self, msg: PushMessage, poller: PhyphoxPoller) -> None:
        """Store a polled message: numbered after the session's stored ones, and without the rows
        already on disk (a restarted server reads the phone's buffers from the start again); a
        session that has ended (idle) is followed by a new one, which holds only what the ended
        ones before it do not (a restarted poller starts again at the first of them).

        Parameters
        ----------
        msg : PushMessage
            What :meth:`PhyphoxPoller.poll <pdrkit.live.phyphox.PhyphoxPoller.poll>` returned; its
            ``message_id`` is not used.
        poller : PhyphoxPoller
            The phone's poller: its ``session_id`` names the session, and it is moved on to a new
            session (:meth:`~pdrkit.live.phyphox.PhyphoxPoller.new_session`) past each ended one.

        Notes
        -----
        A row is kept when its time is after the newest stored for its sensor (UTC epoch ns); a
        message left with no rows is not stored.
        """
        last: dict = {}  # sensor -> newest time stored by this session and the ended ones before it
        s = self.sessions.get((msg.device_id, msg.session_id))
        while s is not None:
            for n, t in s.store.last_time_ns.items():
                last[n] = max(last.get(n, -1), t)
            if s.state == "live":
                break
            poller.new_session()
            s = self.sessions.get((msg.device_id, poller.session_id))
        mid = 0 if s is None else max(s.store.message_ids, default=-1) + 1
        rows = {n: [r for r in rr if r[0] > last.get(n, -1)] for n, rr in msg.rows.items()}
        rows = {n: rr for n, rr in rows.items() if rr}
        if rows:
            self.ingest(PushMessage(mid, poller.session_id, msg.device_id, rows, {}))

    def _end(self, s: Session) -> None:
        s.state = "finishing"
        s.store.mark_ended()
        task = asyncio.create_task(self._finish(s))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _finish(self, s: Session) -> None:
        key = (s.store.device_id, s.store.session_id)
        self.worker.flush(key)
        deadline = time.monotonic() + 30.0  # the live count's last update, before the state says done
        while not self._poll_live().get(key, {}).get("flushed") and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        await asyncio.get_running_loop().run_in_executor(self._finish_pool, self._finalise, s)

    def _finalise(self, s: Session) -> None:
        """The offline pipeline on the stored recording, outputs into the session folder."""
        if not s.store.has_samples():
            s.state, s.result = "failed", {"error": "no samples stored"}
            return
        try:
            s.store.sort_by_time()
            res = run(read(s.store.recording))
            written = write_outputs(res, s.store.path, figures=self.settings.figures)
            summary = res.summary()
            s.result = {"steps": summary["steps"], "distance_m": summary["distance_m"],
                        "files": sorted(Path(p).name for p in written)}
            s.state = "done"
        except Exception as e:  # noqa: BLE001 - reported on /status, the server keeps running
            s.state, s.result = "failed", {"error": f"{type(e).__name__}: {e}"}

    def _authorised(self, request: Request) -> bool:
        token = self.settings.token
        if token is None:
            return True
        given = request.query_params.get("token")
        auth = request.headers.get("authorization", "")
        if given is None and auth.lower().startswith("bearer "):
            given = auth[7:].strip()
        return given is not None and hmac.compare_digest(given.encode(), token.encode())

    def _reject(self, reason: str, status: int, message: str) -> JSONResponse:
        self.rejections[reason] += 1
        return JSONResponse({"error": reason, "message": message}, status_code=status)

    async def _body(self, request: Request) -> bytes | None:
        """The request body, or None when it is over the limit."""
        limit = self.settings.max_body_bytes
        declared = request.headers.get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            return None
        chunks, size = [], 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > limit:
                return None
            chunks.append(chunk)
        return b"".join(chunks)

    async def push(self, request: Request) -> JSONResponse:
        tick = time.perf_counter()
        try:
            return await self._push(request)
        finally:
            self.push_handler_s.append(time.perf_counter() - tick)

    async def _push(self, request: Request) -> JSONResponse:
        if not self._authorised(request):
            return self._reject("unauthorized", 401, "missing or wrong token")
        body = await self._body(request)
        if body is None:
            return self._reject("too_large", 413, f"request body over {self.settings.max_body_bytes} bytes")
        try:
            msg = parse_message(body)
        except PushError as e:
            return self._reject(e.reason, 400, str(e))
        self.unknown_sensors.update(msg.unknown)
        stored = self.ingest(msg)
        if stored is None:
            return self._reject("session_ended", 409, f"session {msg.session_id} has ended")
        return JSONResponse({"stored": stored, "samples": msg.n_samples})

    def ingest(self, msg: PushMessage) -> bool | None:
        """Store a validated message in its session (created when new) and stream it.

        Parameters
        ----------
        msg : PushMessage
            A validated message.  A stored one's rows go to the session's streaming worker; one with
            ``end`` ends the session (also when it is a repeat).

        Returns
        -------
        bool or None
            True when stored, False for a repeat (dropped), None when its session has ended.
        """
        key = (msg.device_id, msg.session_id)
        s = self.sessions.get(key)
        if s is None:
            s = Session(SessionStore(self.out, *key), time.monotonic())
            self.sessions[key] = s
        if s.state != "live":
            return None
        s.last_seen = time.monotonic()
        self.samples_received += msg.n_samples
        s.samples_received += msg.n_samples
        stored = s.store.append(msg)
        if stored:
            s.messages += 1
            self.worker.feed(key, msg.rows)
        else:
            s.duplicates += 1
        if msg.end:
            self._end(s)
        return stored

    def _poll_live(self) -> dict:
        latest = self.worker.poll()
        for key, snap in latest.items():
            if key in self.sessions:
                self.sessions[key].live = snap
        return latest

    def status_dict(self, with_track: bool = False) -> dict:
        """The ``GET /status`` JSON (and, with the tracks, the live page's event), after taking the
        streaming workers' latest snapshots.

        Parameters
        ----------
        with_track : bool, optional
            Each session's ``track`` too (:meth:`Session.snapshot`).

        Returns
        -------
        dict
            ``sessions`` (:meth:`Session.snapshot` of each), ``samples_received``,
            ``samples_stored``, ``duplicates``, ``rejections`` (by reason), ``unknown_sensors`` (by
            name), ``push_handler_ms`` (``n``, ``median``, ``p99``, ``max`` of the push handler's
            times, ms) and ``phyphox`` (per polled phone: ``url``, ``device_id``, ``session_id``,
            ``polls``, ``samples``, ``measuring``, ``error``).
        """
        self._poll_live()
        sessions = [s.snapshot(with_track) for s in self.sessions.values()]
        return {
            "sessions": sessions,
            "samples_received": self.samples_received,
            "samples_stored": int(sum(s["samples_stored"] for s in sessions)),
            "duplicates": int(sum(s["duplicates"] for s in sessions)),
            "rejections": dict(self.rejections),
            "unknown_sensors": dict(self.unknown_sensors),
            "push_handler_ms": _percentiles_ms(self.push_handler_s),
            "phyphox": [{"url": p.url, "device_id": p.device_id, "session_id": p.session_id, "polls": p.polls,
                         "samples": p.samples, "measuring": p.measuring, "error": self.poll_errors.get(p.url)}
                        for p in self.pollers],
        }

    async def status(self, request: Request) -> JSONResponse:
        if not self._authorised(request):
            return self._reject("unauthorized", 401, "missing or wrong token")
        return JSONResponse(self.status_dict())

    async def page(self, request: Request):
        if not self._authorised(request):
            return self._reject("unauthorized", 401, "missing or wrong token")
        return HTMLResponse(live_page())

    async def figure(self, request: Request) -> JSONResponse:
        """``GET /figure?device=D&session=S``: the report's track figure of that session's live
        track (``bokeh.embed.json_item``); 404 for a session the server does not have."""
        if not self._authorised(request):
            return self._reject("unauthorized", 401, "missing or wrong token")
        key = (request.query_params.get("device", ""), request.query_params.get("session", ""))
        s = self.sessions.get(key)
        if s is None:
            return self._reject("no_session", 404, "no such session")
        self._poll_live()
        return JSONResponse(session_figure_item(s.store.path, s.live))

    async def events(self, request: Request):
        if not self._authorised(request):
            return self._reject("unauthorized", 401, "missing or wrong token")

        async def stream():
            sent_at, seen = -math.inf, -1
            while not self.stopping and not await request.is_disconnected():
                self._poll_live()
                now = time.monotonic()
                fresh = self.worker.received != seen and now - sent_at >= self.settings.event_min_gap_s
                if fresh or now - sent_at >= self.settings.event_period_s:
                    seen, sent_at = self.worker.received, now
                    yield f"data: {json.dumps(self.status_dict(with_track=True))}\n\n"
                await asyncio.sleep(EVENT_TICK_S)

        return StreamingResponse(stream(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-cache"})


__all__ = ["ENDED_MARK", "LiveServer", "ServerSettings", "Session"]
