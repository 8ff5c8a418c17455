"""Throughput of ``pdrkit batch``: local worker processes against a Dask cluster of real processes.

Simulates COUNT walks of DURATION seconds at RATE Hz (``pdrkit simulate``'s walk, seeds 0..COUNT-1;
written once into WORK/corpus and reused), then times ``pdrkit batch CORPUS --out DIR --no-figures``
as a subprocess, as a user runs it, each into a fresh output folder:

* ``--jobs 1`` and ``--jobs 2`` (local worker processes);
* ``--scheduler`` on a cluster started here from the command line, ``dask scheduler`` and
  ``dask worker ADDRESS --nworkers 2 --nthreads 1`` (two worker processes, each with its nanny),
  once with Dask's defaults and once configured for this work (``--tuned``, below).

Per run: wall time, recordings per second, the CPU seconds the work cost (the batch process and its
children for local runs; the worker processes, from psutil, for Dask: the client only waits) and the
machine's load average before and after.  Finally whether every results table is the same (the
``elapsed_s`` column left out).

The tuned cluster differs from the defaults in configuration only (a ``DASK_CONFIG`` file and a
command-line flag), not in pdrkit:

* ``distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_: null``: by default the nanny starts
  its worker with ``MALLOC_TRIM_THRESHOLD_=65536`` (Dask's "automatically trim memory", see
  https://distributed.dask.org/en/stable/worker-memory.html).  Setting that glibc parameter also
  fixes the mmap threshold at 128 kB, so every numpy temporary of more than 128 kB is mapped and
  unmapped again and its pages are faulted in afresh; a 10-minute recording spent 0.70 s of system
  time in ``pdrkit run`` with it against 0.18 s without;
* ``distributed.worker.profile.enabled: false``: no statistical profiler thread sampling the task
  thread every 10 ms;
* ``--preload pdrkit.pipeline``: the workers import pdrkit when they start, not in their first task.

    python benchmarks/batch_bench.py                      # 200 x 10 min at 100 Hz (the issue's size)
    python benchmarks/batch_bench.py --count 40           # a reduced size

The cluster's start-up is timed apart (``--scheduler`` runs on a cluster that already exists).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import psutil

from pdrkit.batch import wait_for_workers
from run import run_measured  # benchmarks/run.py: the child's CPU, memory and output, from os.wait4
from pdrkit.simulate import simulate_walk, write_simulation

#: Dask configuration of the tuned cluster (YAML, written into a DASK_CONFIG folder).
TUNED_YAML = """\
distributed:
  nanny:
    pre-spawn-environ:
      MALLOC_TRIM_THRESHOLD_: null
  worker:
    profile:
      enabled: false
"""


def make_corpus(root: Path, count: int, duration_s: float, rate_hz: float) -> float:
    tick = time.perf_counter()
    for k in range(count):
        folder = root / f"walk{k:04d}"
        if not (folder / "walk.csv.truth.json").is_file():
            write_simulation(simulate_walk(duration_s=duration_s, rate_hz=rate_hz, seed=k), folder)
    return time.perf_counter() - tick


def _env(extra: dict | None = None) -> dict:
    env = dict(os.environ)
    env.pop("PDRKIT_DEBUG", None)
    env.update(extra or {})
    return env


def timed_batch(corpus: Path, out: Path, args: list, workers: list | None = None) -> dict:
    """Run ``pdrkit batch`` into a fresh ``out``: wall time, CPU seconds, load averages, the table."""
    if out.exists():
        raise SystemExit(f"{out} exists: give a fresh --work folder")
    load0 = os.getloadavg()[0]
    cpu0 = sum(_tree_cpu(p) for p in workers or [])
    argv = [sys.executable, "-m", "pdrkit", "batch", str(corpus), "--out", str(out), "--no-figures",
            "--no-progress", *args]
    r = run_measured(argv, env=_env())
    if r["rc"] != 0:
        raise SystemExit(f"pdrkit batch {' '.join(args)} failed: {r['stderr'].strip()[-500:]}")
    wall, cpu = r["wall_s"], r["cpu_s"]
    if workers:
        cpu = sum(_tree_cpu(p) for p in workers) - cpu0
    table = pd.read_parquet(out / "results.parquet")
    return {"wall_s": wall, "cpu_s": cpu, "load": (load0, os.getloadavg()[0]),
            "table": table.drop(columns=["elapsed_s"]), "median_elapsed_s": float(table["elapsed_s"].median())}


def _tree_cpu(pid: int) -> float:
    """User + system CPU seconds of a process and its live descendants."""
    total = 0.0
    try:
        root = psutil.Process(pid)
        for p in [root, *root.children(recursive=True)]:
            with contextlib.suppress(psutil.Error):
                t = p.cpu_times()
                total += t.user + t.system
    except psutil.Error:
        pass
    return total


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def dask_cluster(work: Path, tuned: bool):
    """``dask scheduler`` and ``dask worker --nworkers 2 --nthreads 1`` on loopback; yields the
    address, the worker command's pid and the start-up time; kills both process groups at the end."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    extra, flags = {}, []
    if tuned:
        cfg = work / "dask-config"
        cfg.mkdir(exist_ok=True)
        (cfg / "pdrkit-bench.yaml").write_text(TUNED_YAML)
        extra["DASK_CONFIG"] = str(cfg)
        flags = ["--preload", "pdrkit.pipeline"]
    dask = [sys.executable, "-m", "dask"]
    logs = work / ("dask-tuned" if tuned else "dask-defaults")
    logs.mkdir(exist_ok=True)
    tick = time.perf_counter()
    procs = []
    try:
        with (logs / "scheduler.log").open("wb") as fh:
            procs.append(subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", str(port),
                                                  "--no-dashboard"], stdout=fh, stderr=subprocess.STDOUT,
                                          start_new_session=True, env=_env(extra)))
        with (logs / "worker.log").open("wb") as fh:
            procs.append(subprocess.Popen(dask + ["worker", address, "--nworkers", "2", "--nthreads", "1",
                                                  "--no-dashboard", "--host", "127.0.0.1",
                                                  "--local-directory", str(logs), *flags],
                                          stdout=fh, stderr=subprocess.STDOUT, start_new_session=True,
                                          env=_env(extra)))
        wait_for_workers(address, 2, 120.0)
        yield address, procs[1].pid, time.perf_counter() - tick
    finally:
        for p in procs:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=200)
    ap.add_argument("--duration", type=float, default=600.0, help="seconds per recording")
    ap.add_argument("--rate", type=float, default=100.0, help="Hz")
    ap.add_argument("--work", help="folder for the corpus and outputs (default: a temporary one)")
    a = ap.parse_args()
    work = Path(a.work) if a.work else Path(tempfile.mkdtemp(prefix="pdrkit-batch-bench-"))
    corpus = work / "corpus"
    t_sim = make_corpus(corpus, a.count, a.duration, a.rate)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    print(f"{a.count} simulated recordings of {a.duration:g} s at {a.rate:g} Hz in {corpus} "
          f"(simulated in {t_sim:.1f} s); pdrkit batch --no-figures; {os.cpu_count()} CPUs", flush=True)
    runs, starts = {}, {}
    for jobs in (1, 2):
        name = f"local, --jobs {jobs}"
        runs[name] = timed_batch(corpus, work / f"out-{stamp}-local{jobs}", ["--jobs", str(jobs)])
        print(f"  {name}: {runs[name]['wall_s']:.1f} s", flush=True)
    for tuned in (False, True):
        name = ("Dask, 2 workers x 1 thread, tuned (no trim threshold, no profiler, preload)" if tuned
                else "Dask, 2 workers x 1 thread (Dask defaults)")
        with dask_cluster(work, tuned) as (address, worker_pid, t_start):
            starts[name] = t_start
            runs[name] = timed_batch(corpus, work / f"out-{stamp}-dask{int(tuned)}", ["--scheduler", address],
                                     workers=[worker_pid])
        print(f"  {name}: {runs[name]['wall_s']:.1f} s", flush=True)
    print("\n| run | wall (s) | recordings/s | CPU (s) | CPU per recording (s) | median elapsed_s | load avg before -> after |")
    print("|---|---:|---:|---:|---:|---:|---|")
    for name, r in runs.items():
        print(f"| {name} | {r['wall_s']:.1f} | {a.count / r['wall_s']:.2f} | {r['cpu_s']:.0f} | "
              f"{r['cpu_s'] / a.count:.2f} | {r['median_elapsed_s']:.2f} | {r['load'][0]:.1f} -> {r['load'][1]:.1f} |")
    base = runs["local, --jobs 2"]
    for name in starts:
        r = runs[name]
        print(f"\n{name}: {100 * (r['wall_s'] / base['wall_s'] - 1):+.1f} % wall and "
              f"{100 * (r['cpu_s'] / base['cpu_s'] - 1):+.1f} % CPU against --jobs 2 "
              f"({1000 * (r['wall_s'] - base['wall_s']) / a.count:+.0f} ms per recording); cluster start-up "
              f"{starts[name]:.1f} s (not included)")
    first = next(iter(runs.values()))["table"]
    same = all(r["table"].equals(first) for r in runs.values())
    print(f"results tables identical across the {len(runs)} runs: {same}")


if __name__ == "__main__":
    main()
