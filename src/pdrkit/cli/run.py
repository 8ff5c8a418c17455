"""``pdrkit run RECORDING --out DIR [--profile PROFILE.json] [--no-figures] [heading options]``."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("run", help="steps, distance, heading and track of one recording, written to a folder")
    p.add_argument("recording", help="file, folder or zip (format detected)")
    p.add_argument("--out", required=True, help="output folder (created)")
    p.add_argument("--profile", help="step-length profile from 'pdrkit calibrate'")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures and the HTML report")
    p.add_argument("--no-report", action="store_true", help="skip report.html (and its report_data.json)")
    p.add_argument("--method", help="distance estimator reported as distance_m "
                   "(fixed, adaptive, weinberg, kim, cadence, pendulum); default: the profile's")
    p.add_argument("--height", type=float, metavar="M",
                   help="walker's stature, m: scales the default step lengths (a prior, used only when given "
                        "and without --profile)")
    from ._heading_args import add_heading_arguments

    add_heading_arguments(p)
    p.set_defaults(func=main)


def load_profile_arg(args):
    import dataclasses

    from ..step_length import METHODS, StepLengthProfile, height_prior, load_profile
    from ..errors import PdrkitError

    profile = load_profile(args.profile) if getattr(args, "profile", None) else StepLengthProfile()
    height = getattr(args, "height", None)
    if height is not None:
        if getattr(args, "profile", None):
            raise PdrkitError("--height is a prior for the default step lengths; the --profile already fits the walker")
        try:
            profile = height_prior(profile, height)
        except PdrkitError as e:
            raise PdrkitError(f"--height: {e}") from e
    method = getattr(args, "method", None)
    if method:
        if method not in METHODS:
            raise PdrkitError(f"--method must be one of {', '.join(METHODS)}; got {method!r}")
        profile = dataclasses.replace(profile, default_method=method)
    return profile


def main(args) -> int:
    from ..errors import PdrkitError
    from ..io import read
    from ..outputs import write_outputs
    from ..pipeline import run
    from . import release_freed_memory
    from ._heading_args import heading_options

    profile = load_profile_arg(args)
    options = heading_options(args)  # its files' errors name those files, not the recording
    rec = read(args.recording)
    try:
        res = run(rec, profile=profile, heading_options=options, keep_step_signals=not args.no_figures)
    except PdrkitError as e:  # a problem of this recording's data: name the file (issue 16)
        if str(rec.source) in str(e):
            raise
        raise PdrkitError(f"{rec.source}: {e}") from e
    release_freed_memory()
    written = write_outputs(res, args.out, figures=not args.no_figures, report=not args.no_report)
    s = res.summary()
    dist = s["distance_m"]
    line = f"{rec.source}: {s['steps']} steps"
    if dist is not None:
        line += f", {dist:.2f} m ({s['distance_method']}, {s['distance_source']})"
    if s["heading_reference"]:
        line += f", heading {s['heading_reference']}"
    print(line)
    for item in profile.notes:
        if item.startswith("height prior"):
            print(f"  distance: {item}")
    for item in s["notes"]:
        if item.startswith("distance:"):
            print(f"  {item}")
    for item in s["skipped"]:
        print(f"  skipped {item}")
    print(f"  wrote {len(written)} files to {args.out}")
    return 0
