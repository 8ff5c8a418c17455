"""``pdrkit simulate --duration S --rate HZ --out DIR [--seed N]``."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("simulate", help="write a simulated walking recording with exact truth")
    p.add_argument("--duration", type=float, default=60.0, help="seconds (default 60)")
    p.add_argument("--rate", type=float, default=100.0, help="sensor rate, Hz (default 100)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.set_defaults(func=main)


def main(args) -> int:
    import math

    from ..errors import PdrkitError
    from ..simulate import simulate_walk, write_simulation

    for flag, v in (("--duration", args.duration), ("--rate", args.rate)):
        if not (math.isfinite(v) and v > 0):
            raise PdrkitError(f"{flag} must be a positive number; got {v!r}")
    if args.duration * args.rate > 4e7:
        raise PdrkitError(f"--duration {args.duration:g} s at --rate {args.rate:g} Hz is over 40 million samples per "
                          "sensor (about 110 h at 100 Hz): simulate shorter pieces")
    if args.seed < 0:
        raise PdrkitError(f"--seed must be a non-negative integer; got {args.seed}")

    walk = simulate_walk(duration_s=args.duration, rate_hz=args.rate, seed=args.seed)
    path = write_simulation(walk, args.out)
    print(f"wrote {path} ({walk.t_s.size} samples at {args.rate:g} Hz, {walk.step_t_s.size} steps, "
          f"{walk.distance_m:.1f} m) and {path.name}.truth.json")
    return 0
