"""pdrkit speed and memory benchmark (not part of the test suite).

Usage, from the repository root::

    python benchmarks/run.py                      # 1m,10m,1h,10h; peers included
    python benchmarks/run.py --sizes 1m,1h --repeat 3 --update-doc docs/performance.md

What it does, in one run:

1. simulates walks of each size at 100 Hz with ``pdrkit simulate`` (accelerometer, gyroscope,
   magnetometer, orientation, GPS at 1 Hz), cached under ``benchmarks/.cache`` (git-ignored) and
   regenerated when the simulator's source changes;
2. times ``pdrkit run REC --out DIR --no-figures`` as a subprocess: wall time (median of
   ``--repeat``) and peak resident memory of that process (``os.wait4`` -> ``ru_maxrss``);
3. in a fresh worker process, times each stage: imports, read, the pipeline's own
   ``RunResult.timings_s`` (steps, distance, heading, path), writing the outputs, and the peak memory
   after each;
4. in another worker, times the heading fusion alone (``pdrkit.fusion.fuse_heading``, samples/s),
   the streaming ``HeadingKalman.update`` loop, imufusion's per-sample AHRS loop and ahrs' Madgwick
   filter on the same samples (ahrs only up to ``--ahrs-max``; longer sizes are extrapolated
   linearly from the longest measured and marked so);
5. times ``pdrkit --version`` and ``pdrkit --help`` and lists which of scipy, pandas, matplotlib
   ``python -X importtime`` sees them import.

Results: a Markdown report on stdout, JSON next to the cache (``--json`` to choose), and with
``--update-doc FILE`` the report replaces the block between ``<!-- bench:begin -->`` and
``<!-- bench:end -->`` in FILE.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"
CACHE = REPO / "benchmarks" / ".cache"
RATE_HZ = 100.0
SIZES = {"1m": 60.0, "10m": 600.0, "1h": 3600.0, "10h": 36000.0}
HEAVY = ("scipy", "pandas", "matplotlib")
BEGIN, END = "<!-- bench:begin -->", "<!-- bench:end -->"


# --------------------------------------------------------------------------------------- helpers
def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.pop("PDRKIT_DEBUG", None)
    # As the CLI sets before importing numpy (pdrkit.cli.BLAS_THREAD_VARIABLES), for the in-process workers.
    for name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(name, "1")
    return env


def run_measured(argv, *, cwd=None, env=None) -> dict:
    """Run a subprocess, reaped with ``os.wait4``: wall time (s), the child's own CPU time (user +
    system, s) and peak RSS (MB), exit status, output.  ``env``: default this tree's ``src`` first
    on ``PYTHONPATH`` and one BLAS thread."""
    with tempfile.TemporaryFile() as fo, tempfile.TemporaryFile() as fe:
        t0 = time.perf_counter()
        p = subprocess.Popen(argv, stdout=fo, stderr=fe, env=_env() if env is None else env, cwd=cwd)
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        fo.seek(0)
        fe.seek(0)
        return {"wall_s": wall, "cpu_s": ru.ru_utime + ru.ru_stime, "rc": p.returncode, "rss_mb": ru.ru_maxrss / 1024.0,
                "stdout": fo.read().decode(errors="replace"), "stderr": fe.read().decode(errors="replace")}


def pdrkit_cmd(*args) -> list:
    return [sys.executable, "-m", "pdrkit", *map(str, args)]


def _source_stamp() -> str:
    h = hashlib.sha256()
    for rel in ("src/pdrkit/simulate.py", "src/pdrkit/_fastcsv.py", "src/pdrkit/cli/simulate.py"):
        p = REPO / rel
        if p.exists():
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def machine() -> dict:
    info = {"python": platform.python_version(), "platform": platform.platform(), "cpus": os.cpu_count()}
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in lscpu.splitlines():
            k, _, v = line.partition(":")
            if k.strip() in ("Model name", "CPU(s)", "Thread(s) per core", "L2 cache", "L3 cache", "CPU max MHz", "BogoMIPS"):
                info[k.strip()] = v.strip()
    except OSError:
        pass
    try:
        with open("/proc/meminfo") as fh:
            info["memory"] = f"{int(fh.readline().split()[1]) / 1024**2:.0f} GB"
    except (OSError, ValueError, IndexError):
        pass
    code = ("import json, importlib.metadata as m\n"
            "out = {}\n"
            "for p in ('numpy', 'scipy', 'pandas', 'imufusion', 'ahrs', 'matplotlib', 'pymap3d'):\n"
            "    try: out[p] = m.version(p)\n"
            "    except Exception: out[p] = None\n"
            "import pdrkit; out['pdrkit'] = pdrkit.__version__\n"
            "print(json.dumps(out))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env())
    info["versions"] = json.loads(r.stdout) if r.returncode == 0 else {}
    try:
        info["commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                        cwd=REPO).stdout.strip()
    except OSError:
        info["commit"] = None
    return info


# ------------------------------------------------------------------------------------ recordings
def ensure_recording(label: str, duration_s: float, cache: Path, log) -> dict:
    d = cache / f"walk-{label}-{RATE_HZ:g}hz"
    stamp = {"duration_s": duration_s, "rate_hz": RATE_HZ, "seed": 0, "source": _source_stamp()}
    sfile = d / "stamp.json"
    csv = d / "walk.csv"
    if csv.exists() and sfile.exists() and json.loads(sfile.read_text()) == stamp:
        return {"path": csv, "generated": None, "bytes": csv.stat().st_size}
    if d.exists():
        shutil.rmtree(d)
    log(f"  simulating {label} ({duration_s:g} s at {RATE_HZ:g} Hz) ...")
    r = run_measured(pdrkit_cmd("simulate", "--duration", duration_s, "--rate", RATE_HZ, "--out", d, "--seed", 0))
    if r["rc"] != 0:
        raise SystemExit(f"pdrkit simulate failed: {r['stderr']}")
    sfile.write_text(json.dumps(stamp))
    return {"path": csv, "generated": {"wall_s": r["wall_s"], "rss_mb": r["rss_mb"]}, "bytes": csv.stat().st_size}


# ------------------------------------------------------------------------------------- measuring
def bench_cli(csv: Path, repeat: int) -> dict:
    walls, rss, timings = [], [], None
    with tempfile.TemporaryDirectory(prefix="pdrkit-bench-") as tmp:
        for i in range(repeat):
            out = Path(tmp) / f"out{i}"
            r = run_measured(pdrkit_cmd("run", csv, "--out", out, "--no-figures"))
            if r["rc"] != 0:
                return {"error": r["stderr"].strip().splitlines()[-1] if r["stderr"].strip() else f"exit {r['rc']}"}
            walls.append(r["wall_s"])
            rss.append(r["rss_mb"])
            summary = json.loads((out / "summary.json").read_text())
            timings = summary.get("timings_s")
            steps = summary.get("steps")
            skipped = summary.get("skipped", [])
    return {"wall_s": statistics.median(walls), "walls_s": walls, "rss_mb": max(rss), "timings_s": timings,
            "steps": steps, "skipped": skipped}


def bench_worker(kind: str, csv: Path, extra: list) -> dict:
    r = run_measured([sys.executable, str(Path(__file__).resolve()), f"--_{kind}", str(csv), *map(str, extra)])
    if r["rc"] != 0:
        return {"error": (r["stderr"].strip().splitlines() or [f"exit {r['rc']}"])[-1], "stderr": r["stderr"][-2000:]}
    res = json.loads(r["stdout"].strip().splitlines()[-1])
    res["process_rss_mb"] = r["rss_mb"]
    res["process_wall_s"] = r["wall_s"]
    return res


def bench_startup(repeat: int = 5) -> dict:
    out = {}
    for flag in ("--version", "--help"):
        walls = []
        for _ in range(repeat):
            r = run_measured(pdrkit_cmd(flag))
            walls.append(r["wall_s"])
        it = subprocess.run([sys.executable, "-X", "importtime", "-m", "pdrkit", flag], capture_output=True, text=True,
                            env=_env())
        mods = [ln.split("|")[-1].strip() for ln in it.stderr.splitlines() if ln.startswith("import time:")]
        heavy = sorted({m.split(".")[0] for m in mods if m.split(".")[0] in HEAVY})
        out[flag] = {"wall_s": statistics.median(walls), "walls_s": walls, "modules": len(mods), "heavy_imports": heavy}
    # Python itself and bare numpy, for scale.
    out["python -c pass"] = {"wall_s": statistics.median(run_measured([sys.executable, "-c", "pass"])["wall_s"] for _ in range(repeat))}
    out["python -c 'import numpy'"] = {"wall_s": statistics.median(
        run_measured([sys.executable, "-c", "import numpy"])["wall_s"] for _ in range(repeat))}
    return out


# ---------------------------------------------------------------------------------------- workers
def _rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def worker_stages(csv: str) -> dict:
    """Stage times of one pipeline run in this (fresh) process."""
    out = {"rss_mb": {"start": _rss_mb()}}
    t = time.perf_counter()
    from pdrkit.io import read
    from pdrkit.outputs import write_outputs
    from pdrkit.pipeline import run

    out["import_s"] = time.perf_counter() - t
    t = time.perf_counter()
    rec = read(csv)
    out["read_s"] = time.perf_counter() - t
    out["rss_mb"]["after read"] = _rss_mb()
    t = time.perf_counter()
    res = run(rec)
    out["run_s"] = time.perf_counter() - t
    out["timings_s"] = dict(res.timings_s)
    out["rss_mb"]["after run"] = _rss_mb()
    with tempfile.TemporaryDirectory(prefix="pdrkit-bench-") as tmp:
        t = time.perf_counter()
        write_outputs(res, tmp, figures=False)
        out["write_s"] = time.perf_counter() - t
    out["rss_mb"]["after write"] = _rss_mb()
    out["samples"] = len(rec.accelerometer) if rec.accelerometer is not None else 0
    out["steps"] = res.step_count
    out["skipped"] = list(res.skipped)
    return out


def _fusion_inputs(rec):
    """The arguments the pipeline passes to ``fuse_heading`` (captured from ``estimate_heading``), and
    the raw gyroscope, accelerometer and magnetometer samples on the gyroscope's times for the peers."""
    import numpy as np

    import pdrkit.heading as heading
    import pdrkit.heading.estimate as estimate

    captured = {}
    fuse = estimate.fuse_heading

    def spy(*args, **kwargs):
        captured["args"], captured["kwargs"] = args, kwargs
        return fuse(*args, **kwargs)

    estimate.fuse_heading = spy
    try:
        # The causal filter (pdrkit run --causal, and what pdrkit live streams): the default RTS
        # smoother does not run fuse_heading.
        heading.estimate_heading(rec, settings=replace(heading.HeadingSettings(), smoother=None))
    finally:
        estimate.fuse_heading = fuse
    g, a, m = rec.gyroscope, rec.accelerometer, rec.magnetometer
    t = g.t_s
    acc = np.column_stack([np.interp(t, a.t_s, a.values[:, i]) for i in range(3)])
    mag = np.column_stack([np.interp(t, m.t_s, m.values[:, i]) for i in range(3)])
    return captured, t, g.values, acc, mag


def _timeit(f, repeat):
    times, res = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        res = f()
        times.append(time.perf_counter() - t)
    return times, res


def worker_fusion(csv: str, repeat: str, ahrs_max_samples: str, loop_max_samples: str) -> dict:
    """Heading fusion alone (on the pipeline's own inputs) and the peers on the same samples."""
    import numpy as np

    from pdrkit.io import read

    repeat, ahrs_max, loop_max = max(int(repeat), 5), int(ahrs_max_samples), int(loop_max_samples)
    rec = read(csv)
    captured, t, gyr, acc, mag = _fusion_inputs(rec)
    n = t.size
    out = {"samples": n}
    from pdrkit.heading import HeadingKalman, fuse_heading

    if "args" not in captured:
        out["fusion"] = {"error": "the pipeline did not call fuse_heading on this recording"}
    else:
        ft, fu, fy = captured["args"][:3]
        kw = captured["kwargs"]
        first, theta = _timeit(lambda: fuse_heading(ft, fu, fy, **kw), 1)
        times, _ = _timeit(lambda: fuse_heading(ft, fu, fy, **kw), repeat)
        all_valid = {k: v for k, v in kw.items() if k != "valid"}
        times_all, _ = _timeit(lambda: fuse_heading(ft, fu, fy, **all_valid), repeat)
        valid = kw.get("valid")
        out["fusion"] = {"first_s": first[0], "median_s": statistics.median(times), "times_s": times,
                         "msamples_per_s": ft.size / statistics.median(times) / 1e6,
                         "accepted_fraction": None if valid is None else float(np.mean(valid)),
                         "all_accepted_median_s": statistics.median(times_all),
                         "all_accepted_msamples_per_s": ft.size / statistics.median(times_all) / 1e6}
        if ft.size <= loop_max:
            w = np.ones(ft.size) if valid is None else np.asarray(valid, dtype=float)

            def loop():
                kf = HeadingKalman(kw.get("settings"), initial_heading_rad=kw.get("initial_heading_rad", 0.0))
                tl, ul, yl, wl = ft.tolist(), fu.tolist(), fy.tolist(), w.tolist()
                res = np.empty(len(tl))
                for i in range(len(tl)):
                    res[i] = kf.update(ul[i], tl[i] - tl[i - 1] if i else 0.0, yl[i], wl[i])
                return res

            lt, ref = _timeit(loop, 1)
            out["fusion"]["streaming_loop_s"] = lt[0]
            out["fusion"]["max_abs_diff_rad"] = float(np.max(np.abs(ref - theta)))
    try:
        import imufusion
    except ImportError as e:
        out["imufusion"] = {"error": f"not installed ({e})"}
    else:
        gyr_dps = np.ascontiguousarray(np.rad2deg(gyr))
        acc_g = np.ascontiguousarray(acc / 9.80665)
        mag_c = np.ascontiguousarray(mag)
        dt_s = float(np.median(np.diff(t)))

        def imu_loop():
            ahrs = imufusion.Ahrs()
            q = np.empty((n, 4))
            if hasattr(ahrs, "set_sample_period"):  # imufusion >= 1.3: period set once
                ahrs.set_sample_period(dt_s)
                for i in range(n):
                    ahrs.update(gyr_dps[i], acc_g[i], mag_c[i])
                    q[i] = ahrs.get_quaternion()
            else:  # imufusion < 1.3: update(gyr, acc, mag, dt)
                for i in range(n):
                    ahrs.update(gyr_dps[i], acc_g[i], mag_c[i], dt_s)
                    q[i] = ahrs.quaternion.wxyz
            return q

        times, _ = _timeit(imu_loop, 1 if n > 1_000_000 else 3)
        out["imufusion"] = {"version": getattr(imufusion, "__version__", None), "median_s": statistics.median(times),
                            "times_s": times, "msamples_per_s": n / statistics.median(times) / 1e6}
    try:
        from ahrs.filters import Madgwick
    except ImportError as e:
        out["ahrs"] = {"error": f"not installed ({e})"}
    else:
        k = min(n, ahrs_max)
        ts, _ = _timeit(lambda: Madgwick(gyr=gyr[:k], acc=acc[:k], mag=mag[:k] * 1e-3, frequency=1.0 / float(np.median(np.diff(t)))), 1)
        out["ahrs"] = {"samples_timed": k, "seconds_timed": ts[0], "msamples_per_s": k / ts[0] / 1e6,
                       "estimated_s": ts[0] * n / k, "extrapolated": k < n}
    return out


# ----------------------------------------------------------------------------------------- report
def _f(x, nd=2, unit=""):
    if x is None:
        return "-"
    return f"{x:.{nd}f}{unit}"


def report(res: dict) -> str:
    m = res["machine"]
    v = m.get("versions", {})
    lines = []
    lines.append(f"Measured {res['date']} on commit `{m.get('commit')}` with `{res['command']}`.")
    lines.append("")
    lines.append(f"Machine: {m.get('Model name', '?')}, {m.get('cpus')} cores ({m.get('CPU(s)', '?')} CPUs, "
                 f"{m.get('Thread(s) per core', '?')} thread per core), {m.get('memory', '?')} RAM; "
                 f"{m.get('platform')}; Python {m.get('python')}, numpy {v.get('numpy')}, scipy {v.get('scipy')}, "
                 f"pandas {v.get('pandas')}, imufusion {v.get('imufusion')}, ahrs {v.get('ahrs')}. Load average "
                 f"(1 min) {res['loadavg_start'][0]:.2f} at the start, {res['loadavg_end'][0]:.2f} at the end (the machine "
                 "is shared: other work inflates the times).")
    lines.append("")
    lines.append("### `pdrkit run REC --out DIR --no-figures` (subprocess, whole command)")
    lines.append("")
    lines.append(f"Wall time: median and fastest of {res['repeat']} runs (10 h: {res['repeat_long']}; the fastest is the "
                 "least disturbed by other work on the machine); peak memory is the process's maximum resident set "
                 "(`ru_maxrss`). Targets for 1 h: <= 3 s and <= 600 MB (aim 1 s, 300 MB); 10 h about ten times that.")
    lines.append("")
    lines.append("| recording | samples/sensor | CSV | simulate (s) | run wall, median (s) | fastest (s) | peak RSS (MB) | steps |")
    lines.append("|---|---:|---:|---:|---:|---:|---:|---:|")
    for s in res["sizes"]:
        c = s["cli"]
        gen = s["recording"].get("generated")
        lines.append(f"| {s['label']} | {int(s['duration_s'] * RATE_HZ):,} | {s['recording']['bytes'] / 1e6:.1f} MB | "
                     f"{_f(gen['wall_s']) if gen else 'cached'} | "
                     f"{_f(c.get('wall_s')) if 'error' not in c else 'error: ' + c['error']} | "
                     f"{_f(min(c['walls_s'])) if 'walls_s' in c else '-'} | {_f(c.get('rss_mb'), 0)} | "
                     f"{c.get('steps', '-')} |")
    lines.append("")
    lines.append("### Stages (fresh worker process, in-process timers)")
    lines.append("")
    stage_keys = []
    for s in res["sizes"]:
        for k in (s["stages"].get("timings_s") or {}):
            if k not in stage_keys:
                stage_keys.append(k)
    head = ["recording", "imports", "read"] + stage_keys + ["write outputs", "sum", "RSS after read", "RSS after run", "RSS peak"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for s in res["sizes"]:
        st = s["stages"]
        if "error" in st:
            lines.append(f"| {s['label']} | error: {st['error']} |")
            continue
        tim = st.get("timings_s") or {}
        total = st["import_s"] + st["read_s"] + sum(tim.values()) + st["write_s"]
        row = [s["label"], _f(st["import_s"]), _f(st["read_s"])] + [_f(tim.get(k)) for k in stage_keys]
        row += [_f(st["write_s"]), _f(total), _f(st["rss_mb"]["after read"], 0), _f(st["rss_mb"]["after run"], 0),
                _f(st["process_rss_mb"], 0)]
        lines.append("| " + " | ".join(row) + " |")
    lines.append("")
    lines.append("Times in seconds, memory in MB. `imports` is `pdrkit.io` + `pdrkit.pipeline` (numpy included); "
                 "stage names are the pipeline's `timings_s` keys; scipy/pandas are imported inside the stage "
                 "that first needs them, so their import time lands there.")
    lines.append("")
    lines.append("### Heading fusion alone, and the peers on the same samples")
    lines.append("")
    lines.append("| recording | samples | `fuse_heading` (s) | M samples/s | all compass accepted: M samples/s | "
                 "`HeadingKalman.update` loop (s) | imufusion loop (s) | imufusion M samples/s | ahrs Madgwick (s) | "
                 "`fuse_heading` / imufusion |")
    lines.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for s in res["sizes"]:
        fu = s["fusion"]
        if "error" in fu:
            lines.append(f"| {s['label']} | error: {fu['error']} |")
            continue
        f, im, ah = fu.get("fusion", {}), fu.get("imufusion", {}), fu.get("ahrs", {})
        if "error" in f:
            lines.append(f"| {s['label']} | {fu['samples']:,} | {f['error']} |")
            continue
        ratio = (im["median_s"] / f["median_s"]) if "median_s" in im else None
        if "error" in ah:
            acell = ah["error"]
        elif ah.get("extrapolated"):
            acell = f"~{ah['estimated_s']:.0f} (extrapolated from {ah['samples_timed']:,} samples: {ah['seconds_timed']:.1f} s)"
        else:
            acell = _f(ah.get("seconds_timed"), 1)
        lines.append(f"| {s['label']} | {fu['samples']:,} | {_f(f.get('median_s'), 4)} | {_f(f.get('msamples_per_s'), 1)} | "
                     f"{_f(f.get('all_accepted_msamples_per_s'), 1)} | {_f(f.get('streaming_loop_s'), 2)} | "
                     f"{_f(im.get('median_s'), 2)} | {_f(im.get('msamples_per_s'), 2)} | {acell} | "
                     f"{('%.0fx' % ratio) if ratio else '-'} |")
    lines.append("")
    fus = [s["fusion"].get("fusion", {}) for s in res["sizes"] if "fusion" in s["fusion"]]
    diffs = [f.get("max_abs_diff_rad") for f in fus if f.get("max_abs_diff_rad") is not None]
    acc = [f.get("accepted_fraction") for f in fus if f.get("accepted_fraction") is not None]
    if diffs:
        lines.append(f"Batch `fuse_heading` vs the streaming `HeadingKalman.update` loop on the same inputs: max |difference| "
                     f"{max(diffs):.1e} rad.")
    lines.append("`fuse_heading` runs on the exact arguments the pipeline passes it (captured from `estimate_heading` "
                 "with the causal filter, `pdrkit run --causal` and what `pdrkit live` streams; the default RTS smoother "
                 "does not call it: yaw rate, compass heading, compass weights"
                 + (f", {100 * min(acc):.0f}-{100 * max(acc):.0f} % of compass samples accepted" if acc else "")
                 + "); time = median of warm calls (the first call is in the JSON); \"all compass accepted\" drops "
                 "the weights. imufusion: `Ahrs.update(gyr_dps, acc_g, mag)` + `get_quaternion()` per sample in a "
                 "Python loop (median of 3; 1 run on 10 h). ahrs: `Madgwick(gyr=, acc=, mag=, frequency=)`, whose "
                 "constructor loops over the samples in Python; timed once.")
    lines.append("")
    lines.append("### Start-up")
    lines.append("")
    lines.append("| command | wall (s, median of 5) | modules imported | scipy / pandas / matplotlib imported |")
    lines.append("|---|---:|---:|---|")
    for k, v in res["startup"].items():
        heavy = v.get("heavy_imports")
        lines.append(f"| `{k if k.startswith('python') else 'pdrkit ' + k}` | {_f(v['wall_s'], 3)} | {v.get('modules', '-')} | "
                     f"{'-' if heavy is None else (', '.join(heavy) if heavy else 'none')} |")
    return "\n".join(lines) + "\n"


def update_doc(path: Path, text: str) -> None:
    doc = path.read_text() if path.exists() else f"# Performance\n\n{BEGIN}\n{END}\n"
    if BEGIN not in doc or END not in doc:
        doc = doc.rstrip() + f"\n\n{BEGIN}\n{END}\n"
    a, b = doc.index(BEGIN) + len(BEGIN), doc.index(END)
    path.write_text(doc[:a] + "\n" + text + doc[b:])


# ------------------------------------------------------------------------------------------- main
def _duration(label: str) -> float:
    if label in SIZES:
        return SIZES[label]
    unit = {"s": 1, "m": 60, "h": 3600}[label[-1]]
    return float(label[:-1]) * unit


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sizes", default="1m,10m,1h,10h", help="comma-separated durations: 1m,10m,1h,10h (or Ns/Nm/Nh)")
    p.add_argument("--repeat", type=int, default=3, help="runs per measurement (median), default 3")
    p.add_argument("--repeat-long", type=int, default=1, help="runs for recordings of 10 h and more, default 1")
    p.add_argument("--ahrs-max", default="1h", help="longest recording ahrs is timed on; longer ones extrapolated")
    p.add_argument("--loop-max", default="1h", help="longest recording the streaming Kalman loop is timed on")
    p.add_argument("--cache", type=Path, default=CACHE, help="where simulated recordings are kept")
    p.add_argument("--json", type=Path, help="write the results here (default: CACHE/results.json)")
    p.add_argument("--update-doc", type=Path, help="replace the results block of this Markdown file")
    p.add_argument("--_stages", help=argparse.SUPPRESS)
    p.add_argument("--_fusion", nargs=4, help=argparse.SUPPRESS)
    args, rest = p.parse_known_args(argv)
    if args._stages:
        print(json.dumps(worker_stages(args._stages)))
        return 0
    if args._fusion:
        print(json.dumps(worker_fusion(*args._fusion)))
        return 0
    if rest:
        p.error(f"unrecognised arguments: {' '.join(rest)}")

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    args.cache.mkdir(parents=True, exist_ok=True)
    gi = args.cache / ".gitignore"
    if not gi.exists():
        gi.write_text("*\n")
    labels = [s.strip() for s in args.sizes.split(",") if s.strip()]
    cmd = "python benchmarks/run.py " + " ".join(argv if argv is not None else sys.argv[1:])
    res = {"date": dt.datetime.now().astimezone().isoformat(timespec="seconds"), "command": cmd.strip(),
           "repeat": args.repeat, "repeat_long": args.repeat_long, "machine": machine(), "sizes": []}
    res["loadavg_start"] = os.getloadavg()
    log("start-up ...")
    res["startup"] = bench_startup()
    ahrs_max = int(_duration(args.ahrs_max) * RATE_HZ)
    loop_max = int(_duration(args.loop_max) * RATE_HZ)
    for label in labels:
        dur = _duration(label)
        rep = args.repeat_long if dur >= 36000 else args.repeat
        log(f"{label}:")
        entry = {"label": label, "duration_s": dur}
        entry["recording"] = ensure_recording(label, dur, args.cache, log)
        csv = entry["recording"]["path"]
        log("  pdrkit run ...")
        entry["cli"] = bench_cli(csv, rep)
        log("  stages ...")
        entry["stages"] = bench_worker("stages", csv, [])
        log("  fusion and peers ...")
        entry["fusion"] = bench_worker("fusion", csv, [rep, ahrs_max, loop_max])
        entry["recording"]["path"] = str(csv)
        res["sizes"].append(entry)
    res["loadavg_end"] = os.getloadavg()
    out = args.json or (args.cache / "results.json")
    out.write_text(json.dumps(res, indent=1, default=str))
    text = report(res)
    print(text)
    if args.update_doc:
        update_doc(args.update_doc, text)
        log(f"updated {args.update_doc}")
    log(f"results: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
