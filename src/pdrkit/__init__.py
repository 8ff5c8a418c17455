"""pdrkit: pedestrian dead reckoning from smartphone sensor recordings.

Units inside the package are SI and radians (m, s, m/s^2, rad/s, uT, rad); degrees appear only at the
edges (CLI, CSV and JSON outputs), always named ``*_deg``.  Time ``t_s`` is seconds since the
recording's first sample of any sensor.  Device axes are Android's (x right, y up the screen, z out of
the screen); the world frame is east/north/up; headings are clockwise from north.

Heavy modules are imported lazily so ``import pdrkit`` and ``pdrkit --version`` stay fast.
"""

from __future__ import annotations

import importlib

from ._version import __version__

_LAZY = {
    "Recording": "recording",
    "Stream": "recording",
    "GpsFixes": "recording",
    "build_recording": "recording",
    "PdrkitError": "errors",
    "RecordingError": "errors",
    "read": "io",
    "detect_steps": "steps",
    "StepSettings": "steps",
    "StepDetection": "steps",
    "detect_steps_linear": "steps",
    "step_lengths": "step_length",
    "StepLengthProfile": "step_length",
    "integrated_distance": "step_length",
    "fit_profile": "step_length",
    "calibrate_magnetometer": "magnetometer",
    "MagneticCalibration": "magnetometer",
    "estimate_heading": "heading",
    "HeadingSettings": "heading",
    "HeadingEstimate": "heading",
    "fuse_heading": "heading",
    "HeadingKalman": "heading",
    "HeadingKalmanSettings": "heading",
    "Track": "path",
    "dead_reckon": "path",
    "run": "pipeline",
    "write_outputs": "outputs",
    "simulate_walk": "simulate",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        mod = importlib.import_module(f".{_LAZY[name]}", __name__)
        return getattr(mod, name)
    if not name.startswith("_"):  # a module of the package (pdrkit.metrics.turn_errors after import pdrkit)
        try:
            return importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as e:
            if e.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module 'pdrkit' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
