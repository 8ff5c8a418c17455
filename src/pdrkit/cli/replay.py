"""``pdrkit replay RECORDING --url http://HOST:PORT/push [--speed X] [--batch-s S]``."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("replay", help="send a recording to a 'pdrkit live' server as Sensor Logger push messages")
    p.add_argument("recording", help="file, folder or zip (format detected)")
    p.add_argument("--url", required=True, help="the server's push URL, e.g. http://127.0.0.1:8000/push")
    p.add_argument("--speed", type=float, default=1.0, help="times real time (default 1; 'inf': no waiting)")
    p.add_argument("--batch-s", type=float, default=1.0, help="batch period, s (default 1, as the app)")
    p.add_argument("--token", help="the server's token (sent as Authorization: Bearer)")
    p.add_argument("--device-id", default="replay", help="deviceId sent (default 'replay')")
    p.add_argument("--session-id", help="sessionId sent (default replay-<start time in ns>)")
    p.add_argument("--no-end", action="store_true", help="do not send the end message (the server ends the session when idle)")
    p.set_defaults(func=main)


def main(args) -> int:
    import statistics

    from ..io import read
    from ..live.replay import check_push_url, push_messages, send

    check_push_url(args.url)  # before reading the recording
    rec = read(args.recording)
    msgs = push_messages(rec, batch_s=args.batch_s, device_id=args.device_id, session_id=args.session_id,
                         end=not args.no_end)
    res = send(msgs, args.url, speed=args.speed, token=args.token)
    lat = sorted(res.latency_s)
    p99 = lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else float("nan")
    print(f"{rec.source}: sent {res.messages} messages, {res.samples} samples to {args.url} "
          f"(session {msgs[0]['sessionId']}); push latency median {1000 * statistics.median(lat):.1f} ms, "
          f"p99 {1000 * p99:.1f} ms")
    return 0
