"""Sensor noise of the heading filter, measured on a still recording: the filter's q and R.

The one place of the heading package allowed to read a recording from a path (``load_noise``), since
``pdrkit noise`` and ``estimate_heading(noise=...)`` take a still recording's file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..angles import circular_mean, wrap_pi
from ..errors import PdrkitError, RecordingError, read_json
from ..io import read
from ..recording import Recording
from .compass import compass_heading
from .kalman import HeadingKalmanSettings

__all__ = ["HeadingNoise", "estimate_noise", "load_noise", "STILL_GYRO_STD_RADPS", "STILL_COMPASS_STD_RAD"]

#: A recording is "still" if the gyroscope's standard deviation about its mean is below this (rad/s).
STILL_GYRO_STD_RADPS = 0.02
#: ... and the compass heading's standard deviation is below this (rad).
STILL_COMPASS_STD_RAD = math.radians(5.0)


@dataclass(frozen=True, eq=False)
class HeadingNoise:
    """Sensor noise measured on a still recording (what ``pdrkit noise`` prints).

    Attributes
    ----------
    gyro_bias_radps : ndarray (3,) or None
        Mean gyroscope reading, rad/s.
    gyro_variance_rad2ps2 : ndarray (3,) or None
        Per-axis variance of one gyroscope sample, (rad/s)^2.
    yaw_rate_variance_rad2ps2 : float
        Variance of one sample of the rate about the vertical, (rad/s)^2 (nan without gyroscope).
    gyro_rate_hz : float
    mag_variance_uT2 : ndarray (3,) or None
        Per-axis variance of one magnetometer sample, uT^2.
    compass_variance_rad2 : float
        Variance of one compass heading, rad^2: this is R (nan without magnetometer).
    mag_rate_hz : float
    duration_s : float
    source : str
    vertical : str
        How the vertical was found (``"accelerometer"`` or ``"assumed flat (no accelerometer)"``).
    """

    gyro_bias_radps: np.ndarray | None
    gyro_variance_rad2ps2: np.ndarray | None
    yaw_rate_variance_rad2ps2: float
    gyro_rate_hz: float
    mag_variance_uT2: np.ndarray | None
    compass_variance_rad2: float
    mag_rate_hz: float
    duration_s: float
    source: str = ""
    vertical: str = ""
    notes: tuple = field(default_factory=tuple)

    @property
    def process_noise_rad2ps(self) -> float:
        """q = yaw-rate sample variance / sample rate: the heading random-walk intensity, rad^2/s."""
        if not (np.isfinite(self.yaw_rate_variance_rad2ps2) and self.gyro_rate_hz > 0):
            return float("nan")
        return float(self.yaw_rate_variance_rad2ps2 / self.gyro_rate_hz)

    def kalman_settings(self, base: HeadingKalmanSettings | None = None) -> HeadingKalmanSettings:
        """Settings with q and R from this measurement (``base``'s values where not measured).

        Parameters
        ----------
        base : HeadingKalmanSettings, optional
            Values for what was not measured (q not finite, R not finite and positive) and the
            initial variance; default ``HeadingKalmanSettings()``.

        Returns
        -------
        HeadingKalmanSettings
            ``process_noise_rad2ps`` = :attr:`process_noise_rad2ps` (rad^2/s),
            ``compass_variance_rad2`` = :attr:`compass_variance_rad2` (rad^2).
        """
        base = base if base is not None else HeadingKalmanSettings()
        q = self.process_noise_rad2ps
        r = self.compass_variance_rad2
        return HeadingKalmanSettings(
            process_noise_rad2ps=q if np.isfinite(q) else base.process_noise_rad2ps,
            compass_variance_rad2=r if np.isfinite(r) and r > 0 else base.compass_variance_rad2,
            initial_variance_rad2=base.initial_variance_rad2,
        )

    def to_dict(self) -> dict:
        def arr(a):
            return None if a is None else [float(v) for v in a]

        def num(x):
            return None if not np.isfinite(x) else float(x)

        return {
            "schema": "pdrkit-noise/1",
            "source": self.source,
            "duration_s": round(self.duration_s, 3),
            "Q_process_noise_rad2ps": num(self.process_noise_rad2ps),
            "R_compass_variance_rad2": num(self.compass_variance_rad2),
            "compass_std_deg": num(math.degrees(math.sqrt(self.compass_variance_rad2))) if np.isfinite(self.compass_variance_rad2) else None,
            "gyro_bias_radps": arr(self.gyro_bias_radps),
            "gyro_variance_rad2ps2": arr(self.gyro_variance_rad2ps2),
            "yaw_rate_variance_rad2ps2": num(self.yaw_rate_variance_rad2ps2),
            "gyro_rate_hz": num(self.gyro_rate_hz),
            "mag_variance_uT2": arr(self.mag_variance_uT2),
            "mag_rate_hz": num(self.mag_rate_hz),
            "vertical": self.vertical,
            "notes": list(self.notes),
        }

    @classmethod
    def from_dict(cls, d: dict, source: str = "") -> "HeadingNoise":
        """A noise measurement from :meth:`to_dict`'s output (``pdrkit noise --json``).

        Missing or None values are nan (arrays: None).  A dict with ``Q_process_noise_rad2ps`` but
        no ``yaw_rate_variance_rad2ps2`` keeps that q (as the variance, at a rate of 1 Hz).

        Parameters
        ----------
        d : dict
            Needs ``R_compass_variance_rad2`` or ``Q_process_noise_rad2ps``; the other keys of
            :meth:`to_dict` are optional.
        source : str
            Where ``d`` came from (for the error message, and ``source`` when ``d`` has none).

        Returns
        -------
        HeadingNoise

        Raises
        ------
        PdrkitError
            ``d`` has neither Q nor R.
        """
        def arr(k):
            v = d.get(k)
            return None if v is None else np.asarray(v, dtype=float)

        def num(k):
            v = d.get(k)
            return float("nan") if v is None else float(v)

        if "R_compass_variance_rad2" not in d and "Q_process_noise_rad2ps" not in d:
            raise PdrkitError(f"{source or 'noise'}: not a pdrkit noise file (no Q or R)")
        rate = num("gyro_rate_hz")
        yaw_var = num("yaw_rate_variance_rad2ps2")
        if not np.isfinite(yaw_var) and np.isfinite(num("Q_process_noise_rad2ps")):
            rate, yaw_var = 1.0, num("Q_process_noise_rad2ps")
        return cls(
            gyro_bias_radps=arr("gyro_bias_radps"),
            gyro_variance_rad2ps2=arr("gyro_variance_rad2ps2"),
            yaw_rate_variance_rad2ps2=yaw_var,
            gyro_rate_hz=rate,
            mag_variance_uT2=arr("mag_variance_uT2"),
            compass_variance_rad2=num("R_compass_variance_rad2"),
            mag_rate_hz=num("mag_rate_hz"),
            duration_s=num("duration_s"),
            source=str(d.get("source", source)),
            vertical=str(d.get("vertical", "")),
            notes=tuple(d.get("notes", ())),
        )


def estimate_noise(rec) -> HeadingNoise:
    """Measure gyroscope and compass noise on a still recording.

    Parameters
    ----------
    rec : Recording
        The phone lying still (e.g. ``matlab-mobile/neva-y/mag-cov.mat``), with a gyroscope and/or
        magnetometer.  Variances are about the mean; the vertical is the mean accelerometer direction,
        or the device z axis without an accelerometer.

    Returns
    -------
    HeadingNoise

    Raises
    ------
    RecordingError
        No gyroscope and no magnetometer, too few samples, or the phone was not still (gyroscope
        standard deviation above 0.02 rad/s or compass heading standard deviation above 5 deg).
    """
    gyro, mag, acc = rec.gyroscope, rec.magnetometer, rec.accelerometer
    if gyro is None and mag is None:
        raise RecordingError(rec.source, "no gyroscope or magnetometer: nothing to measure noise on")
    for s in (gyro, mag):
        if s is not None and len(s) < 20:
            raise RecordingError(rec.source, f"{s.name} has only {len(s)} samples; at least 20 are needed")
    notes = []
    if acc is not None:
        g = acc.values.mean(axis=0)
        up = g / np.linalg.norm(g)
        vertical = "accelerometer"
    else:
        up = np.array([0.0, 0.0, 1.0])
        vertical = "assumed flat (no accelerometer)"
    gb = gv = None
    yaw_var, grate = float("nan"), float("nan")
    if gyro is not None:
        w = gyro.values
        gb, gv = w.mean(axis=0), w.var(axis=0, ddof=1)
        if float(np.sqrt(gv.max())) > STILL_GYRO_STD_RADPS:
            raise RecordingError(
                rec.source,
                f"the phone is not still: gyroscope standard deviation {np.sqrt(gv.max()):.3f} rad/s "
                f"exceeds {STILL_GYRO_STD_RADPS} (a still recording is needed to measure noise)",
            )
        yaw_var = float(np.var(-(w @ up), ddof=1))
        grate = gyro.rate_hz
    mv = None
    cvar, mrate = float("nan"), float("nan")
    if mag is not None:
        m = mag.values
        mv = m.var(axis=0, ddof=1)
        h = compass_heading(m, np.broadcast_to(up, m.shape))
        mean = circular_mean(h)
        cvar = float(np.var(wrap_pi(h - mean), ddof=1))
        if math.sqrt(cvar) > STILL_COMPASS_STD_RAD:
            raise RecordingError(
                rec.source,
                f"the phone is not still: compass heading standard deviation {math.degrees(math.sqrt(cvar)):.1f} "
                f"deg exceeds {math.degrees(STILL_COMPASS_STD_RAD):.0f} (or the field is disturbed)",
            )
        mrate = mag.rate_hz
        notes.append("compass variance from the uncalibrated field (a hard-iron offset changes it little)")
    return HeadingNoise(gb, gv, yaw_var, grate, mv, cvar, mrate, rec.duration_s, rec.source, vertical, tuple(notes))


def load_noise(noise) -> HeadingNoise:
    """A :class:`HeadingNoise` from itself, a Recording, a ``pdrkit noise --json`` file or a recording path.

    Parameters
    ----------
    noise : HeadingNoise, Recording, dict, str or path-like
        A HeadingNoise is returned as is; a Recording is measured (:func:`estimate_noise`); a dict
        is :meth:`HeadingNoise.from_dict`'s; a path to an existing ``.json`` file is read as noise
        JSON, any other path is read as a still recording (:func:`pdrkit.read`) and measured.

    Returns
    -------
    HeadingNoise

    Raises
    ------
    PdrkitError
        ``noise`` is of none of these types, the JSON file cannot be read or is not a noise file,
        or the recording cannot be read.
    RecordingError
        The recording is not usable for noise (:func:`estimate_noise`).
    """
    if isinstance(noise, HeadingNoise):
        return noise
    if isinstance(noise, Recording):
        return estimate_noise(noise)
    if isinstance(noise, dict):
        return HeadingNoise.from_dict(noise)
    if isinstance(noise, (str, Path)):
        p = Path(noise)
        if p.suffix.lower() == ".json" and p.is_file():
            return HeadingNoise.from_dict(read_json(p, "noise JSON"), str(p))
        return estimate_noise(read(p))
    raise PdrkitError(
        f"'noise' must be a HeadingNoise, a Recording, a noise JSON file or a recording path; got {type(noise).__name__}"
    )
