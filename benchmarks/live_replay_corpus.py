"""Every walk of the corpus with an accelerometer and a gyroscope, replayed through a running
`pdrkit live` server (uvicorn in a thread, loopback) at SPEED times real time.

    python benchmarks/live_replay_corpus.py ../shared/data [--speed 20] [--out DIR]

Per walk: the live step count just before the end message (once the server's streaming pipeline
has every batch) and after it, against `pdrkit run` on the original file; the stored recording
against the samples sent (every CSV row, as text); the session's outputs against `pdrkit run` on
the stored recording (every file, summary.json without timings_s); the step latency of every step
of the final count, in recording time (the newest sample of the data it was first counted with,
minus the step's time) and in wall time (the server's streaming pipeline's clock when it first
counted the step, minus the moment the replay reached the step's sample time: the send's start
plus the step's recording time over SPEED).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_live import comparable_outputs, live_server, sent_rows, stored_rows, wait_finished  # noqa: E402

from pdrkit.io import read  # noqa: E402
from pdrkit.live.replay import push_messages, send  # noqa: E402
from pdrkit.outputs import write_outputs  # noqa: E402
from pdrkit.pipeline import run  # noqa: E402

from live_steps import walk_recordings  # noqa: E402

import numpy as np  # noqa: E402

#: Longest wait for the streaming pipeline to take the last batch, s.
CATCH_UP_S = 60.0


def _live(srv, sid: str) -> dict:
    srv.worker.poll()
    return srv.worker.latest.get(("replay", sid), {})


def _before_end(srv, sid: str, msgs) -> int:
    """The live count once the streaming pipeline has the session's last acceleration sample."""
    last_ns = max(e["time"] for m in msgs for e in m["payload"] if e["name"] == "totalacceleration")
    deadline = time.monotonic() + CATCH_UP_S
    while time.monotonic() < deadline:
        live = _live(srv, sid)
        if live.get("newest_s") is not None and live["t0_ns"] + live["newest_s"] * 1e9 >= last_ns - 1e6:
            return live["steps"]
        time.sleep(0.05)
    raise RuntimeError(f"{sid}: the streaming pipeline did not take the last batch in {CATCH_UP_S} s")


def _pct(x) -> str:
    return f"{np.median(x):.2f},{np.percentile(x, 95):.2f},{np.max(x):.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("corpus", type=Path)
    ap.add_argument("--speed", type=float, default=20.0)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    out = a.out or Path(tempfile.mkdtemp(prefix="pdrkit-live-corpus-"))
    n = ok_steps = ok_exact = ok_outputs = 0
    ok_before, data_lat, wall_lat = 0, [], []
    print("recording,offline,live_before_end,live,within_tolerance,stored_exact,outputs_identical,"
          "latency_median_s,latency_p95_s,latency_max_s,wall_latency_median_s,wall_latency_p95_s,wall_latency_max_s")
    with live_server(out / "sessions", idle_s=600) as (srv, base):
        for i, rel, rec, offline in walk_recordings(a.corpus):
            sid = f"walk{i:03d}"
            msgs = push_messages(rec, batch_s=1.0, session_id=sid)
            first_ns = msgs[0]["payload"][0]["time"]
            wall0 = time.time()
            send(msgs[:-1], base + "/push", speed=a.speed)
            before = _before_end(srv, sid, msgs)
            send(msgs[-1:], base + "/push", speed=float("inf"))
            wait_finished(srv)
            live = _live(srv, sid)
            lat = live["latencies"]
            t_rel = np.array(lat["t_s"]) + (live["t0_ns"] - first_ns) / 1e9
            wall = np.array(lat["wall_unix_s"]) - (wall0 + t_rel / a.speed)
            data_lat.append(np.array(lat["data_s"]))
            wall_lat.append(wall)
            ok_before += abs(before - offline) <= max(2, 0.02 * offline)
            ses = next(s for s in srv.status_dict()["sessions"] if s["session_id"] == f"walk{i:03d}")
            sdir = out / "sessions" / "replay" / f"walk{i:03d}"
            exact = stored_rows(sdir) == sent_rows(msgs)
            ref = out / "run" / f"walk{i:03d}"
            write_outputs(run(read(sdir / "recording")), ref, figures=False)
            same = comparable_outputs(sdir) == comparable_outputs(ref)
            within = abs(ses["steps_live"] - offline) <= max(2, 0.02 * offline)
            n += 1
            ok_steps += within
            ok_exact += exact
            ok_outputs += same
            print(f"{rel},{offline},{before},{ses['steps_live']},{within},{exact},{same},{_pct(data_lat[-1])},"
                  f"{_pct(wall)}", flush=True)
    d, w = np.concatenate(data_lat), np.concatenate(wall_lat)
    print(f"# {n} walks at {a.speed:g}x: live steps within 2 % or 2 steps {ok_steps}/{n} after the end message, "
          f"{ok_before}/{n} just before it; stored sample-exact {ok_exact}/{n}, outputs identical to pdrkit run on "
          f"the stored recording {ok_outputs}/{n}")
    print(f"# step latency over {d.size} steps, recording time: median {np.median(d):.2f} s, p95 "
          f"{np.percentile(d, 95):.2f} s, p99 {np.percentile(d, 99):.2f} s, max {d.max():.2f} s, over 2 s "
          f"{int(np.sum(d > 2))}; wall time at {a.speed:g}x: median {np.median(w):.3f} s, p95 "
          f"{np.percentile(w, 95):.3f} s, p99 {np.percentile(w, 99):.3f} s, max {w.max():.3f} s "
          f"(x {a.speed:g} in recording time at the replay speed)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
