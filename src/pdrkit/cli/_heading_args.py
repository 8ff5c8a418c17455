"""Heading options shared by subcommands (``pdrkit run``): magnetometer calibration, north, filter noise.

``add_heading_arguments(parser)`` adds ``--mag-calibration REC``, ``--declination DEG``,
``--location LAT,LON``, ``--noise REC`` and ``--smoother`` (the default) / ``--causal``; ``heading_options(args)`` turns them into keyword
arguments for :func:`pdrkit.heading.estimate_heading`.
"""

from __future__ import annotations

import argparse


def add_heading_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("heading")
    g.add_argument(
        "--mag-calibration",
        metavar="REC",
        help="recording of magnetometer calibration rotations (figure-8) to fit the hard/soft-iron "
        "correction on, or a JSON file of one (MagneticCalibration.to_dict); default: fit on the "
        "recording itself when its coverage allows",
    )
    g.add_argument(
        "--declination",
        metavar="DEG",
        type=_declination,
        help="magnetic declination, degrees east (true = magnetic + declination); default: World "
        "Magnetic Model at the recording's first GPS fix",
    )
    g.add_argument(
        "--location",
        metavar="LAT,LON",
        type=_location,
        help="where the recording was made (degrees), for the World Magnetic Model when it has no GPS; "
        "a negative latitude as --location -37.8,144.96 or --location=-37.8,144.96",
    )
    g.add_argument(
        "--noise",
        metavar="REC",
        help="recording of the phone lying still (or 'pdrkit noise --json' output) giving the "
        "heading filter's Q and R; default: documented defaults",
    )
    m = g.add_mutually_exclusive_group()
    m.add_argument(
        "--smoother",
        action="store_true",
        help="fuse the heading with the whole-recording RTS smoother over [heading, yaw bias] (the default)",
    )
    m.add_argument(
        "--causal",
        action="store_true",
        help="fuse the heading with the causal Kalman filter instead of the smoother (what 'pdrkit live' "
        "streams); summary.json says which under heading_method",
    )


def _declination(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected degrees, e.g. 11.5; got {text!r}") from None
    if not -180.0 <= v <= 180.0:
        raise argparse.ArgumentTypeError(f"declination must be in [-180, 180] degrees; got {v}")
    return v


def _location(text: str) -> tuple[float, float]:
    parts = text.replace(" ", "").split(",")
    try:
        lat, lon = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, e.g. -37.80,144.96; got {text!r}") from None
    if not -90.0 <= lat <= 90.0 or not -180.0 <= lon <= 360.0:
        raise argparse.ArgumentTypeError(f"latitude must be in [-90, 90] and longitude in [-180, 360]; got {text!r}")
    return lat, lon


def heading_options(args) -> dict:
    """Keyword arguments for :func:`pdrkit.heading.estimate_heading` from parsed ``args``.

    Reads and fits the calibration recording (``--mag-calibration``); raises PdrkitError (exit 2)
    when it cannot be read or has no magnetometer.
    """
    opts: dict = {}
    cal_path = getattr(args, "mag_calibration", None)
    if cal_path:
        opts["mag_calibration"] = load_mag_calibration(cal_path)
    if getattr(args, "declination", None) is not None:
        opts["declination_deg"] = args.declination
    if getattr(args, "location", None) is not None:
        opts["location"] = args.location
    if getattr(args, "noise", None):
        from ..heading import load_noise

        opts["noise"] = load_noise(args.noise)
    if getattr(args, "causal", False):
        from ..heading import HeadingSettings

        opts["settings"] = HeadingSettings(smoother=None)
    return opts


def load_mag_calibration(path):
    """A MagneticCalibration fitted on a calibration recording (or read from its JSON)."""
    from pathlib import Path

    from ..errors import PdrkitError, RecordingError, read_json
    from ..magnetometer import MagneticCalibration, calibrate_magnetometer

    p = Path(path)
    if p.suffix.lower() == ".json" and p.is_file():
        d = read_json(p, "magnetometer calibration JSON")
        try:
            return MagneticCalibration.from_dict(d.get("mag_calibration", d) if isinstance(d, dict) else d)
        except PdrkitError as e:
            raise PdrkitError(f"{p}: {e}") from e
    from ..heading import gravity_direction
    from ..io import read

    rec = read(p)
    mag = rec.magnetometer
    if mag is None:
        raise RecordingError(p, "no magnetometer samples: cannot fit a magnetometer calibration")
    up = None
    if rec.accelerometer is not None and len(rec.accelerometer) >= 2:
        up = gravity_direction(rec.accelerometer.t_s, rec.accelerometer.values, mag.t_s)
    try:
        cal = calibrate_magnetometer(mag.values, up=up)
    except RecordingError:
        raise
    except PdrkitError as e:  # validation of the samples: name the file
        raise RecordingError(p, str(e)) from e
    if cal.fit == "none":
        raise RecordingError(p, "not a usable calibration recording: " + "; ".join(cal.notes))
    return cal
