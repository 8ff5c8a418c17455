"""``pdrkit info RECORDING [--json]``: what is in a recording; ``pdrkit info --formats``: the formats read."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("info", help="list a recording's streams, sample counts, rates and span")
    p.add_argument("recording", nargs="?", help="file, folder or zip")
    p.add_argument("--formats", action="store_true", help="list the recording formats pdrkit reads and exit")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=main)


def main(args) -> int:
    import json

    from ..errors import PdrkitError
    from ..io import FORMATS, read

    if args.formats:
        for module, description in FORMATS.items():
            print(f"{module.replace('_', '-'):<15}{description}")
        return 0
    if not args.recording:
        raise PdrkitError("info: give a RECORDING (or --formats)")
    rec = read(args.recording)
    info = rec.summary()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"{info['source']}  ({info['format']}, {info['duration_s']:.1f} s)")
    if info["start_time"]:
        print(f"  starts {info['start_time']}")
    print(f"  {'stream':<22}{'samples':>9}{'rate Hz':>10}{'t0 s':>9}{'t1 s':>9}  unit")
    for s in info["streams"]:
        rate, t0, t1 = ("-" if s[k] is None else f"{s[k]:.2f}" for k in ("rate_hz", "t0_s", "t1_s"))
        print(f"  {s['name']:<22}{s['samples']:>9}{rate:>10}{t0:>9}{t1:>9}  {s['unit']}")
    if "gps" in info:
        g = info["gps"]
        acc = "" if g["median_accuracy_m"] is None else f", median accuracy {g['median_accuracy_m']} m"
        print(f"  gps: {g['fixes']} fixes{acc}")
    for k, v in info.get("reference", {}).items():
        print(f"  reference {k}: {v}")
    for note in info.get("notes", []):
        print(f"  note: {note}")
    return 0
