"""Issue 16: damaged recordings get a clear one-line refusal (exit 2) or a result whose notes say
what was wrong.  The eight internal-error causes of the issue, each rebuilt at test time from a
corpus file, plus the sanity layer's rules on synthetic times with exact answers."""

from __future__ import annotations

import json
import random
import zipfile

import numpy as np
import pytest

import pdrkit
from conftest import corpus_path
from fuzz import SOURCES, _damage_zip_member, make_variant, run_cli, summary_of
from pdrkit import sanity
from pdrkit.bounds import grid_length
from pdrkit.errors import PdrkitError, RecordingError

OXFORD = "oxford-step/validation/user1_hand_1506421989895.csv"
MS_INDOOR = "ms-indoor-2020/site1-F1/5dd9e7aac5b77e0006b1732b.txt"
HCU = "hcu-hamburg/EightExperiment"
HYPERIMU = "hyperimu/hyperimu-extdata/HIMU-new_with_timestamp.csv"
PHYPHOX = "phyphox/tclack88-45steps"
MATLAB_CSV = "matlab-mobile/tclack88-pedometer/50_hand_slow.csv"
GSD = "getsensordata/ipin2023/IPIN2023_T3_TrainingTrial21_repetition02.txt"
SL = "sensorlogger/inhand-28-steps-Ido"


def _run(path, tmp_path):
    """``pdrkit run`` in-process: (exit status, stderr lines, summary dict or None)."""
    out = tmp_path / "out"
    rc, err = run_cli(path, out)
    p = out / "summary.json"
    return rc, [x for x in err.splitlines() if x.strip()], json.loads(p.read_text()) if p.is_file() else None


def _assert_clean_refusal(rc, err, name):
    assert rc == 2, err
    assert len(err) == 1 and name in err[0] and "Traceback" not in err[0], err


def _lines(rel, tmp_path, name=None):
    src = corpus_path(rel)
    dst = tmp_path / (name or src.name)
    text = src.read_text()
    return dst, text.split("\n")


# ---------------------------------------------------------------------------------------------
# The eight causes of internal errors (exit 1) found by the issue


def test_cause1_corrupt_deflate_data_in_a_zip_member_is_named(tmp_path):
    corpus_path(SL)
    v = make_variant("sensorlogger-zip", "zip_bad_member", tmp_path / "in", seed=0)
    rc, err, summary = _run(v.path, tmp_path)
    if rc == 0:  # the member is skipped and the run says so
        assert any("Accelerometer.csv" in n and "damaged member" in n for n in summary["notes"])
    else:
        _assert_clean_refusal(rc, err, "Accelerometer.csv")


@pytest.mark.parametrize("bad", ["+1 year", "1900", "0", "-1e15", "1e308"])
def test_cause2_one_absurd_timestamp_is_dropped_and_noted(tmp_path, bad):
    dst, lines = _lines(OXFORD, tmp_path)
    base = pdrkit.run(pdrkit.read(corpus_path(OXFORD))).step_count
    i = len(lines) // 2
    f = lines[i].split(",")
    t = int(f[0])
    f[0] = {"+1 year": str(t + 365 * 86400 * 10**9), "1900": str(-2208988800 * 10**9), "0": "0",
            "-1e15": "-1e15", "1e308": "1e308"}[bad]
    lines[i] = ",".join(f)
    dst.write_text("\n".join(lines))
    rc, err, summary = _run(dst, tmp_path)
    assert rc == 0 and not err
    assert any(n.startswith("accelerometer: 1 ") for n in summary["notes"]), summary["notes"]
    # One sample of 19,000 dropped: the step count is unchanged (one step of tolerance for a sample
    # at a peak); the duration is the undamaged one.
    assert abs(summary["steps"] - base) <= 1
    assert summary["duration_s"] < 200


def test_cause2_a_1e6_s_gap_keeps_the_larger_part_in_bounded_memory(tmp_path):
    dst, lines = _lines(OXFORD, tmp_path)
    k = int(len(lines) * 0.7)
    for i in range(k, len(lines)):
        if lines[i]:
            f = lines[i].split(",")
            f[0] = str(int(f[0]) + 10**6 * 10**9)
            lines[i] = ",".join(f)
    dst.write_text("\n".join(lines))
    rc, err, summary = _run(dst, tmp_path)
    assert rc == 0 and not err
    assert any("outside the main part" in n for n in summary["notes"]), summary["notes"]
    assert summary["duration_s"] < 200


@pytest.mark.parametrize("rel, bad", [(MS_INDOOR, "inf"), (MS_INDOOR, "-1e300"), (HCU, "inf"), (HCU, "1e300"),
                                      (HYPERIMU, "-inf"), (HYPERIMU, "1e300")])
def test_cause3_clock_origin_from_infinite_or_huge_time(tmp_path, rel, bad):
    src = corpus_path(rel)
    if src.is_dir():
        dst = tmp_path / src.name
        dst.mkdir()
        for p in src.iterdir():
            if p.is_file() and not p.name.endswith(".truth.json"):
                (dst / p.name).write_bytes(p.read_bytes())
        target = dst / "acc.csv"
    else:
        dst = target = tmp_path / src.name
        target.write_bytes(src.read_bytes())
    name = {MS_INDOOR: "ms-indoor-2020", HCU: "hcu-hamburg", HYPERIMU: "hyperimu"}[rel]
    v = SOURCES[name]
    lines = target.read_text().split("\n")
    rows = [i for i, x in enumerate(lines) if x and (v.select is None or x.split(v.sep)[v.select[0]] == v.select[1])
            and x.split(v.sep)[0].lstrip("-").replace(".", "").replace("e", "").replace("+", "").isdigit()]
    f = lines[rows[len(rows) // 2]].split(v.sep)
    f[0] = bad
    lines[rows[len(rows) // 2]] = v.sep.join(f)
    target.write_text("\n".join(lines))
    rc, err, summary = _run(dst, tmp_path)
    assert rc == 0 and not err, err
    assert any(n.startswith("accelerometer: 1 ") for n in summary["notes"]), summary["notes"]


@pytest.mark.parametrize("op", ["meta_time_cut", "meta_time_huge"])
def test_cause4_phyphox_meta_time_cut_or_huge(tmp_path, op):
    corpus_path(PHYPHOX)
    v = make_variant("phyphox", op, tmp_path / "in", seed=0)
    rc, err, summary = _run(v.path, tmp_path)
    assert rc == 0 and not err, err
    assert summary["steps"] > 0


def test_cause5_text_cell_in_a_matlab_mobile_csv_is_dropped_and_counted(tmp_path):
    dst, lines = _lines(MATLAB_CSV, tmp_path)
    for i in (100, 200, 300):
        f = lines[i].split(",")
        f[2] = "abc"
        lines[i] = ",".join(f)
    dst.write_text("\n".join(lines))
    rc, err, summary = _run(dst, tmp_path)
    assert rc == 0 and not err
    assert "accelerometer: 3 out of range" in " ".join(summary["notes"])


def test_cause6_getsensordata_line_with_extra_fields(tmp_path):
    dst, lines = _lines(GSD, tmp_path)
    lines = lines[:6000]
    acce = [i for i, x in enumerate(lines) if x.startswith("ACCE;")]
    for i in acce[100:110]:
        lines[i] += ";1;2;3"
    dst.write_text("\n".join(lines) + "\n")
    rc, err, summary = _run(dst, tmp_path)
    assert rc == 0 and not err, err
    # the extra fields are ignored: every ACCE sample is read
    assert len(pdrkit.read(dst).accelerometer) == len(acce)


def test_cause7_hyperimu_header_without_rows_is_one_line(tmp_path):
    dst, lines = _lines(HYPERIMU, tmp_path)
    head = [x for x in lines if x.startswith("@") or not x.strip() or x.startswith("timestamp")]
    dst.write_text("\n".join(head) + "\n")
    rc, err, _ = _run(dst, tmp_path)
    _assert_clean_refusal(rc, err, dst.name)


def test_cause8_a_400_digit_number_in_an_oxford_csv(tmp_path):
    dst, lines = _lines(OXFORD, tmp_path)
    f = lines[500].split(",")
    f[2] = "9" * 400
    lines[500] = ",".join(f)
    dst.write_text("\n".join(lines))
    rc, err, summary = _run(dst, tmp_path)
    assert rc == 0 and not err
    assert "accelerometer: 1 out of range" in " ".join(summary["notes"])


def test_a_cut_last_line_is_named(tmp_path):
    dst, lines = _lines(OXFORD, tmp_path)
    text = "\n".join(x for x in lines if x)
    dst.write_text(text[:-3])
    rc, err, summary = _run(dst, tmp_path)
    assert rc == 0 and not err
    assert any("cut line" in n and dst.name in n for n in summary["notes"])


def test_unknown_format_message_is_short(tmp_path):
    p = tmp_path / "x.bin"
    p.write_bytes(bytes(range(256)) * 40)
    rc, err, _ = _run(p, tmp_path)
    _assert_clean_refusal(rc, err, p.name)
    assert len(err[0]) - len(str(p)) < 200


# ---------------------------------------------------------------------------------------------
# The sanity rules on synthetic streams with exact answers

DT = 0.01  # s: a 100 Hz stream


def _stream(n=1000):
    t = 1000.0 + DT * np.arange(n)
    v = np.column_stack([np.sin(t), np.cos(t), 9.81 + 0 * t])
    return t, v


def _kinds(c):
    return {a.kind: a for a in c.actions}


def test_undamaged_stream_is_untouched():
    t, v = _stream()
    c = sanity.clean_stream("accelerometer", t, v)
    assert c.actions == () and np.array_equal(c.t, t) and np.array_equal(c.v, v)


def test_clock_jump_back_is_restitched():
    t, v = _stream()
    t2 = t.copy()
    t2[600:] -= 10.0
    c = sanity.clean_stream("accelerometer", t2, v)
    a = _kinds(c)["clock jump back"]
    assert a.count == 1 and np.allclose(c.t, t) and np.array_equal(c.v, v)


def test_frozen_clock_block_is_spread():
    t, v = _stream()
    t2 = t.copy()
    t2[300:350] = t[300]
    c = sanity.clean_stream("accelerometer", t2, v)
    assert _kinds(c)["repeated times"].count == 50
    assert np.allclose(c.t, t) and len(c.t) == len(t)


@pytest.mark.parametrize("t0, gap", [(0.0, 5e-324), (1.0e9, 2.4e-7)])
def test_frozen_clock_run_too_close_to_the_next_time_drops_the_ties(t0, gap):
    # A run of equal times followed by a time a few ulps later cannot be spread: the rounded spread
    # times tie with their neighbours (found by hypothesis in test_fuzz: [0, 0, 0, 5e-324]).
    t = np.r_[np.full(8, t0), t0 + gap]
    v = np.arange(t.size * 3, dtype=float).reshape(-1, 3)
    c = sanity.clean_stream("accelerometer", t, v)
    assert np.all(np.diff(c.t) > 0) and c.t.size < t.size
    removed = sum(a.count for a in c.actions if a.kind in sanity.REMOVING_KINDS)
    assert removed == t.size - c.t.size


def test_infinite_times_inside_finite_ends_go_through_the_full_path():
    # Found by hypothesis in test_fuzz: [0, inf, inf, 0]. The in-order fast path differenced
    # inf - inf (a RuntimeWarning, an error under the suite's warning filter); the full path drops
    # the non-finite times and counts them.
    t = np.array([0.0, np.inf, np.inf, 0.0])
    v = np.arange(12, dtype=float).reshape(4, 3)
    c = sanity.clean_stream("accelerometer", t, v)
    assert np.all(np.isfinite(c.t)) and np.all(np.diff(c.t) > 0)
    assert _kinds(c)["non-finite time"].count == 2
    assert sum(a.count for a in c.actions if a.kind in sanity.REMOVING_KINDS) == t.size - c.t.size


def test_duplicated_block_is_dropped():
    t, v = _stream()
    t2 = np.r_[t[:500], t[400:500], t[500:]]
    v2 = np.r_[v[:500], v[400:500], v[500:]]
    c = sanity.clean_stream("accelerometer", t2, v2)
    assert _kinds(c)["duplicate rows"].count == 100
    assert np.array_equal(c.t, t) and np.array_equal(c.v, v)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -1e300, 1e308, 0.0, 1000.0 + 3.15e7])
def test_single_time_outlier_is_dropped(bad):
    t, v = _stream()
    t2 = t.copy()
    t2[400] = bad
    c = sanity.clean_stream("accelerometer", t2, v)
    assert len(c.t) == len(t) - 1 and np.array_equal(c.t, np.delete(t, 400))
    assert sum(a.count for a in c.actions) == 1


def test_gap_is_reported_and_a_long_one_splits():
    t, v = _stream()
    t2 = t.copy()
    t2[700:] += 30.0
    c = sanity.clean_stream("accelerometer", t2, v)
    g = _kinds(c)["gap"]
    assert g.count == 1 and "30" in g.detail and np.array_equal(c.t, t2)
    t3 = t.copy()
    t3[700:] += 1e6
    c = sanity.clean_stream("accelerometer", t3, v)
    assert _kinds(c)["outside the main part"].count == 300 and np.array_equal(c.t, t[:700])


def test_values_out_of_physical_range_are_dropped_and_counted():
    t, v = _stream()
    v2 = v.copy()
    v2[10, 0] = 1e308
    v2[20, 1] = np.nan
    v2[30, 2] = -5000.0
    c = sanity.clean_stream("accelerometer", t, v2)
    assert _kinds(c)["out of range"].count == 3 and len(c.t) == len(t) - 3


def test_gps_out_of_range_fields():
    g = {"t": np.arange(5.0), "lat_deg": np.array([50.0, 1e308, 50.0, 50.0, 50.0]),
         "lon_deg": np.full(5, 8.0), "alt_m": np.array([100.0, 100.0, -1e308, 100.0, 100.0])}
    out, acts = sanity.clean_gps(g)
    assert len(out["t"]) == 4 and np.isnan(out["alt_m"][1]) and len(acts) == 2


def test_shuffled_rows_are_sorted_not_restitched():
    t, v = _stream()
    order = np.random.default_rng(0).permutation(len(t))
    c = sanity.clean_stream("accelerometer", t[order], v[order])
    assert np.array_equal(c.t, t) and np.array_equal(c.v, v)
    assert set(_kinds(c)) == {"out of order"}


def test_grid_length_is_bounded_by_the_samples():
    assert grid_length(10.0, 100.0, 1001) == 1001
    with pytest.raises(PdrkitError, match="'t_s' spans"):
        grid_length(1e9, 100.0, 1000)
    with pytest.raises(PdrkitError):
        grid_length(float("inf"), 100.0, 1000)


def test_damaged_member_of_a_zip_is_skipped_and_named(tmp_path):
    src = corpus_path(SL)
    z = tmp_path / "rec.zip"
    with zipfile.ZipFile(z, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in sorted(src.iterdir()):
            if p.is_file() and not p.name.endswith(".truth.json"):
                zf.write(p, f"{src.name}/{p.name}")
    member = _damage_zip_member(z, "Gyroscope.csv", random.Random(0))
    rec = pdrkit.read(z)
    assert "gyroscope" not in rec and rec.accelerometer is not None
    assert any(a.kind == "damaged member" and member in a.detail for a in rec.metadata["sanity"])


def test_reader_failure_is_a_recording_error(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2\n" + "\n".join(f"{i*0.01},{'9'*400},0,9.8" for i in range(50)))
    try:
        rec = pdrkit.read(p)
    except RecordingError as e:
        assert str(p) in str(e)
    else:
        assert len(rec.accelerometer or []) == 0 or rec.metadata["sanity"]


def _fixes(n=8):
    t = np.arange(float(n))
    return {"t": t, "lat_deg": 50.0 + 1e-5 * t, "lon_deg": 8.0 + 2e-5 * t, "accuracy_m": np.full(n, 4.0)}


def test_gps_fixes_out_of_order_are_sorted_and_noted():
    g = _fixes()
    order = np.array([0, 1, 5, 2, 3, 4, 6, 7])
    out, acts = sanity.clean_gps({k: v[order] for k, v in g.items()})
    assert all(np.array_equal(out[k], g[k]) for k in g)
    (a,) = acts
    assert a.kind == "out of order" and a.count == 1 and a.t_s == 2.0  # one step back in time
    late = np.r_[np.arange(1, 100), 0]  # one fix written last (a review helper: it said "100 out of order")
    g = {k: v[late] for k, v in _fixes(100).items()}
    out, acts = sanity.clean_gps(g)
    assert [(a.kind, a.count) for a in acts] == [("out of order", 1)] and out["t"][0] == 0.0


def test_gps_repeated_fixes_are_kept_once_and_noted():
    g = _fixes()
    idx = np.repeat(np.arange(8), 2)
    out, acts = sanity.clean_gps({k: v[idx] for k, v in g.items()})
    assert all(np.array_equal(out[k], g[k]) for k in g)
    assert [(a.kind, a.count) for a in acts] == [("duplicate rows", 8)]
    moved = {k: v[idx].copy() for k, v in g.items()}
    moved["lat_deg"][1::2] += 1e-6  # same time, another position: a fix, not a repeat
    out, acts = sanity.clean_gps(moved)
    assert len(out["t"]) == 16 and acts == ()
    # a repeat with another fix of the same time between them (a review helper: it went unnoticed)
    three = {k: np.r_[moved[k][:2], g[k][:1], moved[k][2:]] for k in g}
    out, acts = sanity.clean_gps(three)
    assert len(out["t"]) == 16 and [(a.kind, a.count) for a in acts] == [("duplicate rows", 1)]


def test_gps_fixes_without_a_position_are_dropped_and_noted():
    g = _fixes()
    g["lat_deg"][2] = g["lon_deg"][2] = 0.0  # a receiver's "no fix yet"
    g["lon_deg"][5] = np.nan
    out, acts = sanity.clean_gps(g)
    assert np.array_equal(out["t"], [0, 1, 3, 4, 6, 7])
    assert [(a.kind, a.count, a.t_s) for a in acts] == [("no position", 1, 5.0), ("no position", 1, 2.0)]
    assert "both 0" in acts[1].detail
