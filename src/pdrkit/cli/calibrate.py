"""``pdrkit calibrate RECORDING... --out PROFILE.json [--distance M] [--steps N]``."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="fit a step-length profile from walks of known distance")
    p.add_argument("recordings", nargs="+", metavar="RECORDING")
    p.add_argument("--out", required=True, help="profile JSON to write")
    p.add_argument("--distance", type=float, nargs="+", metavar="M",
                   help="true distance of each walk, m (default: distance_m of each <recording>.truth.json)")
    p.add_argument("--steps", type=int, nargs="+", metavar="N",
                   help="true step count of each walk; reported next to the detected count")
    p.add_argument("--method", help="estimator the profile reports by default (default: weinberg)")
    p.set_defaults(func=main)


def main(args) -> int:
    import math
    from pathlib import Path

    from ..errors import PdrkitError, read_json
    from ..io import read
    from ..step_length import METHODS, fit_profile, step_lengths
    from ..steps import detect_steps

    n = len(args.recordings)
    for flag, vals in (("--distance", args.distance), ("--steps", args.steps)):
        if vals is not None and len(vals) != n:
            raise PdrkitError(f"{flag} needs one value per recording ({n}); got {len(vals)}")
    if args.distance is not None and not all(math.isfinite(d) and d > 0 for d in args.distance):
        raise PdrkitError(f"--distance must be positive numbers of metres; got {' '.join(map(str, args.distance))}")
    if args.steps is not None and not all(k > 0 for k in args.steps):
        raise PdrkitError(f"--steps must be positive step counts; got {' '.join(map(str, args.steps))}")
    if args.method and args.method not in METHODS:
        raise PdrkitError(f"--method must be one of {', '.join(METHODS)}; got {args.method!r}")
    walks, names = [], []
    for i, path in enumerate(args.recordings):
        if args.distance is not None:
            dist = args.distance[i]
        else:
            side = Path(path + ".truth.json") if not path.endswith("/") else Path(path.rstrip("/") + ".truth.json")
            if not side.exists():
                raise PdrkitError(f"{path}: no --distance given and no truth sidecar {side.name} with distance_m")
            sidecar = read_json(side, "truth sidecar")
            dist = sidecar.get("distance_m") if isinstance(sidecar, dict) else None
            if dist is None:
                raise PdrkitError(f"{side}: has no distance_m; pass --distance")
        rec = read(path)
        if rec.accelerometer is None:
            raise PdrkitError(f"{path}: no accelerometer stream, cannot count steps")
        st = detect_steps(rec.accelerometer.t_s, rec.accelerometer.values)
        walks.append((st, float(dist)))
        names.append(Path(path).name)
        msg = f"{path}: {st.count} steps"
        if args.steps is not None:
            msg += f" (true {args.steps[i]})"
        print(msg + f", {dist:.2f} m")
    profile = fit_profile(walks, names=tuple(names), default_method=args.method)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    profile.save(args.out)
    for (st, dist), name in zip(walks, names):
        est = {m: float(step_lengths(st, profile, method=m).sum()) for m in METHODS}
        parts = ", ".join(f"{m} {v:.2f} m ({100 * (v - dist) / dist:+.1f} %)" for m, v in est.items())
        print(f"  in-sample {name}: {parts}")
    print(f"wrote {args.out}")
    return 0
