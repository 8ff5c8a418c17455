"""``pdrkit live --out DIR [--host 127.0.0.1] [--port 8000] [--token T] [--idle-s S] [--phyphox URL] [--no-figures] [--stream-workers N]``."""

from __future__ import annotations

import gc
import ipaddress
import math
import secrets
import signal
import socket
import sys
import threading


def register(sub) -> None:
    p = sub.add_parser("live", help="receive Sensor Logger HTTP push, track each session live, run it when it ends")
    p.add_argument("--out", required=True, help="sessions go to OUT/<deviceId>/<sessionId>/ (created)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback; any other needs a token)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (0: any free port, printed)")
    p.add_argument("--token", help="required on every request (?token=T or Authorization: Bearer T); "
                                   "generated and printed when binding beyond loopback without one")
    p.add_argument("--idle-s", type=float, default=30.0, help="a session without a message this long ends (s)")
    p.add_argument("--max-body-mb", type=float, default=4.0, help="larger request bodies get 413 (MiB)")
    p.add_argument("--phyphox", action="append", default=[], metavar="URL",
                   help="also poll this phyphox phone's remote access (http://PHONE:8080, as the app shows it); repeatable")
    p.add_argument("--no-figures", action="store_true", help="a session's final outputs without the PNG figures")
    p.add_argument("--stream-workers", type=int, metavar="N",
                   help="processes running the sessions' streaming pipelines, each session in one (default 1; "
                        "more for many phones on a machine with cores to spare)")
    p.set_defaults(func=main)


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def main(args) -> int:
    from ..errors import PdrkitError

    try:
        import uvicorn

        from ..live.server import LiveServer, ServerSettings
    except ImportError as e:
        raise PdrkitError(f"pdrkit live needs the 'live' extra (pip install 'pdrkit[live]'): {e}") from None
    if not 0 <= args.port <= 65535:
        raise PdrkitError(f"--port must be 0-65535 (0: any free port); got {args.port}")
    if args.stream_workers is not None and args.stream_workers < 1:
        raise PdrkitError(f"--stream-workers must be >= 1; got {args.stream_workers}")
    token = args.token
    if token is not None and not token.strip():
        raise PdrkitError("--token must not be empty")
    if not is_loopback(args.host) and token is None:
        token = secrets.token_urlsafe(16)
    if not (math.isfinite(args.max_body_mb) and args.max_body_mb > 0):
        raise PdrkitError(f"--max-body-mb must be a positive number of MB; got {args.max_body_mb!r}")
    try:
        extra = {} if args.stream_workers is None else {"stream_workers": args.stream_workers}
        settings = ServerSettings(token=token, idle_s=args.idle_s, max_body_bytes=int(args.max_body_mb * 2**20),
                                  figures=not args.no_figures, phyphox=tuple(args.phyphox), **extra)
    except ValueError as e:
        raise PdrkitError(f"--idle-s/--max-body-mb: {e}") from None
    try:
        server = LiveServer(args.out, settings)
    except ValueError as e:  # a --phyphox URL that is not http://HOST[:PORT]
        raise PdrkitError(str(e)) from None
    family = socket.AF_INET6 if ":" in args.host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((args.host, args.port))
    except OSError as e:
        raise PdrkitError(f"cannot listen on {args.host}:{args.port} ({e.strerror})") from None
    port = sock.getsockname()[1]
    shown = args.host if args.host not in ("0.0.0.0", "::") else socket.gethostname()
    if ":" in shown:  # an IPv6 address goes in brackets in a URL (RFC 3986)
        shown = f"[{shown}]"
    query = f"?token={token}" if token else ""
    print(f"pdrkit live: push URL http://{shown}:{port}/push{query}", flush=True)
    print(f"pdrkit live: live page http://{shown}:{port}/{query}", flush=True)
    print(f"pdrkit live: sessions under {args.out}; {len(server.sessions)} found there", flush=True)
    for p in server.pollers:
        print(f"pdrkit live: polling phyphox at {p.url} (sessions under {args.out}/{p.device_id}/)", flush=True)
    config = uvicorn.Config(server.app, log_level="warning", timeout_graceful_shutdown=5)
    # The objects alive now (the modules: numpy, pandas, scipy, bokeh, starlette; about 150,000)
    # leave the collector's generations.  A full collection traversed them all (0.1 s here, with
    # the event loop stopped), and each push creates a few thousand objects, so full collections
    # came often: they were the load test's push latency tail (benchmarks/live_load.py, 20 phones:
    # p99 120 -> 32 ms).  What is created from here on is collected as before.
    gc.collect()
    gc.freeze()
    # SIGTERM (a service manager's stop, `kill`) stops the server as Ctrl-C does.  uvicorn shuts
    # down gracefully on either, then raises the signal again for the handler that was there
    # before; with the default one, SIGTERM then killed the process before its exit clean-up
    # (a "leaked semaphore" warning from the worker's queues).  This handler ends it normally.
    main_thread = threading.current_thread() is threading.main_thread()  # (uvicorn, too, listens only there)
    previous = signal.signal(signal.SIGTERM, _terminated) if main_thread else None
    try:
        uvicorn.Server(config).run(sockets=[sock])
    except _Terminated:
        pass
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    print("pdrkit live: stopped", file=sys.stderr)
    return 0


class _Terminated(Exception):
    """SIGTERM, raised again by uvicorn after its graceful shutdown."""


def _terminated(signum, frame):
    raise _Terminated
