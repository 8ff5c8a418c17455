"""Streaming step count against `pdrkit run` on every walk of the corpus with an accelerometer and
a gyroscope, without a server (the server feeds the same StreamingPipeline, batch by batch).

    python benchmarks/live_steps.py ../shared/data [--window-s 12] [--latency-s 1] [--batch-s 1]

Prints one row per walk (offline steps, live steps after the end of the session, difference, the
live count just before the end, latency percentiles: for each step of the count after the end, the
newest sample time of the batch that first counted it minus the step's time), the number of walks within the issue's
tolerance (2 % or 2 steps) after and just before the end, and the latency over all steps.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from pdrkit.io import read
from pdrkit.live.replay import push_messages
from pdrkit.live.stream import StreamingPipeline, StreamSettings
from pdrkit.pipeline import run


def walks(corpus: Path):
    with open(corpus / "catalog.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            if row["activity"] == "walk":
                yield row["recording"]


def walk_recordings(corpus: Path):
    """``(index, path, recording, offline step count)`` of every catalog walk that reads and has an
    accelerometer and a gyroscope (the index counts every catalog walk); unreadable ones are said
    on stderr and skipped."""
    for i, rel in enumerate(walks(corpus)):
        try:
            rec = read(corpus / rel)
        except Exception as e:  # noqa: BLE001
            print(f"# {rel}: {e}", file=sys.stderr)
            continue
        if rec.accelerometer is None or rec.gyroscope is None:
            continue
        yield i, rel, rec, run(rec).summary()["steps"]


def live_steps(rec, settings: StreamSettings, batch_s: float):
    p = StreamingPipeline(settings)
    for m in push_messages(rec, batch_s=batch_s, end=False):
        p.add_payload(m["payload"])
    before = p.steps
    p.flush()
    return p, before


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("corpus", type=Path)
    ap.add_argument("--window-s", type=float, default=StreamSettings.window_s)
    ap.add_argument("--latency-s", type=float, default=StreamSettings.latency_s)
    ap.add_argument("--batch-s", type=float, default=1.0)
    a = ap.parse_args(argv)
    s = StreamSettings(window_s=a.window_s, latency_s=a.latency_s)
    ok = ok_before = n = 0
    pooled = []
    print("recording,offline,live,diff,live_before_end,median_latency_s,p95_latency_s,max_latency_s")
    for _, rel, rec, offline in walk_recordings(a.corpus):
        p, before_flush = live_steps(rec, s, a.batch_s)
        lat = p.step_latencies().data_s
        lat = lat if lat.size else np.array([np.nan])
        pooled += lat.tolist()
        tol = max(2, 0.02 * offline)
        ok += abs(p.steps - offline) <= tol
        ok_before += abs(before_flush - offline) <= tol
        n += 1
        print(f"{rel},{offline},{p.steps},{p.steps - offline},{before_flush},{np.median(lat):.2f},{np.percentile(lat, 95):.2f},{np.max(lat):.2f}", flush=True)
    print(f"# within 2 % or 2 steps: {ok}/{n} after the end of the session, {ok_before}/{n} just before it "
          f"(the count shown while the last batch was in)")
    print(f"# step latency (recording time from each step of the final count to the newest sample of the "
          f"batch that first counted it) over all walks ({len(pooled)} steps): median {np.median(pooled):.2f} s, "
          f"p95 {np.percentile(pooled, 95):.2f} s, p99 {np.percentile(pooled, 99):.2f} s, max {np.max(pooled):.2f} s, "
          f"over {s.bound_s:g} s: {int(np.sum(np.array(pooled) > s.bound_s))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
