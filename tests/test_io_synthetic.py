"""Readers on small files written here: variants absent from the corpus, and damaged input."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from conftest import corpus_path

import pdrkit
from pdrkit.errors import RecordingError, UnknownFormatError

G = 9.80665
T0_NS = 1_700_000_000_000_000_000


# ---------------------------------------------------------------- phyphox CSV dialects

def _phyphox_rows(n=5):
    t = 0.01 + 0.01 * np.arange(n)
    acc = np.column_stack([0.1 + 0.01 * np.arange(n), -0.2 * np.ones(n), 9.81 - 0.001 * np.arange(n)])
    return t, acc


def _write_table(path, header, rows, sep, decimal):
    def fmt(x):
        s = f"{x:.9E}"
        return s.replace(".", ",") if decimal == "," else s

    lines = [sep.join(f'"{h}"' for h in header)]
    lines += [sep.join(fmt(x) for x in row) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


@pytest.mark.parametrize("sep, decimal", [(";", ","), ("\t", ","), ("\t", "."), (",", ".")])
def test_phyphox_separators_and_decimal_comma(tmp_path, sep, decimal):
    t, acc = _phyphox_rows()
    header = ["Time (s)", "Acceleration x (m/s^2)", "Acceleration y (m/s^2)", "Acceleration z (m/s^2)"]
    _write_table(tmp_path / "Accelerometer.csv", header, np.column_stack([t, acc]), sep, decimal)
    (tmp_path / "meta").mkdir()
    _write_table(tmp_path / "meta" / "x.csv", ["a"], [[1.0]], sep, decimal)  # unrelated meta file
    rec = pdrkit.read(tmp_path)
    assert rec.format == "phyphox"
    np.testing.assert_allclose(rec.accelerometer.values, acc, rtol=1e-9)
    np.testing.assert_allclose(rec.accelerometer.t_s, t - t[0], atol=1e-12)


def test_phyphox_ios_headers_and_clock(tmp_path):
    t, acc = _phyphox_rows()
    _write_table(tmp_path / "Accelerometer.csv", ["Time (s)", "X (m/s^2)", "Y (m/s^2)", "Z (m/s^2)"],
                 np.column_stack([t, acc]), ",", ".")
    lin = acc - [0, 0, 9.81]
    _write_table(tmp_path / "Linear Accelerometer.csv", ["Time (s)", "X (m/s^2)", "Y (m/s^2)", "Z (m/s^2)"],
                 np.column_stack([t, lin]), ",", ".")
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "time.csv").write_text(
        '"event","experiment time","system time","system time text"\n'
        '"START",0.000000000E0,1700000000.500,"2023-11-14 22:13:20.500 UTC+00:00"\n'
    )
    rec = pdrkit.read(tmp_path)
    np.testing.assert_allclose(rec.accelerometer.values, acc)
    np.testing.assert_allclose(rec["linear_acceleration"].values, lin)
    # t_s = 0 is the first sample, 0.01 s after START.
    assert rec.start_time.timestamp() == pytest.approx(1700000000.51, abs=1e-6)


def test_phyphox_empty_cells_are_dropped(tmp_path):
    (tmp_path / "Gyroscope.csv").write_text(
        '"Time (s)","Gyroscope x (rad/s)","Gyroscope y (rad/s)","Gyroscope z (rad/s)"\n'
        "0.0,0.1,0.2,0.3\n0.1,,0.2,0.3\n0.2,NaN,0.2,0.3\n0.3,0.4,0.5,0.6\n"
    )
    rec = pdrkit.read(tmp_path)
    np.testing.assert_allclose(rec.gyroscope.values, [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    np.testing.assert_allclose(rec.gyroscope.t_s, [0.0, 0.3])


def test_phyphox_header_only_is_refused(tmp_path):
    (tmp_path / "Accelerometer.csv").write_text('"Time (s)","Acceleration x (m/s^2)","Acceleration y (m/s^2)","Acceleration z (m/s^2)"\n')
    with pytest.raises(RecordingError, match="no sensor samples"):
        pdrkit.read(tmp_path)


# ---------------------------------------------------------------- Sensor Logger

def _sensorlogger_tables(n=4, gravity_z=-G):
    """A phone lying face up, iOS-signed gravity by default, small user acceleration."""
    t = T0_NS + 10_000_000 * np.arange(n)
    user = np.column_stack([0.1 * np.ones(n), 0.2 * np.ones(n), 0.05 * np.arange(n)])
    grav = np.column_stack([np.zeros(n), np.zeros(n), gravity_z * np.ones(n)])
    quat = np.column_stack([np.zeros(n), np.zeros(n), np.zeros(n), np.ones(n)])  # qx qy qz qw: identity
    return t, user, grav, quat


def _write_sensorlogger(folder, platform, gravity_z=-G):
    t, user, grav, quat = _sensorlogger_tables(gravity_z=gravity_z)
    folder.mkdir(exist_ok=True)
    (folder / "Metadata.csv").write_text(f"version,device name,recording epoch time,platform\n3,phone,{T0_NS // 10**6},{platform}\n")

    def table(name, cols, vals):
        rows = [f"{ti},{(ti - T0_NS) / 1e9}," + ",".join(repr(float(x)) for x in v) for ti, v in zip(t, vals)]
        (folder / f"{name}.csv").write_text("time,seconds_elapsed," + ",".join(cols) + "\n" + "\n".join(rows) + "\n")

    table("Accelerometer", ["z", "y", "x"], user[:, ::-1])
    table("Gravity", ["z", "y", "x"], grav[:, ::-1])
    table("Orientation", ["qx", "qy", "qz", "qw"], quat)
    return t, user, grav


def test_sensorlogger_ios_sign_and_frame(tmp_path):
    _, user, grav = _write_sensorlogger(tmp_path / "ios", "ios")
    rec = pdrkit.read(tmp_path / "ios")
    assert rec.metadata["platform"] == "ios"
    # Android convention: face up reads +g on z, and the user acceleration flips too.
    np.testing.assert_allclose(rec.accelerometer.values, -(user + grav))
    assert rec.accelerometer.values[0, 2] == pytest.approx(G - 0.0)
    np.testing.assert_allclose(rec["gravity"].values, -grav)
    # Identity attitude in CoreMotion's north-west-up frame: device y points west, azimuth -90 deg.
    np.testing.assert_allclose(rec.orientation.values[:, 0], -np.pi / 2, atol=1e-12)
    assert rec.metadata["orientation_reference"] == "true"


def test_sensorlogger_android_keeps_signs(tmp_path):
    _, user, grav = _write_sensorlogger(tmp_path / "android", "android", gravity_z=G)
    rec = pdrkit.read(tmp_path / "android")
    np.testing.assert_allclose(rec.accelerometer.values, user + grav)
    # Identity attitude in ENU: device y points north.
    np.testing.assert_allclose(rec.orientation.values, 0.0, atol=1e-12)


def test_sensorlogger_ios_in_g_is_scaled(tmp_path):
    _, user, grav = _write_sensorlogger(tmp_path / "g", "ios", gravity_z=-1.0)
    rec = pdrkit.read(tmp_path / "g")
    np.testing.assert_allclose(rec["gravity"].values[:, 2], G)
    np.testing.assert_allclose(rec.accelerometer.values, -G * (user + grav))


def test_sensorlogger_platform_inferred_without_metadata(tmp_path):
    _write_sensorlogger(tmp_path / "x", "ios")
    (tmp_path / "x" / "Metadata.csv").unlink()
    rec = pdrkit.read(tmp_path / "x")
    # Gravity opposite to the quaternion's vertical: iOS.
    assert rec.metadata["platform"] == "ios"
    assert rec.accelerometer.values[0, 2] > 9


def test_sensorlogger_without_gravity_says_what_is_missing(tmp_path):
    _write_sensorlogger(tmp_path / "x", "android", gravity_z=G)
    (tmp_path / "x" / "Gravity.csv").unlink()
    rec = pdrkit.read(tmp_path / "x")
    assert rec.accelerometer is None and "linear_acceleration" in rec
    assert any("neither Gravity.csv nor TotalAcceleration.csv" in n for n in rec.metadata["notes"])


def test_sensorlogger_json_export_matches_csv(tmp_path):
    t, user, grav = _write_sensorlogger(tmp_path / "csv", "ios")
    items = [{"sensor": "Metadata", "version": "3", "platform": "ios", "device name": "phone"}]
    for ti, u, g in zip(t, user, grav):
        common = {"time": str(ti), "seconds_elapsed": str((ti - T0_NS) / 1e9)}
        items.append({"sensor": "Accelerometer", **common, "x": str(u[0]), "y": str(u[1]), "z": str(u[2])})
        items.append({"sensor": "Gravity", **common, "x": str(g[0]), "y": str(g[1]), "z": str(g[2])})
        items.append({"sensor": "Orientation", **common, "qw": "1", "qx": "0", "qy": "0", "qz": "0"})
    path = tmp_path / "export.json"
    path.write_text(json.dumps(items))
    a, b = pdrkit.read(path), pdrkit.read(tmp_path / "csv")
    assert a.format == "sensorlogger" and set(a.streams) == set(b.streams)
    for name in a.streams:
        np.testing.assert_allclose(a[name].t_s, b[name].t_s, atol=1e-9)
        np.testing.assert_allclose(a[name].values, b[name].values, atol=1e-12)


def test_sensorlogger_zip_matches_folder(tmp_path):
    _write_sensorlogger(tmp_path / "rec", "android", gravity_z=G)
    z = tmp_path / "rec.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for p in (tmp_path / "rec").iterdir():
            zf.write(p, p.name)  # Sensor Logger zips hold the CSVs at the top level
    a, b = pdrkit.read(z), pdrkit.read(tmp_path / "rec")
    assert a.source == str(z)
    np.testing.assert_allclose(a.accelerometer.values, b.accelerometer.values)


def test_error_inside_a_zip_names_the_zip_and_the_member(tmp_path):
    _write_sensorlogger(tmp_path / "rec", "android", gravity_z=G)
    (tmp_path / "rec" / "Gravity.csv").write_text("stamp,x,y,z\n1,2,3,4\n")
    z = tmp_path / "bad.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for p in (tmp_path / "rec").iterdir():
            zf.write(p, p.name)
    with pytest.raises(RecordingError) as e:
        pdrkit.read(z)
    assert str(e.value).startswith(str(z)) and "Gravity.csv in the archive" in str(e.value)


# ---------------------------------------------------------------- damaged and unknown input

def test_empty_file(tmp_path):
    p = tmp_path / "empty.csv"
    p.write_text("")
    with pytest.raises(RecordingError, match="empty") as e:
        pdrkit.read(p)
    assert str(p) in str(e.value)


def test_missing_path(tmp_path):
    with pytest.raises(RecordingError, match="no such file"):
        pdrkit.read(tmp_path / "nope")


def test_unknown_format_points_to_the_format_list(tmp_path):
    p = tmp_path / "notes.txt"
    p.write_text("hello\nworld\n")
    with pytest.raises(UnknownFormatError) as e:
        pdrkit.read(p)
    msg = str(e.value)
    # Issue 16: one short line pointing to the list, not the ~930-character list itself.
    assert msg.startswith(str(p)) and "'hello'" in msg and "pdrkit info --formats" in msg
    assert len(e.value.problem) <= 150


def test_info_formats_lists_the_formats(capsys):
    from pdrkit.cli import main

    assert main(["info", "--formats"]) == 0
    out = capsys.readouterr().out
    for fmt in ("Sensor Logger", "phyphox", "GetSensorData", "HyperIMU", "Oxford", "Tyrex", "XML"):
        assert fmt in out


def test_empty_folder(tmp_path):
    with pytest.raises(UnknownFormatError, match="folder holding nothing"):
        pdrkit.read(tmp_path)


@pytest.mark.parametrize("rel, match", [
    ("ipin2019-xml/weixijia-1.xml", "truncated"),
    ("phyphox/adtngrha-android/My Experiment adit 2023-04-16 18-40-30.xls", "truncated or damaged"),
])
def test_truncated_file(tmp_path, rel, match):
    src = corpus_path(rel).read_bytes()
    p = tmp_path / ("cut" + rel[rel.rindex("."):])
    p.write_bytes(src[: len(src) // 2])
    with pytest.raises(RecordingError, match=match) as e:
        pdrkit.read(p)
    assert str(p) in str(e.value)


def test_truncated_zip(tmp_path):
    _write_sensorlogger(tmp_path / "rec", "android", gravity_z=G)
    z = tmp_path / "rec.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for p in (tmp_path / "rec").iterdir():
            zf.write(p, p.name)
    data = z.read_bytes()
    z.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="zip") as e:
        pdrkit.read(z)
    assert str(z) in str(e.value)


def test_damaged_json(tmp_path):
    p = tmp_path / "export.json"
    p.write_text('[{"sensor": "Accelerometer", "time": "1", "x": "0"')
    with pytest.raises(RecordingError, match="damaged Sensor Logger JSON") as e:
        pdrkit.read(p)
    assert str(p) in str(e.value)


def test_getsensordata_truncated_last_line_is_dropped(tmp_path):
    head = "% LogFile created by the 'GetSensorData' App for Android.\n"
    lines = [f"ACCE;{0.02 * i:.4f};{100 + 0.02 * i:.4f};0.1;0.2;9.8;3" for i in range(5)]
    p = tmp_path / "log.txt"
    p.write_text(head + "\n".join(lines) + "\nACCE;0.1000;100.1000;0.1")  # cut mid-line
    rec = pdrkit.read(p)
    assert len(rec.accelerometer) == 5
    np.testing.assert_allclose(rec.accelerometer.t_s, 0.02 * np.arange(5), atol=1e-9)


def test_getsensordata_without_sensor_lines(tmp_path):
    p = tmp_path / "log.txt"
    p.write_text("% LogFile created by the 'GetSensorData' App for Android.\nWIFI;1.0;2.0;ssid;mac;2400;-60\n")
    with pytest.raises(RecordingError, match="without ACCE") as e:
        pdrkit.read(p)
    assert str(p) in str(e.value)


def test_hyperimu_without_any_clock(tmp_path):
    p = tmp_path / "HIMU.csv"
    p.write_text("@ HyperIMU - ianovir - 2017\n@ Date: Tue Nov 14 21:35:26 GMT+01:00 2017\n\n"
                 "MPL_Accelerometer.x,MPL_Accelerometer.y,MPL_Accelerometer.z\n0.1,0.2,9.8\n0.1,0.2,9.7\n")
    with pytest.raises(RecordingError, match="sample times unknown"):
        pdrkit.read(p)


def test_oxford_all_zero_accelerometer(tmp_path):
    p = tmp_path / "user_hand_1.csv"
    p.write_text("1000000000000,0.0,0.0,0.0\n1000010000000,0.0,0.0,0.0\n")
    with pytest.raises(RecordingError, match="all rows are zero"):
        pdrkit.read(p)


def test_unquoted_time_header_is_a_generic_csv_not_phyphox(tmp_path):
    # phyphox always quotes its header cells; the generic CSV reader comes last in the dispatch
    # order, so phyphox must not claim an unquoted "time (s)" table.
    p = tmp_path / "walk.csv"
    p.write_text("time (s),acc x (m/s^2),acc y (m/s^2),acc z (m/s^2)\n0.0,0.1,0.2,9.8\n0.01,0.1,0.2,9.8\n")
    assert pdrkit.read(p).format == "generic-csv"


def test_phyphox_xlsx_export(tmp_path):
    import pandas as pd

    t, acc = _phyphox_rows()
    p = tmp_path / "Experiment 2024-01-01.xlsx"
    with pd.ExcelWriter(p, engine="openpyxl") as xw:
        pd.DataFrame(np.column_stack([t, acc]), columns=["Time (s)", "Acceleration x (m/s^2)", "Acceleration y (m/s^2)",
                                                          "Acceleration z (m/s^2)"]).to_excel(xw, sheet_name="Accelerometer", index=False)
        pd.DataFrame(np.column_stack([t, acc - [0, 0, 9.81]]), columns=["Time (s)", "Linear Acceleration x (m/s^2)",
                     "Linear Acceleration y (m/s^2)", "Linear Acceleration z (m/s^2)"]).to_excel(xw, sheet_name="Linear Acceleration", index=False)
        pd.DataFrame({"event": ["START"], "experiment time": [0.0], "system time": [1700000000.0],
                      "system time text": ["x"]}).to_excel(xw, sheet_name="Metadata Time", index=False)
        pd.DataFrame({"property": ["deviceBrand", "deviceModel"], "value": ["Apple", "iPhone14,2"]}).to_excel(
            xw, sheet_name="Metadata Device", index=False)
    rec = pdrkit.read(p)
    assert rec.format == "phyphox" and rec.metadata["platform"] == "ios"
    np.testing.assert_allclose(rec.accelerometer.values, acc)
    np.testing.assert_allclose(rec["linear_acceleration"].values, acc - [0, 0, 9.81])
    assert rec.start_time.timestamp() == pytest.approx(1700000000.01, abs=1e-6)


def test_phyphox_zip_of_an_export_folder(tmp_path):
    t, acc = _phyphox_rows()
    folder = tmp_path / "Acceleration with g 2024-01-01"
    folder.mkdir()
    header = ["Time (s)", "Acceleration x (m/s^2)", "Acceleration y (m/s^2)", "Acceleration z (m/s^2)"]
    _write_table(folder / "Raw Data.csv", header, np.column_stack([t, acc]), ",", ".")
    (folder / "meta").mkdir()
    (folder / "meta" / "device.csv").write_text('"property","value"\n"deviceBrand","samsung"\n')
    z = tmp_path / "export.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for p in folder.rglob("*"):
            zf.write(p, p.relative_to(tmp_path).as_posix())
    rec = pdrkit.read(z)
    assert rec.format == "phyphox" and rec.source == str(z)
    np.testing.assert_allclose(rec.accelerometer.values, acc)


def test_pipeline_skips_heading_with_single_gyro_and_mag_sample():
    # One gyroscope and one magnetometer sample cannot give a heading; the run still counts steps
    # and says why heading was skipped (it used to stop with a misleading error).
    from pdrkit import pipeline
    from pdrkit.recording import build_recording
    from pdrkit.simulate import simulate_walk

    w = simulate_walk(duration_s=30.0, rate_hz=50.0, seed=1)
    rec = build_recording({"accelerometer": (w.t_s, w.acc_mps2), "gyroscope": (w.t_s[:1], w.gyro_radps[:1]),
                           "magnetometer": (w.t_s[:1], w.mag_uT[:1])}, source="sim")
    res = pipeline.run(rec)
    assert res.steps.count > 0 and res.heading is None
    assert any(s.startswith("heading:") for s in res.skipped)


def test_folder_with_one_generic_csv_is_not_taken_for_phyphox(tmp_path):
    # "Time (s)" then unit-suffixed columns is also how a generic CSV may be written; without a
    # phyphox meta/ folder or phyphox's own column names the folder is the generic CSV inside it.
    d = tmp_path / "f1"
    d.mkdir()
    t = np.arange(200) / 100.0
    rows = "\n".join(f"{x:.2f},0.1,0.2,9.8,0.01,0.02,0.03" for x in t)
    (d / "walk.csv").write_text("Time (s),acc_x (m/s^2),acc_y (m/s^2),acc_z (m/s^2),gyro_x (rad/s),"
                                "gyro_y (rad/s),gyro_z (rad/s)\n" + rows + "\n")
    rec = pdrkit.read(d)
    assert rec.format == "generic-csv"
    assert rec.accelerometer is not None and rec.gyroscope is not None


def test_matlab_csv_folder_never_guesses_a_sensor_from_an_unknown_name(tmp_path):
    # A bare "Timestamp" header names no timetable; the file name must, and a name such as
    # RotationRate (another app's table) is not taken for the accelerometer.
    rows = "Timestamp,X,Y,Z\n" + "".join(f"07-May-2023 18:54:{4 + 0.1 * i:06.3f},0.1,0.2,0.3\n" for i in range(30))
    d = tmp_path / "mm"
    d.mkdir()
    (d / "RotationRate.csv").write_text(rows)
    (d / "MagneticField.csv").write_text(rows)
    rec = pdrkit.read(d)
    assert rec.format == "matlab-mobile"
    assert rec.magnetometer is not None and rec.accelerometer is None and rec.gyroscope is None
    assert any("RotationRate.csv" in n and "ignored" in n for n in rec.metadata["notes"])
    from pdrkit.io.matlab_mobile import _csv_variable

    (d / "location_accuracy.csv").write_text(rows)
    assert _csv_variable(d / "location_accuracy.csv") == "Position"  # longest word wins, not "acc"


def test_absurd_values_drop_their_row_like_non_finite_ones():
    # One corrupted cell (1e308 uT) used to overflow the magnetometer fit (LinAlgError, exit 1).
    from pdrkit.recording import MAX_ABS_VALUE, build_recording

    t = np.arange(10) / 10.0
    mag = np.tile([20.0, 5.0, -40.0], (10, 1))
    mag[3, 2] = 1e308
    mag[5, 0] = np.inf
    rec = build_recording({"magnetometer": (t, mag)}, source="x")
    assert len(rec.magnetometer) == 8 and np.all(np.abs(rec.magnetometer.values) <= MAX_ABS_VALUE)
    np.testing.assert_allclose(rec.magnetometer.t_s, np.delete(t, [3, 5]))


@pytest.mark.parametrize("rel, module, attr, says", [
    ("phyphox/adtngrha-android/My Experiment adit 2023-04-16 18-40-30.xls", "pandas", "read_excel",
     "cannot read Excel workbooks here"),
    ("seed/fieldwalk3.mat", "matio", "load_from_mat", "cannot read .mat files here"),
])
def test_a_missing_or_old_package_is_not_called_a_damaged_file(monkeypatch, rel, module, attr, says):
    # A packaging audit helper: with xlrd 2.0.0 (pandas needs 2.0.1) the good workbook was "truncated or
    # damaged".  The package is made to fail to import here as an old or missing one does.
    import importlib

    def missing(*a, **k):
        raise ImportError("Pandas requires version '2.0.1' or newer of 'xlrd' (version '2.0.0' currently installed).")

    import warnings

    with warnings.catch_warnings():  # mat-io sets a pandas option pandas 3 warns about (the reader hides it too)
        warnings.simplefilter("ignore")
        mod = importlib.import_module(module)
    monkeypatch.setattr(mod, attr, missing)
    with pytest.raises(RecordingError, match=says) as e:
        pdrkit.read(corpus_path(rel))
    assert "damaged" not in str(e.value) and "2.0.1" in str(e.value)
