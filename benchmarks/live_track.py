"""The live track against `pdrkit run`'s track on every walk of the corpus with an accelerometer
and a gyroscope (or the walks whose path contains --only), fed batch by batch into the streaming
pipeline the server uses (no HTTP).

    python benchmarks/live_track.py ../shared/data [--only sensorlogger --only ipin2023]

Per walk, against the run's default track (`tracks["fused"]`: the RTS smoother's heading and the
default step-length model, or GPS-calibrated lengths) and its total distance D:

- ``end_before_m``: distance between the end point of the live track shown just before the end of
  the session (the last batch in) and the run's end point;
- ``end_after_m``: the same after the end of the session (the live pipeline's last runs on the
  whole history: the causal heading filter and the model's lengths);
- ``rms_after_m``: root mean square distance between the live and the run's positions, step by step
  (the same steps after the end);
- ``end_old_m``, ``rms_old_m``: the previous live track (the streaming gyroscope heading from the
  first compass heading, the profile's fixed 0.54 m step) on the same steps, for comparison.
All as-is (no rotation); the percentages are of D.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from pathlib import Path

from pdrkit.live.replay import push_messages
from pdrkit.live.stream import StreamingPipeline, StreamSettings
from pdrkit.pipeline import run

from live_steps import walk_recordings


def _track(lengths, heading):
    east = np.concatenate([[0.0], np.cumsum(lengths * np.sin(heading))])
    north = np.concatenate([[0.0], np.cumsum(lengths * np.cos(heading))])
    return east, north


def _end(e, n, re, rn) -> float:
    return float(np.hypot(e[-1] - re[-1], n[-1] - rn[-1]))


def _rms(e, n, re, rn) -> float:
    k = min(len(e), len(re))
    return float(np.sqrt(np.mean((e[:k] - re[:k]) ** 2 + (n[:k] - rn[:k]) ** 2)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("corpus", type=Path)
    ap.add_argument("--only", action="append", help="keep the walks whose path contains this (repeatable)")
    a = ap.parse_args(argv)
    rows = []
    print("recording,distance_m,heading_reference,end_before_m,end_after_m,rms_after_m,end_old_m,rms_old_m")
    for _, rel, rec, _ in walk_recordings(a.corpus):
        if a.only and not any(o in rel for o in a.only):
            continue
        res = run(rec)
        ref = res.tracks.get("fused")
        if ref is None:
            continue
        re, rn = ref.east_m, ref.north_m
        p = StreamingPipeline(StreamSettings())
        for m in push_messages(rec, batch_s=1.0, end=False):
            p.add_payload(m["payload"])
        e0, n0 = (np.array(x) for x in p.positions())
        p.flush()
        e1, n1 = (np.array(x) for x in p.positions())
        ts = np.array(p.step_times())
        # The previous live track: the streaming filter's gyroscope heading (from the first compass
        # heading) and the fixed length, on the same steps.
        h_old = np.interp(ts, p._heading_t, p._heading) if p._heading_t else np.zeros(ts.size)
        eo, no = _track(np.full(ts.size, 0.54), h_old)
        d = float(np.sum(res.step_lengths_m))
        r = (d, _end(e0, n0, re, rn), _end(e1, n1, re, rn), _rms(e1, n1, re, rn), _end(eo, no, re, rn), _rms(eo, no, re, rn))
        rows.append(r)
        print(f"{rel},{d:.1f},{p.track.heading_reference}," + ",".join(f"{x:.2f}" for x in r[1:]), flush=True)
    if rows:
        x = np.array(rows)
        pct = 100 * x[:, 1:] / x[:, :1]
        names = ("end before", "end after", "rms after", "end old", "rms old")
        print(f"# {len(rows)} walks, median (max) in m and % of the run's distance: " + "; ".join(
            f"{nm} {np.median(x[:, i + 1]):.2f} m ({np.max(x[:, i + 1]):.2f}), {np.median(pct[:, i]):.1f} % ({np.max(pct[:, i]):.1f})"
            for i, nm in enumerate(names)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
