"""Readers on the variants real users' files come in, built here from corpus files or small content.

Each variant of a corpus recording (other separators, re-saved headers, zip instead of folder,
schema v2 instead of v3, one CSV per sensor instead of a .mat, ...) must give the same numbers as
the canonical form; partial recordings must do what they can and say what they skipped; bad input
must give one line naming the file and exit status 2.  Nothing is copied into the repository: the
variants are written to ``tmp_path`` at test time.
"""

from __future__ import annotations

import json
import re
import shutil
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import corpus_path

import pdrkit
from pdrkit import pipeline
from pdrkit.cli import main as cli_main
from pdrkit.errors import RecordingError
from pdrkit.steps import detect_steps

PH = "phyphox/tclack88-45steps"
SL3 = "sensorlogger/inhand-20-steps-Zyf"
SL2_IOS = "sensorlogger/inhand-28-steps-Ido"
MM_MAT = "matlab-mobile/neva-y/oldengwalk.mat"
MM_CSV = "matlab-mobile/tclack88-pedometer/50_hand_slow.csv"


def _same_streams(a, b, *, t_tol=1e-9, rtol=1e-12):
    """The two recordings hold the same streams with the same samples (text round trips are exact)."""
    assert set(a.streams) == set(b.streams)
    for name in a.streams:
        sa, sb = a[name], b[name]
        assert len(sa) == len(sb), name
        np.testing.assert_allclose(sa.t_s, sb.t_s, atol=t_tol, rtol=0, err_msg=name)
        np.testing.assert_allclose(sa.values, sb.values, rtol=rtol, atol=1e-12, err_msg=name)


def _steps(rec) -> int:
    acc = rec.accelerometer
    return detect_steps(acc.t_s, acc.values).count


def _zip(folder: Path, dest: Path, *, top: bool) -> Path:
    with zipfile.ZipFile(dest, "w") as zf:
        for p in sorted(folder.rglob("*")):
            if p.is_file():
                rel = p.relative_to(folder)
                zf.write(p, ((folder.name / rel) if top else rel).as_posix())
    return dest


def _cli(capsys, *args) -> tuple[int, str]:
    rc = cli_main([str(a) for a in args])
    return rc, capsys.readouterr().err.strip()


# ------------------------------------------------------------------------------------ phyphox

def _resep(text: str, sep: str, decimal: str) -> str:
    """A phyphox CSV (comma, decimal point) rewritten in another of its export dialects."""
    out = []
    for line in text.splitlines():
        cells = line.split(",")
        if decimal == ",":
            cells = [c if c.startswith('"') else c.replace(".", ",") for c in cells]
        out.append(sep.join(cells))
    return "\n".join(out) + "\n"


def _phyphox_variant(src: Path, dst: Path, rewrite, *, meta: bool = False) -> Path:
    shutil.copytree(src, dst)
    for p in dst.rglob("*.csv"):
        if meta or p.parent.name != "meta":
            p.write_text(rewrite(p.read_text(encoding="utf-8")), encoding="utf-8", newline="")
    return dst


def _unquote_header(text: str) -> str:
    head, _, rest = text.partition("\n")
    return head.replace('"', "") + "\n" + rest


def _ios_header(text: str) -> str:
    head, _, rest = text.partition("\n")
    head = re.sub(r'"(Acceleration|Gyroscope|Magnetic field) ([xyz]) ', lambda m: '"' + m.group(2).upper() + " ", head)
    return head + "\n" + rest


PHYPHOX_TEXT_VARIANTS = {
    "tab": (lambda t: _resep(t, "\t", "."), False),
    "semicolon": (lambda t: _resep(t, ";", "."), False),
    "tab, decimal comma": (lambda t: _resep(t, "\t", ","), False),
    "semicolon, decimal comma, meta too": (lambda t: _resep(t, ";", ","), True),
    "iOS headers (X (m/s^2))": (_ios_header, False),
    "re-saved, quotes dropped": (_unquote_header, False),
    "BOM and CRLF": (lambda t: "\ufeff" + t.replace("\n", "\r\n"), False),
    "truncated last line": (lambda t: t.rstrip("\n")[:-9], False),
}


@pytest.fixture(scope="module")
def phyphox_canonical():
    rec = pdrkit.read(corpus_path(PH))
    return rec, _steps(rec)


@pytest.mark.parametrize("variant", list(PHYPHOX_TEXT_VARIANTS))
def test_phyphox_text_dialects_read_the_same(tmp_path, phyphox_canonical, variant):
    canon, steps = phyphox_canonical
    rewrite, meta = PHYPHOX_TEXT_VARIANTS[variant]
    rec = pdrkit.read(_phyphox_variant(corpus_path(PH), tmp_path / "export", rewrite, meta=meta))
    if variant == "truncated last line":
        # The cut row of each file is dropped (an incomplete number would be a wrong value).
        for name, s in canon.streams.items():
            assert len(canon[name]) - len(rec[name]) in (0, 1)
            n = len(rec[name])
            np.testing.assert_array_equal(rec[name].values[: n - 1], s.values[: n - 1])
    else:
        _same_streams(rec, canon)
        assert rec.start_time == canon.start_time
        assert len(rec.gps) == len(canon.gps)
    assert _steps(rec) == steps


@pytest.mark.parametrize("top", [True, False], ids=["zip of the folder", "zip of the files"])
def test_phyphox_zip_reads_like_the_folder(tmp_path, phyphox_canonical, top):
    canon, _ = phyphox_canonical
    rec = pdrkit.read(_zip(corpus_path(PH), tmp_path / "export.zip", top=top))
    _same_streams(rec, canon)


def test_phyphox_xlsx_one_sheet_per_sensor_reads_like_the_csv_folder(tmp_path, phyphox_canonical):
    canon, steps = phyphox_canonical
    src = corpus_path(PH)
    out = tmp_path / "Acceleration 2023-04-23.xlsx"
    with pd.ExcelWriter(out, engine="openpyxl") as xw:
        for p in sorted(src.glob("*.csv")):
            pd.read_csv(p).to_excel(xw, sheet_name=p.stem.replace("45_", ""), index=False)
        pd.read_csv(src / "meta" / "device.csv").to_excel(xw, sheet_name="Metadata Device", index=False)
        pd.read_csv(src / "meta" / "time.csv").to_excel(xw, sheet_name="Metadata Time", index=False)
    rec = pdrkit.read(out)
    _same_streams(rec, canon)
    assert rec.start_time == canon.start_time and _steps(rec) == steps


def test_phyphox_without_meta_folder(tmp_path, phyphox_canonical):
    canon, _ = phyphox_canonical
    folder = shutil.copytree(corpus_path(PH), tmp_path / "export")
    shutil.rmtree(folder / "meta")
    rec = pdrkit.read(folder)
    _same_streams(rec, canon)
    assert rec.start_time is None  # the wall clock lives only in meta/time.csv


def test_phyphox_empty_cells_and_nan_rows_are_dropped(tmp_path, phyphox_canonical):
    canon, steps = phyphox_canonical

    def holes(text):
        lines = text.splitlines()
        n = lines[0].count(",")
        k = len(lines)
        for i in (k - 3, k // 2, k // 5):
            lines.insert(i, ",".join(["NaN"] * (n + 1)))
        lines.insert(k // 3, lines[k // 3].split(",")[0] + "," * n)
        return "\n".join(lines) + "\n"

    rec = pdrkit.read(_phyphox_variant(corpus_path(PH), tmp_path / "export", holes))
    _same_streams(rec, canon)
    assert _steps(rec) == steps


def test_phyphox_accelerometer_only_runs_and_says_what_it_skipped(tmp_path, capsys, phyphox_canonical):
    canon, steps = phyphox_canonical
    folder = tmp_path / "Acceleration with g"
    folder.mkdir()
    shutil.copy(corpus_path(PH) / "45_Accelerometer.csv", folder / "Accelerometer.csv")
    rec = pdrkit.read(folder)
    assert set(rec.streams) == {"accelerometer"}
    np.testing.assert_array_equal(rec.accelerometer.values, canon.accelerometer.values)
    rc, err = _cli(capsys, "run", folder, "--out", tmp_path / "out", "--no-figures")
    assert rc == 0, err
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["steps"] == steps
    assert any(x.startswith("heading:") for x in s["skipped"])


def test_phyphox_gyroscope_and_magnetometer_only(tmp_path, capsys):
    folder = tmp_path / "export"
    folder.mkdir()
    for name in ("Gyroscope.csv", "Magnetometer.csv"):
        shutil.copy(corpus_path(PH) / name, folder / name)
    rec = pdrkit.read(folder)
    assert set(rec.streams) == {"gyroscope", "magnetometer"}
    rc, err = _cli(capsys, "run", folder, "--out", tmp_path / "out", "--no-figures")
    assert rc == 0, err
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["steps"] == 0 and any(x.startswith("steps:") for x in s["skipped"])


def test_phyphox_location_only_is_one_clear_line(tmp_path, capsys):
    folder = tmp_path / "GPS"
    folder.mkdir()
    shutil.copy(corpus_path(PH) / "Location.csv", folder / "Location.csv")
    shutil.copytree(corpus_path(PH) / "meta", folder / "meta")
    rc, err = _cli(capsys, "info", folder)
    assert rc == 2 and "\n" not in err and str(folder) in err and "only Location" in err


# ------------------------------------------------------------------------------ Sensor Logger

@pytest.fixture(scope="module")
def sl3_canonical():
    rec = pdrkit.read(corpus_path(SL3))
    return rec, _steps(rec)


def _sl_variant(src: Path, dst: Path, fn) -> Path:
    shutil.copytree(src, dst)
    for p in dst.glob("*.csv"):
        if p.stat().st_size and p.name != "Metadata.csv":
            fn(pd.read_csv(p), p.stem).to_csv(p, index=False)
    return dst


@pytest.mark.parametrize("variant", ["schema v2 (no seconds_elapsed)", "columns reversed", "negative seconds_elapsed",
                                     "duplicated rows", "rows shuffled"])
def test_sensorlogger_table_variants_read_the_same(tmp_path, sl3_canonical, variant):
    canon, steps = sl3_canonical
    fn = {
        "schema v2 (no seconds_elapsed)": lambda df, n: df.drop(columns=["seconds_elapsed"]),
        "columns reversed": lambda df, n: df[df.columns[::-1]],
        "negative seconds_elapsed": lambda df, n: df.assign(seconds_elapsed=df["seconds_elapsed"] - 5.0),
        "duplicated rows": lambda df, n: pd.concat([df, df.iloc[100:300]]).sort_values("time", kind="stable"),
        "rows shuffled": lambda df, n: df.sample(frac=1.0, random_state=1),
    }[variant]
    rec = pdrkit.read(_sl_variant(corpus_path(SL3), tmp_path / "export", fn))
    _same_streams(rec, canon)
    assert _steps(rec) == steps


def test_sensorlogger_app_zip_of_files_and_json_and_single_csv_read_the_same(tmp_path, sl3_canonical):
    canon, _ = sl3_canonical
    src = corpus_path(SL3)
    frames, items = [], []
    for p in sorted(src.glob("*.csv")):
        if p.stat().st_size:
            df = pd.read_csv(p, dtype=str, keep_default_na=False)
            frames.append(df.assign(sensor=p.stem)[["sensor", *df.columns]])
            items += [{"sensor": p.stem, **r} for r in df.to_dict("records")]
    (tmp_path / "rec.json").write_text(json.dumps(items))
    pd.concat(frames).to_csv(tmp_path / "rec.csv", index=False)
    for variant in (_zip(src, tmp_path / "2024-03-30_10-43-49.zip", top=False), tmp_path / "rec.json", tmp_path / "rec.csv"):
        rec = pdrkit.read(variant)
        assert rec.format == "sensorlogger" and rec.metadata["platform"] == "android", variant.name
        _same_streams(rec, canon)


def test_sensorlogger_total_acceleration_instead_of_gravity(tmp_path, sl3_canonical):
    canon, steps = sl3_canonical
    folder = shutil.copytree(corpus_path(SL3), tmp_path / "export")
    a, g = pd.read_csv(folder / "Accelerometer.csv"), pd.read_csv(folder / "Gravity.csv")
    a.assign(x=a.x + g.x, y=a.y + g.y, z=a.z + g.z).to_csv(folder / "TotalAcceleration.csv", index=False)
    (folder / "Gravity.csv").unlink()
    rec = pdrkit.read(folder)
    assert "gravity" not in rec.streams
    np.testing.assert_allclose(rec.accelerometer.values, canon.accelerometer.values, rtol=1e-12)
    assert _steps(rec) == steps


def test_sensorlogger_header_only_location_is_a_note(tmp_path, sl3_canonical):
    canon, _ = sl3_canonical
    folder = shutil.copytree(corpus_path(SL3), tmp_path / "export")
    (folder / "Location.csv").write_text("time,seconds_elapsed,bearingAccuracy,speedAccuracy,verticalAccuracy,"
                                         "horizontalAccuracy,speed,bearing,altitude,longitude,latitude\n")
    rec = pdrkit.read(folder)
    _same_streams(rec, canon)
    assert rec.gps is None and any("Location.csv has a header but no samples" in n for n in rec.metadata["notes"])


def test_sensorlogger_extra_sensors_and_files_are_ignored(tmp_path, sl3_canonical):
    canon, _ = sl3_canonical
    folder = shutil.copytree(corpus_path(SL3), tmp_path / "Walk ü 日本 (copy)")
    t0 = int(pd.read_csv(folder / "Accelerometer.csv")["time"].iloc[0])
    (folder / "Annotation.csv").write_text(f"time,seconds_elapsed,text\n{t0 + 10**9},1.1,turn left\n")
    (folder / "Microphone.csv").write_text(f"time,seconds_elapsed,dBFS\n{t0},0.1,-50.2\n")
    (folder / "Microphone.m4a").write_bytes(b"\0\0\0 ftypM4A ")
    (folder / ".DS_Store").write_bytes(b"\0\0\0\1Bud1")
    rec = pdrkit.read(folder)
    _same_streams(rec, canon)


def test_sensorlogger_ios_standardised_frames_are_not_negated_twice(tmp_path):
    canon = pdrkit.read(corpus_path(SL2_IOS))
    # "Standardise Units & Frames" on: the app itself gives iOS acceleration and gravity Android's sign.
    folder = shutil.copytree(corpus_path(SL2_IOS), tmp_path / "export")
    for name in ("Accelerometer.csv", "Gravity.csv"):
        df = pd.read_csv(folder / name)
        df.assign(x=-df.x, y=-df.y, z=-df.z).to_csv(folder / name, index=False)
    rec = pdrkit.read(folder)
    assert rec.metadata["platform"] == "ios"
    np.testing.assert_allclose(rec.accelerometer.values, canon.accelerometer.values, rtol=1e-12)
    assert any("Standardise" in n for n in rec.metadata["notes"])


@pytest.mark.parametrize("stated, negated", [("true", False), ("false", True), (None, True)])
def test_sensorlogger_ios_without_orientation_follows_metadata_standardisation(tmp_path, stated, negated):
    # No Orientation.csv: gravity cannot be checked against the quaternion, so Metadata.csv's
    # ``standardisation`` column (Sensor Logger >= 1.29) decides, and without it the app's default
    # (off: negate) is assumed and said.  The Android walk's values have the sign of a standardised export.
    src = corpus_path(SL3)
    android = shutil.copytree(src, tmp_path / "android", ignore=shutil.ignore_patterns("Orientation.csv"))
    canon = pdrkit.read(android)
    folder = shutil.copytree(android, tmp_path / "ios")
    meta = pd.read_csv(folder / "Metadata.csv", dtype=str, keep_default_na=False)
    meta["platform"] = "ios"
    if stated is not None:
        meta["standardisation"] = stated
    meta.to_csv(folder / "Metadata.csv", index=False)
    rec = pdrkit.read(folder)
    assert rec.metadata["platform"] == "ios"
    sign = -1.0 if negated else 1.0
    for name in ("accelerometer", "gravity", "linear_acceleration"):
        np.testing.assert_array_equal(rec[name].values, sign * canon[name].values, err_msg=name)
    np.testing.assert_array_equal(rec.magnetometer.values, canon.magnetometer.values)
    note = next(n for n in rec.metadata["notes"] if "Standardise" in n)
    assert ("not negated" in note) != negated and (stated or "neither") in note


def test_sensorlogger_inf_and_nan_cells_drop_their_rows_without_warnings(tmp_path, sl3_canonical):
    canon, steps = sl3_canonical

    def poke(df, name):
        df = df.astype({c: float for c in df.columns if c != "time"})
        cols = [c for c in df.columns if c not in ("time", "seconds_elapsed")]
        df.loc[df.index[50], cols[0]] = np.inf
        df.loc[df.index[60], cols[-1]] = np.nan
        return df

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = pdrkit.read(_sl_variant(corpus_path(SL3), tmp_path / "export", poke))
    for name, s in rec.streams.items():
        assert np.isfinite(s.values).all() and len(canon[name]) - len(s) in (1, 2, 3), name
    assert _steps(rec) == steps


def test_sensorlogger_accelerometer_only_says_gravity_is_missing(tmp_path, capsys):
    folder = tmp_path / "export"
    folder.mkdir()
    for name in ("Accelerometer.csv", "Metadata.csv"):
        shutil.copy(corpus_path(SL3) / name, folder / name)
    rc, err = _cli(capsys, "run", folder, "--out", tmp_path / "out", "--no-figures")
    assert rc == 0, err
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["steps"] > 0 and any("gravity" in x for x in s["skipped"])


# ----------------------------------------------------------------------------- MATLAB Mobile

@pytest.fixture(scope="module")
def mm_mat():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # mat-io warns about pandas options on import
        import matio

        tables = matio.load_from_mat(str(corpus_path(MM_MAT)))
    return pdrkit.read(corpus_path(MM_MAT)), {k: v for k, v in tables.items() if not k.startswith("__")}


def _mm_csvs(tables, folder: Path, names, *, bare: bool = False) -> Path:
    """The timetables as MATLAB writes them: ``<Var>_Timestamp`` (or bare ``Timestamp``), ms date-times."""
    folder.mkdir()
    for k in names:
        df = tables[k].copy()
        df.insert(0, "Timestamp" if bare else f"{k}_Timestamp", df.index.strftime("%d-%b-%Y %H:%M:%S.%f").str[:-3])
        df.to_csv(folder / f"{k}.csv", index=False)
    return folder


# The CSV date-times carry milliseconds, truncated (as MATLAB's .SSS display format does), and the
# .mat timestamps sit up to ~1 ms off the grid in float, so times agree to within 1 ms, not exactly.
_MS = 1e-3 + 1e-9


@pytest.mark.parametrize("form", ["folder", "zip", "folder, bare Timestamp headers"])
def test_matlab_mobile_one_csv_per_sensor_reads_like_the_mat(tmp_path, mm_mat, form):
    canon, tables = mm_mat
    folder = _mm_csvs(tables, tmp_path / "sensorlog", ["Acceleration", "AngularVelocity", "MagneticField", "Orientation",
                                                       "Position"], bare="bare" in form)
    path = _zip(folder, tmp_path / "sensorlog.zip", top=False) if form == "zip" else folder
    rec = pdrkit.read(path)
    assert rec.format == "matlab-mobile"
    _same_streams(rec, canon, t_tol=_MS, rtol=1e-9)
    assert len(rec.gps) == len(canon.gps)
    assert _steps(rec) == _steps(canon)


@pytest.mark.parametrize("subset", [("Acceleration",), ("Acceleration", "Position"), ("AngularVelocity", "MagneticField")])
def test_matlab_mobile_mat_with_a_subset_of_timetables(tmp_path, mm_mat, subset):
    canon, tables = mm_mat
    p = tmp_path / "sub.mat"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import matio

        matio.save_to_mat(str(p), {k: tables[k] for k in subset})
    rec = pdrkit.read(p)
    names = {"Acceleration": "accelerometer", "AngularVelocity": "gyroscope", "MagneticField": "magnetometer"}
    assert set(rec.streams) == {names[k] for k in subset if k in names}
    assert (rec.gps is not None) == ("Position" in subset)
    note = next(n for n in rec.metadata["notes"] if n.startswith("not logged:"))
    assert "Orientation" in note and ("Acceleration" in note) == ("Acceleration" not in subset)
    for name in rec.streams:
        # t_s counts from the earliest sample of the timetables present, so compare spacing and values.
        # mat-io writes date-times as doubles of ms since 1970 (spacing 2.4e-7 s in 2022): 1 us tolerance.
        np.testing.assert_allclose(np.diff(rec[name].t_s), np.diff(canon[name].t_s), atol=1e-6)
        np.testing.assert_array_equal(rec[name].values, canon[name].values)


def test_matlab_mobile_position_only_is_one_clear_line(tmp_path, capsys, mm_mat):
    _, tables = mm_mat
    p = _mm_csvs(tables, tmp_path / "x", ["Position"]) / "Position.csv"
    rc, err = _cli(capsys, "run", p, "--out", tmp_path / "out", "--no-figures")
    assert rc == 2 and "\n" not in err and str(p) in err and "found Position" in err


def test_matlab_mobile_csv_repeated_and_backward_timestamps(tmp_path):
    src = corpus_path(MM_CSV)
    canon = pdrkit.read(src)
    lines = src.read_text().splitlines()
    lines.insert(100, lines[100])  # a repeated row
    lines[200], lines[201] = lines[201], lines[200]  # time goes backwards once
    p = tmp_path / "walk.csv"
    p.write_text("\r\n".join(lines) + "\r\n")
    rec = pdrkit.read(p)
    _same_streams(rec, canon)


def test_matlab_mobile_header_only_csv(tmp_path, capsys):
    p = tmp_path / "a.csv"
    p.write_text("Acceleration_Timestamp,X,Y,Z\n")
    rc, err = _cli(capsys, "info", p)
    assert rc == 2 and "\n" not in err and str(p) in err and "no data rows" in err


def test_matlab_mobile_folder_with_a_header_only_position_reads_the_sensors(tmp_path, capsys, mm_mat):
    # writetimetable of an indoor log's empty Position timetable writes its header alone.
    canon, tables = mm_mat
    folder = _mm_csvs(tables, tmp_path / "sensorlog", ["Acceleration", "AngularVelocity", "MagneticField", "Orientation"])
    (folder / "Position.csv").write_text("Position_Timestamp,latitude,longitude,altitude,speed,course,hacc\n")
    rec = pdrkit.read(folder)
    assert set(rec.streams) == set(canon.streams) and rec.gps is None
    assert _steps(rec) == _steps(canon)
    assert "Position.csv: a header but no data rows, ignored" in rec.metadata["notes"]
    rc, err = _cli(capsys, "run", folder, "--out", tmp_path / "out", "--no-figures")
    assert rc == 0, err


# --------------------------------------------------------------------------- GetSensorData

GSD_LINES = ["ACCE;{t:.3f};{s:.3f};0.1;0.2;9.8;3", "GYRO;{t:.3f};{s:.3f};0.01;0.02;0.03;3",
             "MAGN;{t:.3f};{s:.3f};20.0;-5.0;-40.0;3", "GNSS;{t:.3f};{s:.3f};40.4;-3.7;650;90;5;1.2;8;7"]


def _gsd(kinds, n=200, newline="\n") -> str:
    out = ["% LogFile created by the 'GetSensorData' App for Android.", "% Phone used: Test"]
    for i in range(n):
        for k, fmt in zip(("ACCE", "GYRO", "MAGN", "GNSS"), GSD_LINES):
            if k in kinds and (k != "GNSS" or i % 50 == 0):
                out.append(fmt.format(t=1.0 + 0.02 * i + 0.003, s=1000.0 + 0.02 * i))
    return newline.join(out) + newline


@pytest.mark.parametrize("kinds", [("ACCE",), ("ACCE", "GYRO"), ("ACCE", "MAGN", "GNSS")])
def test_getsensordata_missing_line_types(tmp_path, kinds):
    p = tmp_path / "log file ü.txt"
    p.write_text(_gsd(kinds))
    rec = pdrkit.read(p)
    want = {"ACCE": "accelerometer", "GYRO": "gyroscope", "MAGN": "magnetometer"}
    assert set(rec.streams) == {want[k] for k in kinds if k in want}
    assert (rec.gps is not None) == ("GNSS" in kinds)
    assert len(rec.accelerometer) == 200


def test_getsensordata_crlf_and_truncated_last_line(tmp_path):
    ref = tmp_path / "ref.txt"
    ref.write_text(_gsd(("ACCE", "GYRO")))
    p = tmp_path / "crlf.txt"
    p.write_bytes(_gsd(("ACCE", "GYRO"), newline="\r\n").encode()[:-12])
    a, b = pdrkit.read(ref), pdrkit.read(p)
    assert len(a.accelerometer) == len(b.accelerometer) and len(a.gyroscope) - len(b.gyroscope) == 1
    np.testing.assert_array_equal(a.accelerometer.values, b.accelerometer.values)


# ----------------------------------------------------------------------------------- generic

def test_generic_csv_header_only_is_one_clear_line(tmp_path, capsys):
    p = tmp_path / "walk.csv"
    p.write_text("t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2\n")
    rc, err = _cli(capsys, "run", p, "--out", tmp_path / "out", "--no-figures")
    assert rc == 2 and "\n" not in err and str(p) in err and "no data rows" in err


def test_generic_csv_bom_crlf_partial_line_reads_like_the_clean_file(tmp_path):
    t = np.arange(0, 10, 0.02)
    df = pd.DataFrame({"t_s": t, "acc_x_mps2": 0.3 * np.sin(t), "acc_y_mps2": 0.5 * np.cos(t), "acc_z_mps2": 9.81 + np.sin(3 * t)})
    clean, messy = tmp_path / "clean.csv", tmp_path / "messy.csv"
    df.to_csv(clean, index=False)
    messy.write_bytes(b"\xef\xbb\xbf" + df.to_csv(index=False, lineterminator="\r\n").encode()[:-9])
    a, b = pdrkit.read(clean), pdrkit.read(messy)
    n = len(b.accelerometer)
    assert len(a.accelerometer) - n in (0, 1)
    np.testing.assert_array_equal(a.accelerometer.values[: n - 1], b.accelerometer.values[: n - 1])


def test_a_stream_without_samples_is_left_out_and_said(tmp_path, capsys):
    # A logger with a fixed header on a phone without a gyroscope: the gyroscope cells are all empty.
    t = np.arange(0, 10, 0.02)
    df = pd.DataFrame({"t_s": t, "acc_x_mps2": 0.3 * np.sin(t), "acc_y_mps2": 0.5 * np.cos(t),
                       "acc_z_mps2": 9.81 + np.sin(3 * t), "gyro_x_radps": np.nan, "gyro_y_radps": np.nan,
                       "gyro_z_radps": np.nan})
    p = tmp_path / "walk.csv"
    df.to_csv(p, index=False)
    rec = pdrkit.read(p)
    assert set(rec.streams) == {"accelerometer"}
    assert "gyroscope: no samples; the stream is left out" in rec.metadata["notes"]
    rc = cli_main(["info", str(p)])
    out, err = capsys.readouterr()
    assert rc == 0 and err == "" and "gyroscope: no samples" in out
    rc, err = _cli(capsys, "run", p, "--out", tmp_path / "out", "--no-figures")
    assert rc == 0, err
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert [x["name"] if isinstance(x, dict) else x[0] for x in s["streams"]] == ["accelerometer"]


def test_the_empty_stream_note_keeps_the_readers_own_notes_list():
    """A reader may add notes to its list after build_recording (OxIOD's motion-capture notes):
    the note about an empty stream goes into that list, not a copy that drops them."""
    from pdrkit.recording import build_recording

    notes = ["from the reader"]
    t = np.arange(0.0, 5.0, 0.02)
    rec = build_recording({"accelerometer": (t, np.tile([0.0, 0.0, 9.81], (t.size, 1))),
                           "gyroscope": (np.empty(0), np.empty((0, 3)))}, metadata={"notes": notes})
    notes.append("added after")
    assert rec.metadata["notes"] == ["from the reader", "gyroscope: no samples; the stream is left out", "added after"]


def test_hyperimu_with_a_utf8_bom_reads_like_the_file(tmp_path):
    # A re-save in a Windows editor or Excel puts a BOM before the app's '@' banner lines.
    src = corpus_path("hyperimu/hyperimu-extdata/HIMU-new_with_timestamp.csv")
    p = tmp_path / "himu.csv"
    p.write_bytes(b"\xef\xbb\xbf" + src.read_bytes())
    _same_streams(pdrkit.read(p), pdrkit.read(src))


def test_folder_with_notes_beside_one_recording(tmp_path, mm_mat):
    canon, _ = mm_mat
    folder = tmp_path / "my walk"
    folder.mkdir()
    shutil.copy(corpus_path(MM_MAT), folder / "walk.mat")
    (folder / "walk.mat.truth.json").write_text("{}")
    (folder / "README.md").write_text("a walk\n")
    rec = pdrkit.read(folder)
    _same_streams(rec, canon)


def test_flat_signal_runs_with_zero_steps(tmp_path, capsys):
    t = np.arange(0, 20, 0.02)
    p = tmp_path / "still.csv"
    pd.DataFrame({"t_s": t, "acc_x_mps2": 0.0, "acc_y_mps2": 0.0, "acc_z_mps2": 9.81,
                  "gyro_x_radps": 0.0, "gyro_y_radps": 0.0, "gyro_z_radps": 0.0}).to_csv(p, index=False)
    rc, err = _cli(capsys, "run", p, "--out", tmp_path / "out", "--no-figures")
    assert rc == 0, err
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["steps"] == 0


def test_damaged_variants_name_the_file(tmp_path):
    p = tmp_path / "Accelerometer.csv"
    p.write_text('"Time (s)","Acceleration x (m/s^2)","Acceleration y (m/s^2)","Acceleration z (m/s^2)"\n')
    with pytest.raises(RecordingError, match=re.escape(str(p))):
        pdrkit.read(p)
