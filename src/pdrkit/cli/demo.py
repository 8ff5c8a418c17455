"""``pdrkit demo [--out DIR]``: simulate a short walk, run it, say where the results are."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("demo", help="simulate a short walk, run the pipeline on it, write the report")
    p.add_argument("--out", default="pdrkit-demo", help="output folder (default ./pdrkit-demo)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=main)


def main(args) -> int:
    from pathlib import Path

    from ..errors import read_json
    from ..io import read
    from ..outputs import write_outputs
    from ..pipeline import run
    from ..simulate import simulate_walk, write_simulation

    out = Path(args.out)
    walk = simulate_walk(duration_s=90.0, rate_hz=100.0, seed=1)
    rec_path = write_simulation(walk, out / "recording")
    res = run(read(rec_path))
    written = write_outputs(res, out / "report", figures=not args.no_figures)
    s = res.summary()
    truth = read_json(str(rec_path) + ".truth.json", "truth sidecar")
    print(f"Simulated a {walk.t_s[-1]:.0f} s walk: {rec_path}")
    print(f"  steps     {s['steps']:>8d}   (true {truth['steps']})")
    if s["distance_m"] is not None:
        print(f"  distance  {s['distance_m']:>8.2f} m ({s['distance_method']}; true {truth['distance_m']:.2f} m)")
    if s.get("gps_comparison"):
        g = s["gps_comparison"]
        rmse = g.get("rmse_m") if isinstance(g, dict) else None
        if rmse is not None:
            print(f"  track vs GPS RMSE {rmse:.2f} m")
    for item in s["skipped"]:
        print(f"  skipped {item}")
    names = sorted({Path(w).name for w in written if Path(w).suffix != ".png"})
    figures = sum(Path(w).suffix == ".png" for w in written)
    print(f"Results ({len(written)} files) in {out / 'report'}: {', '.join(names)}"
          + (f" and {figures} figure(s)" if figures else ""))
    return 0
