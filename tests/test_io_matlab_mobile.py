"""MATLAB Mobile reader on the corpus, and its refusals."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import corpus_path

import pdrkit
from pdrkit.errors import RecordingError


def test_fieldwalk3_streams_and_gps():
    rec = pdrkit.read(corpus_path("seed/fieldwalk3.mat"))
    assert {"accelerometer", "gyroscope", "magnetometer", "orientation"} <= set(rec.streams)
    # Sample counts checked against the timetables' heights (mat-io directly).
    assert len(rec.accelerometer) == 815 and len(rec.magnetometer) == 796
    assert len(rec.gps) == 80
    assert rec.accelerometer.rate_hz == pytest.approx(10.3, abs=0.1)
    assert min(s.t_s[0] for s in rec.streams.values()) == 0.0
    assert np.all(np.diff(rec.accelerometer.t_s) > 0)
    assert np.nanmedian(rec.gps.accuracy_m) == pytest.approx(3.79, abs=0.01)


def test_rate_is_real_not_assumed():
    rec = pdrkit.read(corpus_path("seed/uni47steps_run2.mat"))
    assert rec.accelerometer.rate_hz == pytest.approx(52.6, abs=0.2)


def test_csv_export():
    rec = pdrkit.read(corpus_path("matlab-mobile/tclack88-pedometer/50_hand_slow.csv"))
    n_lines = len(corpus_path("matlab-mobile/tclack88-pedometer/50_hand_slow.csv").read_text().splitlines()) - 1
    assert len(rec.accelerometer) == n_lines
    g = np.linalg.norm(rec.accelerometer.values, axis=1)
    assert 9.0 < np.median(g) < 10.6


def test_no_accelerometer_is_fine():
    rec = pdrkit.read(corpus_path("seed/rotate.mat"))
    assert rec.accelerometer is None and rec.gyroscope is not None


@pytest.mark.parametrize("content,match", [
    (b"", "empty"),
    (b"MATLAB 5.0 MAT-file, truncated" + b"\0" * 50, "truncated|damaged|decode"),
    (b"hello world, not a mat file\n", "not a MATLAB"),
])
def test_bad_mat_files(tmp_path, content, match):
    p = tmp_path / "x.mat"
    p.write_bytes(content)
    with pytest.raises(RecordingError, match=match) as e:
        pdrkit.read(p)
    assert str(p) in str(e.value)


def test_truncated_real_file(tmp_path):
    src = corpus_path("seed/fieldwalk3.mat").read_bytes()
    p = tmp_path / "cut.mat"
    p.write_bytes(src[: len(src) // 3])
    with pytest.raises(RecordingError, match="cut.mat"):
        pdrkit.read(p)
