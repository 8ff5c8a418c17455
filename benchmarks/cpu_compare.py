"""CPU time and peak memory of ``pdrkit run REC --out DIR --no-figures`` for several source trees.

Usage, from the repository root::

    python benchmarks/cpu_compare.py REC --tree base=/tmp/base/src --tree head=src --repeat 5

On a shared machine wall times say more about the neighbours than about the code: this measures
the child process's own CPU time (user + system, from ``os.wait4``) and its peak resident memory
(``ru_maxrss``), running the trees in turn (base, head, base, head, ...) so that a change in the
machine's load falls on all of them alike.  Each tree is a ``src`` folder put first on
``PYTHONPATH``.  ``--pyc`` lets Python cache bytecode (in a folder per tree under the system's
temporary folder, as an installed package has it); without it the environment decides (this
project's dev machine sets ``PYTHONDONTWRITEBYTECODE=1``: every module is compiled on every run).
Prints, per tree, the median and range of CPU and wall seconds and the largest peak memory, and
says which trees wrote the same bytes as ``--reference`` (``summary.json`` without ``timings_s``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

from run import run_measured  # benchmarks/run.py: the child's CPU, memory and output, from os.wait4


def _run(src: Path, rec: Path, out: Path, pyc: Path | None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src))
    env.pop("PDRKIT_DEBUG", None)
    if pyc is not None:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(pyc)
    r = run_measured([sys.executable, "-m", "pdrkit", "run", str(rec), "--out", str(out), "--no-figures"], env=env)
    if r["rc"] != 0:
        raise SystemExit(f"{src}: pdrkit run failed: {r['stderr'].strip().splitlines()[-1:] or r['rc']}")
    return {"cpu_s": r["cpu_s"], "wall_s": r["wall_s"], "rss_mb": r["rss_mb"]}


def _outputs(out: Path) -> dict:
    files = {}
    for p in sorted(out.iterdir()):
        if p.name == "summary.json":
            d = json.loads(p.read_text())
            d.pop("timings_s", None)
            files[p.name] = json.dumps(d, sort_keys=True).encode()
        else:
            files[p.name] = p.read_bytes()
    return files


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("recording", type=Path)
    ap.add_argument("--tree", action="append", required=True, metavar="NAME=SRC",
                    help="a name and a src folder (repeat for each tree)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--pyc", action="store_true", help="cache bytecode (as an installed package does)")
    ap.add_argument("--reference", help="the tree whose outputs the others must equal (default: the first)")
    args = ap.parse_args(argv)
    trees = [(name, Path(src).resolve()) for name, _, src in (t.partition("=") for t in args.tree)]
    res = {name: [] for name, _ in trees}
    with tempfile.TemporaryDirectory(prefix="pdrkit-cpu-") as tmp:
        outs = {}
        for i in range(args.repeat + (1 if args.pyc else 0)):  # with --pyc a first run fills the cache
            for name, src in trees:
                out = Path(tmp) / f"{name}-{i}"
                r = _run(src, args.recording, out, Path(tmp) / f"pyc-{name}" if args.pyc else None)
                if args.pyc and i == 0:
                    continue
                res[name].append(r)
                outs.setdefault(name, _outputs(out))
        first = outs[args.reference or trees[0][0]]
        same = {name: o == first for name, o in outs.items()}
    load = os.getloadavg()
    print(f"{args.recording}: {args.repeat} runs per tree, interleaved; bytecode "
          f"{'cached' if args.pyc else 'as the environment has it'}; load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(f"| tree | CPU median (s) | CPU range (s) | wall median (s) | peak RSS (MB) | outputs as {args.reference or trees[0][0]}'s |")
    print("|---|---:|---:|---:|---:|---|")
    for name, _ in trees:
        cpu = [r["cpu_s"] for r in res[name]]
        wall = [r["wall_s"] for r in res[name]]
        print(f"| {name} | {statistics.median(cpu):.2f} | {min(cpu):.2f}-{max(cpu):.2f} | "
              f"{statistics.median(wall):.2f} | {max(r['rss_mb'] for r in res[name]):.0f} | {'yes' if same[name] else 'NO'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
