"""``pdrkit calibrate RECORDING... --out PROFILE.json [--distance M] [--steps N]`` and
``pdrkit calibrate --gps RECORDING... --out PROFILE.json`` (distances from each walk's own GPS)."""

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
    p.add_argument("--gps", action="store_true",
                   help="take each walk's distance from its own GPS (pdrkit.gps_calibration: walking stretches, "
                        "screened fixes); a walk whose GPS fit is not trustworthy is an error")
    p.set_defaults(func=main)


def gps_walk(path, rec):
    """(steps, distance_m, message) of a walk whose distance comes from its own GPS: the gain
    ``pdrkit run`` fits on it (displacements along the fused heading, else path lengths) times the
    default model's distance, so the profile gives the walk the distance ``pdrkit run`` gives it."""
    import numpy as np

    from ..errors import PdrkitError
    from ..pipeline import run

    res = run(rec)  # the step signals kept: fit_profile computes every model's features from them
    st, cal = res.steps, res.gps_calibration
    if st is None or not st.count:
        raise PdrkitError(f"{path}: no steps found, cannot calibrate on this walk")
    if cal is None:
        raise PdrkitError(f"{path}: GPS cannot calibrate this walk: the recording has no GPS fixes")
    if not cal.trusted:
        raise PdrkitError(f"{path}: GPS cannot calibrate this walk: {cal.reason}")
    dist = cal.gain * float(np.sum(res.lengths_m[res.profile.default_method]))
    msg = (f"{path}: {st.count} steps, {dist:.2f} m from GPS (gain {cal.gain:.3f} +- {cal.gain_sd:.3f} on the "
           f"default model, {cal.n_stretches} stretches, {cal.gps_distance_m:.0f} m of GPS path)")
    return st, dist, msg


def _detect(path, rec):
    from ..errors import PdrkitError
    from ..steps import detect_steps, detect_steps_linear

    if rec.accelerometer is not None:
        return detect_steps(rec.accelerometer.t_s, rec.accelerometer.values)
    lin = rec.get("linear_acceleration")
    if lin is None:
        raise PdrkitError(f"{path}: no accelerometer stream, cannot count steps")
    return detect_steps_linear(lin.t_s, lin.values)


def main(args) -> int:
    import math
    from pathlib import Path

    from ..errors import PdrkitError, read_json
    from ..io import read
    from ..step_length import METHODS, fit_profile, step_lengths

    n = len(args.recordings)
    for flag, vals in (("--distance", args.distance), ("--steps", args.steps)):
        if vals is not None and len(vals) != n:
            raise PdrkitError(f"{flag} needs one value per recording ({n}); got {len(vals)}")
    if args.distance is not None and not all(math.isfinite(d) and d > 0 for d in args.distance):
        raise PdrkitError(f"--distance must be positive numbers of metres; got {' '.join(map(str, args.distance))}")
    if args.steps is not None and not all(k > 0 for k in args.steps):
        raise PdrkitError(f"--steps must be positive step counts; got {' '.join(map(str, args.steps))}")
    if args.gps and args.distance is not None:
        raise PdrkitError("--gps takes each walk's distance from its GPS; do not also give --distance")
    if args.method and args.method not in METHODS:
        raise PdrkitError(f"--method must be one of {', '.join(METHODS)}; got {args.method!r}")
    walks, names = [], []
    for i, path in enumerate(args.recordings):
        if args.gps:
            st, dist, msg = gps_walk(path, read(path))
            walks.append((st, dist))
            names.append(Path(path).name)
            print(msg + (f" (true {args.steps[i]} steps)" if args.steps is not None else ""))
            continue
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
        st = _detect(path, read(path))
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
