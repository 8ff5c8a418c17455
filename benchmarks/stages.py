"""CPU seconds of every stage of one ``pdrkit run --no-figures``, in this process (not a test).

Usage, from the repository root (with ``src`` on ``PYTHONPATH``)::

    OPENBLAS_NUM_THREADS=1 python benchmarks/stages.py RECORDING [--causal]

(``pdrkit run`` sets one BLAS thread itself; this script does not go through the CLI.)  ``--causal``
runs the causal filter instead of the smoother, as ``pdrkit run --causal`` does.  Each stage
function is wrapped where the pipeline looks it up and timed with ``time.process_time`` (CPU of
the process); the peak and current resident memory after each call are printed where the peak
grew.  Stages nest (``heading.*`` are parts of ``estimate_heading``; ``read: sanity.clean_stream``
is part of ``build_recording``); the outputs' remainder (``summary.json``, removing stale files) is
``write_outputs`` minus the files listed.
"""
import sys, time, resource, tempfile, json, importlib
CAUSAL = "--causal" in sys.argv[2:]
T = time.process_time
out = {}
def cur():
    for l in open('/proc/self/status'):
        if l.startswith('VmRSS'): return int(l.split()[1]) / 1024
def rss(): return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
t0 = T()
import numpy as np
out["import numpy"] = T() - t0
t = T(); import pdrkit.io, pdrkit.pipeline, pdrkit.outputs; out["import pdrkit (io, pipeline, outputs)"] = T() - t
t = T()
for name in pdrkit.io._READERS:
    pdrkit.io._reader(name)
out["import the readers (sniff; tyrex imports pandas)"] = T() - t
t = T(); import pandas; out["import pandas (if not yet)"] = T() - t

acc = {}
mem = []
def wrap(modname, fname, label):
    mod = importlib.import_module(modname)
    f = getattr(mod, fname, None)
    if f is None:  # a step an older tree does not have (to run this script on a base tree)
        return None
    def w(*a, **k):
        t = T()
        try:
            return f(*a, **k)
        finally:
            acc[label] = acc.get(label, 0.0) + T() - t
            mem.append((label, rss(), cur()))
    setattr(mod, fname, w)
    return f

# readers
wrap("pandas", "read_csv", "read: pandas.read_csv")
wrap("pdrkit.io.generic_csv", "build_recording", "read: build_recording (sanity)")
import pdrkit.recording as R
wrap("pdrkit.recording", "clean_stream", "read: sanity.clean_stream")
wrap("pdrkit.io", "cut_lines", "read: cut_lines")
wrap("pdrkit.pipeline", "detect_steps", "steps: detect_steps")
wrap("pdrkit.pipeline", "step_features", "distance: step_features")
wrap("pdrkit.pipeline", "step_lengths", "distance: step_lengths x6")
wrap("pdrkit.pipeline", "integrated_distance", "distance: integrated_distance")
wrap("pdrkit.pipeline", "choose_lengths", "gps calibration: choose_lengths")
wrap("pdrkit.pipeline", "estimate_heading", "heading: estimate_heading")
E = "pdrkit.heading.estimate"
for fn in ("_common_grid", "_verticals", "declination", "_gyroscope", "self_calibration", "_magnetometer", "_field_test", "heading_rate", "turning",
           "_screen_compass", "orientation_azimuth", "_fuse", "_smooth", "orientation_heading", "_fit_offset", "_apply_offset_fit"):
    wrap(E, fn, f"heading.{fn}")
wrap(E, "fuse_heading", "heading._fuse: fuse_heading")
wrap("pdrkit.pipeline", "source_tracks", "track: source_tracks")
wrap("pdrkit.pipeline", "anchor_tracks", "track: anchor_tracks")
wrap("pdrkit.pipeline", "compare_tracks_with_gps", "track: compare_tracks_with_gps")
wrap("pdrkit.pipeline", "floor_stage", "floors")
wrap("pdrkit.pipeline", "sanity_notes", "sanity notes")
wrap("pdrkit.outputs", "write_steps_csv", "out: steps.csv")
wrap("pdrkit.outputs", "write_heading_csv", "out: heading.csv")
wrap("pdrkit.outputs", "write_track_csv", "out: track*.csv (4)")
wrap("pdrkit.outputs", "local2geodetic", "out: local2geodetic (4)")
wrap("pdrkit.outputs", "write_geojson", "out: track.geojson")
wrap("pdrkit.outputs", "write_gpx", "out: track.gpx")
from pdrkit.io import read
from pdrkit.pipeline import run
from pdrkit.outputs import write_outputs
t = T(); rec = read(sys.argv[1]); out["read (total)"] = T() - t; out["rss after read"] = rss()
if CAUSAL:
    from dataclasses import replace
    from pdrkit.heading import HeadingSettings
    options = {"settings": replace(HeadingSettings(), smoother=None)}
else:
    options = None
t = T(); res = run(rec, heading_options=options); out["run (total)"] = T() - t; out["rss after run"] = rss()
from pdrkit.cli import release_freed_memory
release_freed_memory()  # as pdrkit run does between the pipeline and the outputs
with tempfile.TemporaryDirectory() as d:
    t = T(); write_outputs(res, d, figures=False); out["write_outputs (total)"] = T() - t
out["rss peak"] = rss()
out["write_outputs: summary.json and the rest"] = out["write_outputs (total)"] - sum(
    v for k, v in acc.items() if k.startswith("out:"))
out["total CPU"] = T()
for k, v in out.items():
    print(f"{k:55s} {v:8.3f}")
print()
for k, v in acc.items():
    print(f"{k:55s} {v:8.3f}")
print()
prev = 0
for label, m, c in mem:
    if m > prev + 5 or "estimate_heading" in label or "read" in label or "steps" in label:
        print(f"max RSS {m:7.0f} MB, current {c:7.0f} MB after {label}")
        prev = m
