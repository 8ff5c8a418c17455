"""Load test of `pdrkit live` on loopback: N phones pushing 1 s batches of accelerometer
(totalacceleration), gyroscope, magnetometer and orientation at RATE Hz.

    python benchmarks/live_load.py [--phones 20] [--rate 100] [--duration-s 600] [--out DIR]

Starts `pdrkit live` in a subprocess (--no-figures, its sessions in a temporary folder unless
--out), one thread per phone posting its batch once a second of wall time (phone i at i/N s past the
second) (the signals are a
simulated walk, so the streaming pipeline does its real work), then ends every session and waits
for the offline runs.  Prints: messages and samples sent, samples stored (from GET /status and
counted in the stored files), lost samples, push latency (median, p99, max), the server's peak
resident memory (VmHWM from /proc, the server process plus its stream worker process) and their
resident memory at the end, the CPU time of the server and its worker while the phones pushed, and
the machine's load average during the run (sampled each second).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

from pdrkit.live.replay import post
from pdrkit.simulate import simulate_walk


def _batches(phone: int, rate: float, duration_s: float, t0_ns: int):
    walk = simulate_walk(duration_s=min(max(duration_s, 20.0), 120.0) + 1, rate_hz=rate, seed=phone)
    n = len(walk.t_s)
    per = int(round(rate))
    for k in range(int(duration_s)):
        idx = (np.arange(per) + k * per) % n
        times = t0_ns + ((k * per + np.arange(per)) * (1e9 / rate)).astype(np.int64)
        payload = []
        for j, t in zip(idx.tolist(), times.tolist()):
            a, g, m, o = walk.acc_mps2[j], walk.gyro_radps[j], walk.mag_uT[j], walk.orientation_rad[j]
            payload.append({"name": "totalacceleration", "time": t, "values": dict(zip("xyz", a.tolist()))})
            payload.append({"name": "gyroscope", "time": t, "values": dict(zip("xyz", g.tolist()))})
            payload.append({"name": "magnetometer", "time": t, "values": dict(zip("xyz", m.tolist()))})
            payload.append({"name": "orientation", "time": t, "values": {
                "qw": 1.0, "qx": 0.0, "qy": 0.0, "qz": 0.0, "yaw": o[0], "pitch": o[1], "roll": o[2]}})
        yield k, payload


def _phone(url, phone, args, t_start, results):
    lat, sent = [], 0
    # The phone's clock is the server's: its samples are stamped with the wall time they are taken
    # at, so the server's wall latency (its clock when it counts a step minus the step's stamp) is
    # the real one.
    t0_ns = int((t_start + phone / args.phones + time.time() - time.monotonic()) * 1e9)
    for k, payload in _batches(phone, args.rate, args.duration_s, t0_ns):
        body = json.dumps({"messageId": k, "sessionId": f"load-{phone}", "deviceId": f"phone{phone:02d}",
                           "payload": payload}).encode()
        wait = t_start + k + 1 + phone / args.phones - time.monotonic()  # phones are not in step
        if wait > 0:
            time.sleep(wait)
        tick = time.monotonic()
        status, _ = post(url, body)
        lat.append(time.monotonic() - tick)
        if status == 200:
            sent += len(payload)
    status, _ = post(url, json.dumps({"messageId": 10**9, "sessionId": f"load-{phone}", "deviceId": f"phone{phone:02d}",
                                      "payload": [], "end": True}).encode())
    results[phone] = (lat, sent)


def _mem_kb(pid: int) -> dict:
    """VmHWM and VmRSS of the server and its child processes (the stream worker), summed, kB."""
    pids = [pid] + [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    total = {"VmHWM": 0, "VmRSS": 0}
    for p in pids:
        try:
            text = Path(f"/proc/{p}/status").read_text()
        except OSError:
            continue
        for k, v in re.findall(r"^(VmHWM|VmRSS):\s+(\d+) kB", text, re.M):
            total[k] += int(v)
    return total


def _cpu_s(pid: int) -> float:
    """User + system CPU time of the server and its child processes (the stream worker), s."""
    pids = [pid] + [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    total = 0.0
    for p in pids:
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def _status(base):
    with urllib.request.urlopen(base + "/status", timeout=30) as r:
        return json.loads(r.read())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--phones", type=int, default=20)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--stream-workers", type=int, help="passed to pdrkit live (default: its own)")
    ap.add_argument("--latencies", type=Path, help="write every push latency (phone, message, s) to this CSV")
    args = ap.parse_args(argv)
    # Twenty phones are twenty devices: this one process's collector pausing all their threads at
    # once would be counted as the server's latency.  Their payloads hold no reference cycles.
    gc.disable()
    out = args.out or Path(tempfile.mkdtemp(prefix="pdrkit-load-"))
    proc = subprocess.Popen([sys.executable, "-m", "pdrkit", "live", "--out", str(out), "--port", "0", "--no-figures",
                             "--idle-s", "600"] + ([] if args.stream_workers is None else ["--stream-workers", str(args.stream_workers)]),
                            stdout=subprocess.PIPE, text=True)
    try:
        base = re.search(r"(http://[^/]+)/push", proc.stdout.readline()).group(1)
        for _ in range(200):
            try:
                _status(base)
                break
            except OSError:
                time.sleep(0.05)
        results: dict = {}
        t_start = time.monotonic() + 1.0
        threads = [threading.Thread(target=_phone, args=(base + "/push", i, args, t_start, results)) for i in range(args.phones)]
        for th in threads:
            th.start()
        peak = 0
        loads, cpu = [os.getloadavg()[0]], 0.0
        while any(th.is_alive() for th in threads):
            peak = max(peak, _mem_kb(proc.pid).get("VmRSS", 0))
            cpu = _cpu_s(proc.pid)
            loads.append(os.getloadavg()[0])
            time.sleep(1.0)
        for th in threads:
            th.join()
        peak_live, t_end = peak, time.monotonic()
        while any(s["state"] in ("live", "finishing") for s in _status(base)["sessions"]):
            peak = max(peak, _mem_kb(proc.pid).get("VmRSS", 0))
            time.sleep(1.0)
        finish_s = time.monotonic() - t_end
        st = _status(base)
        mem = _mem_kb(proc.pid)
    finally:
        proc.terminate()
        proc.wait(60)
        proc.stdout.close()
    lat = np.sort(np.concatenate([np.array(v[0]) for v in results.values()]))
    sent = sum(v[1] for v in results.values())
    if args.latencies:
        with open(args.latencies, "w") as fh:
            fh.write("phone,message,latency_s\n")
            for ph, (ls, _) in sorted(results.items()):
                fh.writelines(f"{ph},{i},{x:.6f}\n" for i, x in enumerate(ls))
    on_disk = sum(max(sum(1 for _ in open(f)) - 1, 0) for f in out.glob("*/*/recording/*.csv"))
    states = sorted({s["state"] for s in st["sessions"]})
    print(f"phones {args.phones} x {args.rate:g} Hz x 4 sensors, 1 s batches, {args.duration_s:g} s")
    print(f"messages {len(lat)}, samples sent {sent}, stored (status) {st['samples_stored']}, stored (files) {on_disk}, "
          f"lost {sent - on_disk}")
    print(f"push latency median {1000 * np.median(lat):.1f} ms, p99 {1000 * lat[int(0.99 * (len(lat) - 1))]:.1f} ms, "
          f"max {1000 * lat[-1]:.1f} ms")
    h = st.get("push_handler_ms", {})
    print(f"push handler time in the server (GET /status): median {h.get('median')} ms, p99 {h.get('p99')} ms, "
          f"max {h.get('max')} ms over {h.get('n')} requests")
    print(f"server memory: peak RSS sampled {peak / 1024:.0f} MiB ({peak_live / 1024:.0f} MiB while the phones pushed), "
          f"VmHWM {mem.get('VmHWM', 0) / 1024:.0f} MiB, RSS at end {mem.get('VmRSS', 0) / 1024:.0f} MiB; "
          f"the sessions' offline runs took {finish_s:.0f} s after the last push")
    lat_s = [s["step_latency"] for s in st["sessions"] if s.get("step_latency") and s["step_latency"]["n"]]
    print(f"sessions {len(st['sessions'])}, states {states}, rejections {st['rejections']}")
    if lat_s:
        def worst(k):
            return max(x[k] for x in lat_s)

        def med(k):
            return float(np.median([x[k] for x in lat_s]))

        print(f"step latency over {sum(x['n'] for x in lat_s)} steps of {len(lat_s)} sessions: recording time "
              f"(newest sample of the batch that first counted a step minus the step's time) median of the "
              f"sessions' medians {med('median_s'):.2f} s, worst p95 {worst('p95_s'):.2f} s, worst max "
              f"{worst('max_s'):.2f} s, steps over {lat_s[0]['bound_s']:g} s {sum(x['over_bound'] for x in lat_s)}; "
              f"wall time (the stream worker's clock when it first counted a step minus the step's time stamp) "
              f"median of medians {med('wall_median_s'):.2f} s, worst p95 {worst('wall_p95_s'):.2f} s, "
              f"worst max {worst('wall_max_s'):.2f} s")
    print(f"server CPU (server + stream worker) while the phones pushed: {cpu:.0f} s; machine load average "
          f"(1 min) at start {loads[0]:.1f}, median {np.median(loads):.1f}, max {max(loads):.1f}, "
          f"at the end of the pushes {loads[-1]:.1f} ({os.cpu_count()} CPUs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
