"""phyphox tables in units other than phyphox's own: converted where unambiguous, else left out and named.

Files are written at test time (no corpus needed).  A flat phone turning clockwise at 0.3 rad/s in a
field of (0, 20, -40) uT, sampled at 100 Hz for 2 s; each table's header names its unit.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import pdrkit
from pdrkit.cli import main as cli_main

G0 = 9.80665
N = 200
T_S = np.arange(N) * 0.01
#: kind -> (phyphox header words, value in pdrkit's units)
SI = {
    "accelerometer": ("Acceleration", (0.0, 0.0, 9.81)),
    "gyroscope": ("Gyroscope", (0.0, 0.0, -0.3)),
    "magnetometer": ("Magnetic field", (0.0, 20.0, -40.0)),
}


def _table(path, kind, unit, factor, *, time_unit="s", time_factor=1.0):
    """One phyphox table of ``kind`` whose values are written in ``unit`` (SI value / ``factor``)."""
    words, value = SI[kind]
    head = [f'"Time ({time_unit})"'] + [f'"{words} {a} ({unit})"' for a in "xyz"]
    rows = [",".join([repr(float(t) / time_factor)] + [repr(v / factor) for v in value]) for t in T_S]
    path.write_text(",".join(head) + "\n" + "\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("kind, unit, factor", [
    ("accelerometer", "m/s^2", 1.0), ("accelerometer", "g", G0), ("accelerometer", "mg", G0 * 1e-3),
    ("gyroscope", "rad/s", 1.0), ("gyroscope", "deg/s", math.pi / 180), ("gyroscope", "°/s", math.pi / 180),
    ("magnetometer", "µT", 1.0), ("magnetometer", "mT", 1000.0), ("magnetometer", "nT", 1e-3),
    ("magnetometer", "mG", 0.1), ("magnetometer", "G", 100.0),
])
def test_a_table_in_a_known_unit_is_converted(tmp_path, kind, unit, factor):
    rec = pdrkit.read(_table(tmp_path / "t.csv", kind, unit, factor))
    s = rec.streams[kind]
    np.testing.assert_allclose(np.median(s.values, axis=0), SI[kind][1], rtol=1e-9, atol=1e-12)
    assert s.rate_hz == pytest.approx(100.0, rel=1e-6)


@pytest.mark.parametrize("time_unit, time_factor", [("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9)])
def test_the_time_column_unit_is_converted(tmp_path, time_unit, time_factor):
    rec = pdrkit.read(_table(tmp_path / "t.csv", "accelerometer", "m/s^2", 1.0,
                             time_unit=time_unit, time_factor=time_factor))
    assert rec.streams["accelerometer"].rate_hz == pytest.approx(100.0, rel=1e-6)
    assert rec.duration_s == pytest.approx(1.99, rel=1e-6)


def test_a_table_in_an_unknown_unit_is_left_out_and_named(tmp_path, capsys):
    folder = tmp_path / "export"
    folder.mkdir()
    (folder / "meta").mkdir()
    _table(folder / "Accelerometer.csv", "accelerometer", "m/s^2", 1.0)
    _table(folder / "Gyroscope.csv", "gyroscope", "mrad/s", 1e-3)  # not a unit pdrkit converts
    _table(folder / "Magnetometer.csv", "magnetometer", "µT", 1.0)
    rec = pdrkit.read(folder)
    assert set(rec.streams) == {"accelerometer", "magnetometer"}
    notes = rec.metadata["notes"]
    assert any("Gyroscope" in n and "'mrad/s'" in n and "does not convert" in n for n in notes), notes
    rc = cli_main(["run", str(folder), "--out", str(tmp_path / "out"), "--no-figures"])
    assert rc == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert any("'mrad/s'" in n for n in s["notes"]), s["notes"]


@pytest.mark.parametrize("kind, unit", [("accelerometer", "ft/s^2"), ("magnetometer", "Oe")])
def test_nothing_in_a_known_unit_is_one_line_naming_the_unit(tmp_path, capsys, kind, unit):
    path = _table(tmp_path / "t.csv", kind, unit, 1.0)
    rc = cli_main(["info", str(path)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and str(path) in err and repr(unit.lower()) in err, err


def test_a_time_column_in_an_unknown_unit_is_named(tmp_path, capsys):
    path = _table(tmp_path / "t.csv", "accelerometer", "m/s^2", 1.0, time_unit="min", time_factor=60.0)
    rc = cli_main(["info", str(path)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "'min'" in err and "Time (min)" in err, err
