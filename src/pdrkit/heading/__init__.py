"""Heading of the phone: tilt-compensated compass, gyroscope integration and their fusion (an RTS
smoother by default, the causal Kalman filter on request).

Heading is the direction of the device's y axis (up the screen) projected on the horizontal plane, in
radians clockwise from north (Android's azimuth convention).  One module per job:

* :mod:`~pdrkit.heading.compass`: tilt-compensated compass heading, gravity direction, the
  magnetometer's calibration for it, the field-magnitude/dip and upright checks;
* :mod:`~pdrkit.heading.gyro`: gyroscope bias while still, yaw rate about the vertical, integration
  (and the swing axis' azimuth while the phone is upright),
  turning and steady periods;
* :mod:`~pdrkit.heading.kalman`: the Kalman filter alone (streaming and batch);
* :mod:`~pdrkit.heading.noise`: the filter's q and R from a still recording (the one place that
  reads a recording);
* :mod:`~pdrkit.heading.offset`: the robust compass-gyroscope offset fit;
* :mod:`~pdrkit.heading.north`: declination and the phone's orientation azimuth;
* :mod:`~pdrkit.heading.diagnostics`: the typed log of what an estimate did;
* :mod:`~pdrkit.heading.smoother`, :mod:`~pdrkit.heading.rts`: the [heading, yaw bias] RTS smoother
  and its glue (quasi-static field test :mod:`~pdrkit.heading.field_consistency`, building directions
  :mod:`~pdrkit.heading.building_directions`), the default (``HeadingSettings.smoother``; None: the causal filter);
* :mod:`~pdrkit.heading.estimate`: :func:`estimate_heading`, the named steps in order.
"""

from __future__ import annotations

from ..angles import circular_mean
from .compass import compass_heading, gravity_direction, gravity_directions
from .estimate import HEADING_SOURCES, REFERENCES, HeadingEstimate, HeadingSettings, estimate_heading, heading_streams
from .gyro import steady_segments
from .kalman import (
    DEFAULT_COMPASS_VARIANCE_RAD2,
    DEFAULT_PROCESS_NOISE_RAD2PS,
    HeadingKalman,
    HeadingKalmanSettings,
    fuse_heading,
)
from .noise import HeadingNoise, estimate_noise, load_noise
from .offset import CompassGyroOffset, compass_gyro_offset
from .rts import HeadingSmootherSettings, smoothed_heading

__all__ = [
    "HeadingSettings",
    "HeadingEstimate",
    "estimate_heading",
    "heading_streams",
    "compass_heading",
    "gravity_direction",
    "gravity_directions",
    "steady_segments",
    "circular_mean",
    "compass_gyro_offset",
    "CompassGyroOffset",
    "HeadingKalmanSettings",
    "HeadingKalman",
    "fuse_heading",
    "HeadingNoise",
    "estimate_noise",
    "load_noise",
    "DEFAULT_PROCESS_NOISE_RAD2PS",
    "DEFAULT_COMPASS_VARIANCE_RAD2",
    "HEADING_SOURCES",
    "REFERENCES",
    "HeadingSmootherSettings",
    "smoothed_heading",
]
