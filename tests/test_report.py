"""The HTML report, the data gaps, and the PNG fixes of issue 13 (coarse fixes, reference positions,
the pedometer figure of a 0-step run).  The real-browser checks are in test_report_browser.py."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import pdrkit
from pdrkit.cli import main as cli
from pdrkit.gaps import DataGap, GapSettings, stream_gaps
from pdrkit.outputs import write_outputs
from pdrkit.plots.limits import coarse_fixes, view_limits
from pdrkit.recording import build_recording
from pdrkit.report import load_run, write_report

from conftest import corpus_path

IPIN04 = "getsensordata/ipin2023/IPIN2023_T3_TrainingTrial04_repetition01.txt"
WALK47 = "seed/uni47steps_run2.mat"  # 52 Hz, 35 s
TIME_ATOL_S = 1e-9  # gap bounds are sample times, copied exactly


def _rec(**streams):
    return build_recording(dict(streams), source="synthetic")


class TestStreamGaps:
    def test_hole_inside_a_stream_exact_bounds(self):
        # 50 Hz for 2.6 s, nothing for 11.3 s, 50 Hz again for 1 s (the MATLAB Mobile walk).
        t = np.r_[np.arange(0, 2.6, 0.02), 2.6 + 11.3 + np.arange(0, 1.0, 0.02)]
        rec = _rec(accelerometer=(t, np.zeros((t.size, 3))))
        gaps = stream_gaps(rec)
        assert len(gaps) == 1
        g = gaps[0]
        i = int(np.flatnonzero(np.diff(rec.accelerometer.t_s) > 1.0)[0])
        assert g.stream == "accelerometer"
        assert g.start_s == pytest.approx(rec.accelerometer.t_s[i], abs=TIME_ATOL_S)
        assert g.end_s == pytest.approx(rec.accelerometer.t_s[i + 1], abs=TIME_ATOL_S)
        assert g.duration_s == pytest.approx(11.3 + 0.02, abs=1e-6)
        assert "no samples for 11.3 s" in g.reason

    def test_late_start_and_early_stop_against_the_other_streams(self):
        t = np.arange(2000) * 0.01
        tg = t[300:1500]  # 3.00 s to 14.99 s
        rec = _rec(accelerometer=(t, np.zeros((t.size, 3))), gyroscope=(tg, np.zeros((tg.size, 3))))
        gaps = [g for g in stream_gaps(rec) if g.stream == "gyroscope"]
        assert [round(g.duration_s, 2) for g in gaps] == [3.0, 5.0]
        assert "starts" in gaps[0].reason and "stops" in gaps[1].reason

    def test_jitter_is_not_a_gap(self):
        rng = np.random.default_rng(1)
        t = np.cumsum(rng.uniform(0.005, 0.03, 4000))  # 3x jitter about 17 ms
        rec = _rec(accelerometer=(t, np.zeros((t.size, 3))))
        assert stream_gaps(rec) == []

    def test_settings_name_the_parameter(self):
        with pytest.raises(pdrkit.errors.PdrkitError, match="min_gap_s"):
            GapSettings(min_gap_s=0)

    def test_as_tuple(self):
        assert DataGap(1.0, 2.0, "gyroscope", "why").as_tuple() == (1.0, 2.0, "why")


class TestCoarseFixes:
    def test_rule(self):
        walk = np.array([[0.0, 0.0], [30.0, 40.0]])  # 50 m extent
        acc = np.array([5, 5, 6, 40, 80, 750, np.nan])  # limit max(3 x median 23 m, 50 m) = 69 m
        assert coarse_fixes(acc, walk).tolist() == [False, False, False, False, True, True, False]

    def test_all_poor_fixes_are_kept(self):
        acc = np.full(10, 80.0)  # a walk of 5 m with 80 m fixes: none is coarse relative to the others
        assert not coarse_fixes(acc, np.array([[0, 0], [3, 4]])).any()

    def test_view_limits(self):
        (x0, x1), (y0, y1) = view_limits([np.array([[0.0, 0.0], [10.0, 20.0]]), None], margin=0.1)
        assert (x0, x1, y0, y1) == (-1.0, 11.0, -2.0, 22.0)
        assert view_limits([np.full((2, 2), np.nan)]) is None


@pytest.fixture(scope="module")
def ipin04_run(tmp_path_factory):
    rec = pdrkit.read(corpus_path(IPIN04))
    res = pdrkit.run(rec)
    out = tmp_path_factory.mktemp("ipin04")
    write_outputs(res, out, figures=False)
    write_report(res, out)
    return res, out


def test_coarse_fix_paths_png_view(ipin04_run, tmp_path, monkeypatch):
    """IPIN 2023 Trial04 has seven network fixes of about 750 m accuracy beside a 60 m walk: the view
    must follow the walk (within the 5 m fixes around it), not the 2.5 km the circles span."""
    from pdrkit.plots import figures_for, paths

    res, _ = ipin04_run
    acc = res.recording.gps.accuracy_m
    assert int(np.sum(acc > 700)) == 7
    figs = []
    real_save = paths.save
    monkeypatch.setattr(paths, "save", lambda fig, path: (figs.append(fig), real_save(fig, path))[1])
    written = figures_for(res, tmp_path)
    assert tmp_path / "paths.png" in written
    ax = figs[-1].axes[0]
    figs[-1].canvas.draw()
    span = max(np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()))
    assert span < 200.0, span  # was about 2500 m
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("7 coarse" in s for s in labels), labels
    assert any(s.startswith("landmarks (as is") for s in labels), labels  # the POSI landmarks are drawn


def test_reference_positions_errors(ipin04_run):
    res, out = ipin04_run
    data = json.loads((out / "report_data.json").read_text())
    refs = data["references"]
    lm = res.recording.reference["landmarks"]
    assert len(refs["t_s"]) == len(lm)
    assert refs["frame"] == "as is"  # lat/lon landmarks, track geo-referenced at the first fix, true heading
    track = res.tracks["fused"]
    e, n = np.array(refs["east_m"]), np.array(refs["north_m"])
    err = np.hypot(*(track.position_at(np.array(refs["t_s"])) - np.column_stack([e, n])).T)
    np.testing.assert_allclose(refs["error_m"], err, atol=0.01)  # 2-decimal rounding in the file
    assert sum(data["gps"]["coarse"]) == 7
    # As is, the track starts at the first GPS fix (indoors, metres off); beside it, the errors of the
    # track started at the first landmark, which is how `pdrkit evaluate` scores a loop.
    shifted = np.column_stack([e, n]) - np.array([e[0], n[0]]) + track.position_at(np.array(refs["t_s"][:1]))[0]
    anchored = np.hypot(*(track.position_at(np.array(refs["t_s"])) - shifted).T)
    np.testing.assert_allclose(refs["anchored_error_m"], anchored, atol=0.02)
    assert refs["anchored_error_m"][0] == pytest.approx(0.0, abs=0.01) and refs["error_m"][0] > 1.0
    html = (out / "report.html").read_text()
    assert f"{np.median(anchored):.1f} m with the track started at the first of them" in html


def test_zero_step_run_has_its_pedometer_figure_and_the_gap(tmp_path):
    """A walk whose accelerometer has 2.6 s of data, an 11.3 s hole, and 1 s more (made from the seed's
    47-step walk at 52 Hz): no step can be counted, and pedometer.png (with the hole shaded) is still written."""
    rec = pdrkit.read(corpus_path(WALK47))
    acc = rec.accelerometer
    keep = (acc.t_s < 2.6) | ((acc.t_s > 13.9) & (acc.t_s < 14.9))
    cols = {"t_s": acc.t_s[keep]}
    for i, ax in enumerate("xyz"):
        cols[f"acc_{ax}_mps2"] = acc.values[keep, i]
    src = tmp_path / "holey.csv"
    pd.DataFrame(cols).to_csv(src, index=False, float_format="%.6f")
    out = tmp_path / "out"
    assert cli(["run", str(src), "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["steps"] == 0
    assert (out / "pedometer.png").stat().st_size > 10_000
    data = json.loads((out / "report_data.json").read_text())
    [gap] = [g for g in data["gaps"] if g[2].startswith("accelerometer")]
    assert gap[0] < 2.6 and gap[1] > 13.9 and "no samples for 11.3 s" in gap[2]
    html = (out / "report.html").read_text()
    assert "no samples for 11.3 s" in html  # in the gaps table, and the shaded span's hover


def test_report_rebuilt_from_files(ipin04_run, tmp_path, capsys):
    _, out = ipin04_run
    html = (out / "report.html").read_text()
    assert len(html) > 500_000  # Bokeh's JavaScript is inlined
    assert "<script src=" not in html and "cdn.bokeh.org" not in html  # nothing fetched to draw
    files = load_run(out)
    assert list(files.tracks) == ["fused", "gyroscope", "magnetometer", "orientation"]
    p = tmp_path / "again.html"
    assert cli(["report", str(out), "--out", str(p)]) == 0
    again = p.read_text()
    for needle in ("track_fused", "IPIN2023_T3_TrainingTrial04_repetition01.txt", "compass not used: turning fast",
                   "landmarks (as is)"):
        assert needle in html and needle in again


def test_report_of_a_folder_that_is_no_run(tmp_path, capsys):
    assert cli(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no summary.json" in err[0] and str(tmp_path) in err[0]


def test_no_report_and_no_figures(tmp_path):
    rec = tmp_path / "walk"
    assert cli(["simulate", "--duration", "30", "--rate", "50", "--out", str(rec)]) == 0
    csv = next(rec.glob("*.csv"))
    assert cli(["run", str(csv), "--out", str(tmp_path / "a"), "--no-report"]) == 0
    assert not (tmp_path / "a" / "report.html").exists() and (tmp_path / "a" / "paths.png").exists()
    # --no-figures skips the report too, and never imports Bokeh (no cost on the --no-figures path).
    code = ("import sys; from pdrkit.cli import main; "
            f"rc = main(['run', {str(csv)!r}, '--out', {str(tmp_path / 'b')!r}, '--no-figures']); "
            "print(rc, 'bokeh' in sys.modules, 'pdrkit.report' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip().splitlines()[-1] == "0 False False"
    assert not (tmp_path / "b" / "report.html").exists()
    # A later full run into the same folder writes both; a --no-report run removes the stale ones.
    assert cli(["run", str(csv), "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "b" / "report.html").exists() and (tmp_path / "b" / "report_data.json").exists()
    assert cli(["run", str(csv), "--out", str(tmp_path / "b"), "--no-report"]) == 0
    assert not (tmp_path / "b" / "report.html").exists()


def test_summary_html_links_reports(tmp_path):
    from pdrkit.report import write_summary_html
    from pdrkit.report.summary import report_dir_for

    df = pd.DataFrame([{"path": "a/x.mat", "status": "ok", "steps_est": 12, "steps_true": 12},
                       {"path": "b/y.txt", "status": "error", "steps_est": None, "steps_true": 20}])
    d = report_dir_for(tmp_path, "a/x.mat")
    d.mkdir(parents=True)
    (d / "report.html").write_text("<html></html>")
    html = write_summary_html(df, tmp_path, command="pdrkit evaluate c --out o").read_text()
    assert html.count("<tr>") == 3
    assert '<a href="reports/a/x.mat/report.html">report</a>' in html
    assert "1 of 2 recordings evaluated; 1 with a report" in html
    # An evaluation that did not write that report (an earlier one with --reports did) does not link it:
    # its numbers may be another profile's.
    html = write_summary_html(df, tmp_path, command="pdrkit evaluate c --out o", reports=set()).read_text()
    assert "reports/a/x.mat" not in html and "0 with a report" in html


def test_tyrex_motion_capture_is_a_reference_with_errors():
    """The Tyrex recordings' Qualisys trajectory (beside the folder) is kept once a second as the
    recording's reference and scored against the track (the report draws it)."""
    from pdrkit.references import reference_positions

    rec = pdrkit.read(corpus_path("tyrex/android/Thibaud_Nexus5_NoDist_Texting"))
    mocap = rec.reference["mocap"]
    assert list(mocap.columns) == ["t_s", "x_m", "y_m"]
    assert 0.9 <= float(np.median(np.diff(mocap["t_s"]))) <= 1.1
    res = pdrkit.run(rec)
    refs = reference_positions(rec, res.tracks["fused"], origin=res.origin, heading_reference=res.heading.reference)
    assert refs.label == "mocap" and refs.frame == "aligned"
    # the texting walk circles a 4 m room: the aligned track stays within a metre or so of the capture
    assert float(np.median(refs.error_m)) < 1.5


def _simulated(tmp_path, keep, *, gps=True):
    """A 60 s simulated walk with only the streams in ``keep`` (and its GPS fixes when ``gps``)."""
    from pdrkit import simulate as sim

    rec = pdrkit.read(sim.write_simulation(sim.simulate_walk(sim.WalkSettings(duration_s=60.0, rate_hz=50.0)),
                                           tmp_path / "walk"))
    g = rec.gps
    fixes = dict(t=g.t_s, lat_deg=g.lat_deg, lon_deg=g.lon_deg, alt_m=g.alt_m, accuracy_m=g.accuracy_m)
    return build_recording({n: (rec.streams[n].t_s, rec.streams[n].values) for n in keep},
                           gps=fixes if gps else None, source="synthetic", metadata={"orientation_reference": "magnetic"})


def _report(res, out):
    write_outputs(res, out)
    return (out / "report.html").read_text(), json.loads((out / "report_data.json").read_text())


def test_report_without_a_heading_draws_the_gps_and_says_why_there_is_no_track(tmp_path):
    # Before, the page said "not geo-referenced (no GPS)" for a walk with GPS, and drew no fix.
    res = pdrkit.run(_simulated(tmp_path, ["accelerometer"]))
    assert res.heading is None and res.steps.count > 50 and not res.tracks
    html, data = _report(res, tmp_path / "out")
    assert "No track: no heading (the recording has neither a gyroscope nor a magnetometer). The GPS fixes" in html
    assert "no GPS" not in html
    assert len(data["gps"]["t_s"]) == len(res.recording.gps) and "GPS fixes, local east/north (m): no track" in html


def test_report_of_a_relative_heading_does_not_call_its_axes_east_and_north(tmp_path):
    res = pdrkit.run(_simulated(tmp_path, ["accelerometer", "gyroscope"], gps=False))
    assert res.heading.reference == "relative"
    html, _ = _report(res, tmp_path / "out")
    assert "The heading is relative to the start (no north from a compass)" in html
    assert "along the start direction (m)" in html and "not geo-referenced" not in html
    res = pdrkit.run(_simulated(tmp_path, ["accelerometer", "gyroscope", "magnetometer"], gps=False))
    assert res.heading.reference in ("true", "magnetic")
    html, _ = _report(res, tmp_path / "north")
    assert "not geo-referenced (no GPS)" in html and "along the start direction" not in html


def test_report_distance_panel_shows_the_reported_distance(tmp_path):
    # A GPS-calibrated run reports other lengths than every estimator's own: before, the panel showed
    # only those (fieldwalk3: weinberg 126.2 m beside a reported 121.1 m).
    res = pdrkit.run(pdrkit.read(corpus_path("seed/fieldwalk3.mat")))
    assert res.distance_source == "gps-calibrated"
    html, _ = _report(res, tmp_path / "out")
    assert f"reported (gps-calibrated): {res.summary()['distance_m']:.1f} m" in html and "distance_reported" in html
    res = pdrkit.run(pdrkit.read(corpus_path(WALK47)))
    assert res.distance_source == "default"
    html, _ = _report(res, tmp_path / "default")
    assert "distance_reported" not in html  # the same lengths as weinberg's: not drawn twice
