"""What the contract promises at the edges of the outputs (found by a conformance review).

* every heading printed in ``heading.csv`` and ``steps.csv`` is in [0, 360): one that rounds to 360 at
  the printed 4 decimals is written 0;
* ``summary.json`` notes every data problem the reader found: rows a generic CSV drops, tables left out
  for their units, clocks shifted.
"""

from __future__ import annotations

import json
import math
import types

import numpy as np
import pytest

import pdrkit
from pdrkit import simulate as sim
from pdrkit.cli import main as cli_main
from pdrkit.outputs import _printed_below_360, write_heading_csv


def test_a_heading_that_rounds_to_360_is_printed_as_0(tmp_path):
    deg = np.array([359.99996, 359.9999999, 359.99995, 359.99994, 0.00004, 180.0, -1e-9])
    h = types.SimpleNamespace(t_s=np.arange(deg.size, dtype=float), fused_rad=np.radians(deg),
                              magnetometer_rad=np.radians(deg[::-1]), gyroscope_rad=None, orientation_rad=None)
    path = write_heading_csv(h, tmp_path / "heading.csv")
    rows = path.read_text().splitlines()
    assert rows[0] == "t_s,fused_deg,magnetometer_deg"
    cells = [c for r in rows[1:] for c in r.split(",")[1:]]
    assert all(0.0 <= float(c) < 360.0 and not c.startswith("-") for c in cells), cells
    fused = [r.split(",")[1] for r in rows[1:]]
    assert fused == ["0.0000", "0.0000", "0.0000", "359.9999", "0.0000", "180.0000", "0.0000"]


@pytest.mark.parametrize("decimals", [1, 4, 6])
def test_printed_headings_stay_below_360_at_any_precision(decimals):
    x = np.nextafter(360.0, 0.0) - np.linspace(0.0, 2 * 10.0 ** -decimals, 2001)
    printed = [float(f"{v:.{decimals}f}") for v in _printed_below_360(x.copy(), decimals)]
    assert max(printed) < 360.0
    kept = x < 360.0 - 10.0 ** -decimals  # a full last digit below 360: printed as it was
    assert np.array_equal(_printed_below_360(x.copy(), decimals)[kept], x[kept])


def _generic_walk(tmp_path):
    walk = sim.simulate_walk(sim.WalkSettings(duration_s=30.0, rate_hz=50.0), seed=4)
    return sim.write_simulation(walk, tmp_path / "walk")


def test_a_generic_csv_notes_the_rows_it_drops(tmp_path):
    path = _generic_walk(tmp_path)
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    ax, gx = header.index("acc_x_mps2"), header.index("gyro_z_radps")
    damaged = 0
    for i in range(5, len(lines), 97):
        cells = lines[i].split(",")
        if cells[ax] == "":  # a GPS row: its sensor cells are empty by design
            continue
        cells[ax] = ["inf", "abc", ""][damaged % 3]  # infinite, unparsable, missing beside values
        lines[i] = ",".join(cells)
        damaged += 1
    path.write_text("\n".join(lines) + "\n")
    rec = pdrkit.read(path)
    notes = rec.metadata["notes"]
    assert f"accelerometer: {damaged} row(s) dropped" in " ".join(notes), notes
    assert not any(n.startswith(("gyroscope", "magnetometer", "orientation")) for n in notes), notes
    assert gx  # the GPS rows' empty sensor cells are not counted: no note for the other streams
    rc = cli_main(["run", str(path), "--out", str(tmp_path / "out"), "--no-figures"])
    assert rc == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert any(n.startswith(f"accelerometer: {damaged} row(s) dropped") for n in s["notes"]), s["notes"]


def test_a_clean_generic_csv_has_no_reader_note(tmp_path):
    rec = pdrkit.read(_generic_walk(tmp_path))
    assert "notes" not in rec.metadata


def test_reader_notes_reach_summary_json(tmp_path):
    """A phyphox export with only linear acceleration: the reader's note is in the run's notes."""
    folder = tmp_path / "export"
    folder.mkdir()
    (folder / "meta").mkdir()
    t = [i * 0.01 for i in range(400)]
    rows = [f"{x!r},{0.3 * math.sin(2 * math.pi * 1.8 * x)!r},0.1,{math.sin(2 * math.pi * 1.8 * x)!r}" for x in t]
    head = '"Time (s)","Linear Acceleration x (m/s^2)","Linear Acceleration y (m/s^2)","Linear Acceleration z (m/s^2)"'
    (folder / "Linear Accelerometer.csv").write_text(head + "\n" + "\n".join(rows) + "\n")
    rec = pdrkit.read(folder)
    assert any("only linear acceleration" in n for n in rec.metadata["notes"])
    rc = cli_main(["run", str(folder), "--out", str(tmp_path / "out"), "--no-figures"])
    assert rc == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert any("only linear acceleration" in n for n in s["notes"]), s["notes"]


def test_the_integrated_distance_is_noted_when_it_drifts_off():
    from pdrkit.pipeline import INTEGRATED_DRIFT_FACTOR, _integrated_drift_note

    assert INTEGRATED_DRIFT_FACTOR == 2.0
    assert _integrated_drift_note(200.0, 100.0) is None and _integrated_drift_note(50.0, 100.0) is None
    assert "214 times" in _integrated_drift_note(24658.0, 115.06)
    assert "0.45 times" in _integrated_drift_note(45.0, 100.0)
    assert _integrated_drift_note(float("nan"), 10.0) is None
    # No steps: README promises the note, and a still phone's 146 m had none (a docs audit helper).
    assert "146 m with no steps counted" in _integrated_drift_note(146.4, 0.0)
    assert _integrated_drift_note(0.5, 0.0) is None  # under a metre: nothing to say


def test_a_run_notes_its_integrated_distance_exactly_when_it_is_off(tmp_path):
    path = _generic_walk(tmp_path)
    rc = cli_main(["run", str(path), "--out", str(tmp_path / "out"), "--no-figures"])
    assert rc == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    by = s["distance_by_method_m"]
    ratio = by["integrated"] / by[s["distance_method"]]
    noted = any(n.startswith("integrated distance:") for n in s["notes"])
    assert noted == (not 0.5 <= ratio <= 2.0), (ratio, s["notes"])


def test_evaluate_and_batch_on_a_file_say_it_is_not_a_folder(tmp_path, capsys):
    f = tmp_path / "walk.csv"
    f.write_text("t_s,acc_x,acc_y,acc_z\n0,0,0,9.8\n")
    for cmd in ("evaluate", "batch"):
        rc = cli_main([cmd, str(f), "--out", str(tmp_path / cmd)])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and str(f) in err and "not a corpus folder" in err, err


def test_random_bytes_are_named_binary_with_their_bytes_escaped(tmp_path, capsys):
    f = tmp_path / "bad.zip"
    f.write_bytes(bytes([0x7B, 0x27, 0xC1, 0xE0, 0x2B, 0x7F, 0xAD, 0x4A, 0x01]) + bytes(range(200, 256)))
    rc = cli_main(["info", str(f)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "binary file starting b" in err and "\\x" in err, err
    assert all(ch.isprintable() for ch in err.rstrip("\n")), err


def test_gps_without_a_heading_says_why_there_are_no_exports(tmp_path):
    import pandas as pd

    path = _generic_walk(tmp_path)
    df = pd.read_csv(path)
    keep = [c for c in df.columns if not c.startswith(("gyro_", "mag_", "azimuth", "pitch", "roll"))]
    df[keep].to_csv(path, index=False)
    rc = cli_main(["run", str(path), "--out", str(tmp_path / "out"), "--no-figures"])
    assert rc == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["gps_fixes"] > 0 and "track: no heading" in s["skipped"]
    assert any(x.startswith("gps comparison and geo-referenced exports: no track (no heading)") and
               f"{s['gps_fixes']} GPS fixes" in x for x in s["skipped"]), s["skipped"]
    assert not (tmp_path / "out" / "track.geojson").exists()


def test_a_run_says_it_left_out_the_part_beyond_a_long_gap(tmp_path):
    import pandas as pd

    path = _generic_walk(tmp_path)
    df = pd.read_csv(path)
    late = df["t_s"] > 20.0  # the last 10 s of 30, 600 s later: the first 20 s are the main part
    df.loc[late, "t_s"] += 600.0
    df.to_csv(path, index=False)
    n_late = int((late & df["acc_x_mps2"].notna()).sum())
    rc = cli_main(["run", str(path), "--out", str(tmp_path / "out"), "--no-figures"])
    assert rc == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert f"accelerometer: {n_late} samples beyond a long gap not used" in " ".join(s["skipped"]), s["skipped"]
    assert s["duration_s"] < 21.0


def test_report_on_a_file_says_it_is_not_a_run_folder(tmp_path, capsys):
    f = tmp_path / "walk.csv"
    f.write_text("t_s\n")
    rc = cli_main(["report", str(f)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "a file, not a run's output folder" in err, err


def test_a_run_without_the_step_signals_has_the_same_numbers(tmp_path):
    """`pdrkit run --no-figures` drops the step detector's resampled signals once the step lengths
    are computed (82 MiB at ten hours): the result's numbers and files are the same; figures from
    such a result are refused with the reason."""
    from pdrkit.errors import PdrkitError
    from pdrkit.outputs import write_outputs
    from pdrkit.pipeline import run
    from pdrkit.simulate import simulate_walk, write_simulation

    rec = pdrkit.read(write_simulation(simulate_walk(duration_s=120.0, rate_hz=50.0, seed=4), tmp_path / "w"))
    full, lean = run(rec), run(rec, keep_step_signals=False)
    assert full.steps.signal_t_s.size > 1000 and lean.steps.signal_t_s.size == 0 == lean.steps.raw_mps2.size
    a, b = full.summary(), lean.summary()
    a.pop("timings_s"), b.pop("timings_s")
    assert a == b
    for name in ("a", "b"):
        write_outputs(full if name == "a" else lean, tmp_path / name, figures=False)
    for f in ("steps.csv", "heading.csv", "track.csv"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    with pytest.raises(PdrkitError, match="keep_step_signals"):
        write_outputs(lean, tmp_path / "c", figures=True)


def test_summary_json_origin_keeps_track_csv_precision(tmp_path):
    # The origin converts every local track back to degrees; rounded to summary.json's usual 6
    # decimals (1e-6 deg, up to 11 cm) it no longer reproduced track.csv's 8 (about 1 mm).
    path = _generic_walk(tmp_path)
    rec = pdrkit.read(path)
    g = rec.gps
    g.lat_deg[:] += 1.234e-7  # the simulator writes 6 decimals; a receiver gives more
    g.lon_deg[:] += 5.678e-7
    res = pdrkit.pipeline.run(rec)
    pdrkit.outputs.write_outputs(res, tmp_path / "out", figures=False)
    origin = json.loads((tmp_path / "out" / "summary.json").read_text())["origin"]
    for key in ("lat_deg", "lon_deg"):
        assert origin[key] == round(res.origin[key], 8) and origin[key] != round(res.origin[key], 6)
