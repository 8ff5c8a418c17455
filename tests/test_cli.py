"""The command-line contract: exit codes, one-line errors, the files `run` writes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from conftest import corpus_path

REPO = Path(__file__).resolve().parents[1]


def pdrkit(*args, cwd=None):
    env = dict(os.environ)
    src = str(REPO / "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return subprocess.run([sys.executable, "-m", "pdrkit", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=300)


def test_version_is_fast_and_light():
    t = time.perf_counter()
    r = pdrkit("--version")
    elapsed = time.perf_counter() - t
    assert r.returncode == 0 and r.stdout.startswith("pdrkit ")
    # Not a timing assertion on the product (see benchmarks/); a guard that --version imports nothing heavy:
    code = ("import sys, pdrkit.cli as c; p = c.build_parser(); "
            "print(any(m in sys.modules for m in ('scipy', 'pandas', 'matplotlib')))")
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.stdout.strip() == "False", out.stderr
    assert elapsed < 5


@pytest.mark.parametrize("content,name", [(b"", "empty.mat"), (b"garbage\n", "x.mat"), (b"a,b\n1,2\n", "x.csv")])
def test_bad_input_one_line_exit_2(tmp_path, content, name):
    p = tmp_path / name
    p.write_bytes(content)
    r = pdrkit("run", p, "--out", tmp_path / "out")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and name in r.stderr
    assert "Traceback" not in r.stderr


def test_missing_file_exit_2(tmp_path):
    r = pdrkit("info", tmp_path / "nope.mat")
    assert r.returncode == 2 and "no such file" in r.stderr


def test_run_without_accelerometer_says_what_it_skipped(tmp_path):
    r = pdrkit("run", corpus_path("seed/rotate.mat"), "--out", tmp_path, "--no-figures")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["steps"] == 0 and any(x.startswith("steps:") for x in s["skipped"])
    # The contract's keys are there, with null for what was not computed.
    assert set(s["distance_by_method_m"]) >= {"fixed", "adaptive", "integrated"}
    assert all(v is None for v in s["distance_by_method_m"].values())
    assert s["step_frequency_hz"] is None


def test_run_writes_contract_files(tmp_path):
    r = pdrkit("run", corpus_path("seed/capstonewalk2_22steps.mat"), "--out", tmp_path, "--no-figures")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    for key in ("steps", "distance_m", "distance_by_method_m", "duration_s", "streams", "heading_reference", "skipped"):
        assert key in s
    assert s["steps"] == 22
    assert set(s["distance_by_method_m"]) >= {"fixed", "adaptive", "integrated"}
    steps = pd.read_csv(tmp_path / "steps.csv")
    assert list(steps.columns[:2]) == ["t_s", "length_m"] and len(steps) == 22
    assert steps["length_m"].sum() == pytest.approx(s["distance_m"], rel=1e-4)


def test_calibrate_then_run_with_profile(tmp_path):
    a = corpus_path("seed/capstonewalk_12steps_8.2m.mat")
    b = corpus_path("seed/capstonewalk2_22steps.mat")
    r = pdrkit("calibrate", a, b, "--out", tmp_path / "p.json")
    assert r.returncode == 0, r.stderr
    prof = json.loads((tmp_path / "p.json").read_text())
    assert prof["schema"] == "pdrkit-profile/1" and len(prof["fitted_on"]) == 2
    r = pdrkit("run", corpus_path("seed/uni47steps_run2.mat"), "--out", tmp_path / "o", "--profile", tmp_path / "p.json",
               "--no-figures")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert abs(s["distance_m"] - 37.48) / 37.48 <= 0.05  # the leave-one-out bound


def test_calibrate_with_distance_flag_count_mismatch(tmp_path):
    a = corpus_path("seed/capstonewalk_12steps_8.2m.mat")
    r = pdrkit("calibrate", a, "--distance", "1", "2", "--out", tmp_path / "p.json")
    assert r.returncode == 2 and "one value per recording" in r.stderr


def test_simulate_and_info(tmp_path):
    r = pdrkit("simulate", "--duration", "30", "--rate", "50", "--out", tmp_path, "--seed", "3")
    assert r.returncode == 0, r.stderr
    truth = json.loads((tmp_path / "walk.csv.truth.json").read_text())
    assert truth["steps"] > 20
    r = pdrkit("info", tmp_path / "walk.csv", "--json")
    info = json.loads(r.stdout)
    rates = {s["name"]: s["rate_hz"] for s in info["streams"]}
    assert rates["accelerometer"] == pytest.approx(50.0)


def test_demo(tmp_path):
    r = pdrkit("demo", "--out", tmp_path / "d", "--no-figures")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "d" / "report" / "summary.json").exists()
    assert "Results" in r.stdout


def test_run_without_figures_imports_no_scipy(tmp_path):
    # `import scipy.signal` alone costs about 1.1 s here (a third of the 1 h budget of issue 7); the
    # pipeline's filters and peak finder are pdrkit._dsp, pinned to scipy.signal in test_dsp.py.
    # A guard that no stage brings scipy back (not a timing assertion).
    r = pdrkit("simulate", "--duration", "30", "--out", tmp_path / "sim")
    assert r.returncode == 0, r.stderr
    code = ("import sys; from pdrkit.cli import main; "
            f"main(['run', {str(tmp_path / 'sim' / 'walk.csv')!r}, '--out', {str(tmp_path / 'out')!r}, '--no-figures']); "
            "print(sorted(m for m in sys.modules if m == 'scipy' or m.startswith('scipy.')))")
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("args", [
    ("run", "x.csv", "--out", "o", "--declination", "abc"),
    ("run", "x.csv"),
    ("frobnicate",),
    ("simulate", "--duration", "nan", "--out", "o"),
    ("simulate", "--seed", "-5", "--out", "o"),
    ("calibrate", "x.mat", "--out", "p.json", "--distance", "-3"),
    ("calibrate", "x.mat", "--out", "p.json", "--steps", "0"),
])
def test_usage_errors_are_one_line_exit_2(tmp_path, args):
    r = pdrkit(*args, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr


def test_output_path_that_is_a_file_is_bad_input(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    for args in (("simulate", "--out", f), ("demo", "--out", f, "--no-figures")):
        r = pdrkit(*args)
        assert r.returncode == 2 and str(f) in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_reused_out_folder_holds_only_the_last_runs_files(tmp_path):
    # A walk with GPS writes track.gpx/geojson and per-source tracks; an accelerometer-only recording
    # run into the same folder must not leave them behind (they would belong to the other walk).
    # 90 s: long enough for the magnetometer self-calibration (the simulator's hard iron is not
    # removed on a 40 s walk with one turn, its compass is then unusable and the track relative).
    r = pdrkit("simulate", "--duration", "90", "--out", tmp_path / "sim")
    assert r.returncode == 0, r.stderr
    sim = pd.read_csv(tmp_path / "sim" / "walk.csv")
    acc_only = tmp_path / "acc_only.csv"
    sim[["t_s"] + [c for c in sim.columns if c.startswith("acc_")]].dropna().to_csv(acc_only, index=False)
    out = tmp_path / "out"
    (out).mkdir()
    (out / "mine.txt").write_text("not pdrkit's")
    assert pdrkit("run", tmp_path / "sim" / "walk.csv", "--out", out, "--no-figures").returncode == 0
    assert (out / "track.gpx").exists() and (out / "heading.csv").exists()
    r = pdrkit("run", acc_only, "--out", out, "--no-figures")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt", "steps.csv", "summary.json"]


def test_a_users_files_named_like_outputs_are_not_removed(tmp_path):
    """Only the files an earlier run listed in its summary.json (`outputs`) are removed when a later
    run does not write them; a user's own report.html or track.gpx in the folder was deleted."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.html").write_text("<html>mine</html>")
    (out / "track.gpx").write_text("mine")
    rec = corpus_path("seed/capstonewalk_12steps_8.2m.mat")  # accelerometer only: steps.csv and summary.json
    assert pdrkit("run", rec, "--out", out, "--no-figures").returncode == 0
    assert (out / "report.html").read_text() == "<html>mine</html>" and (out / "track.gpx").read_text() == "mine"
    assert json.loads((out / "summary.json").read_text())["outputs"] == ["steps.csv", "summary.json"]


def test_a_report_rebuilt_into_a_run_folder_is_listed_with_its_outputs(tmp_path):
    """`pdrkit report DIR` writes report.html into a run's folder after the run: it is added to the
    summary's `outputs`, so a later run of another recording into the folder removes it (it would
    be the first recording's report beside the second's files)."""
    out = tmp_path / "out"
    assert pdrkit("run", corpus_path("sensorlogger/inhand-20-steps-Zyf"), "--out", out, "--no-report").returncode == 0
    assert not (out / "report.html").exists()
    assert pdrkit("report", out).returncode == 0
    assert "report.html" in json.loads((out / "summary.json").read_text())["outputs"]
    assert pdrkit("run", corpus_path("seed/capstonewalk_12steps_8.2m.mat"), "--out", out, "--no-figures").returncode == 0
    assert not (out / "report.html").exists()


def test_an_empty_out_is_refused(tmp_path):
    r = pdrkit("run", corpus_path("seed/capstonewalk_12steps_8.2m.mat"), "--out", "", cwd=tmp_path)
    assert r.returncode == 2 and "--out" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("args, named", [
    (("report", ""), "OUT_DIR"),  # wrote the report of the current folder
    (("batch", "", "--out", "o"), "CORPUS_DIR"),  # searched the current folder for recordings
    (("run", "REC", "--out", "o", "--profile", ""), "--profile"),  # ran on the default profile
    (("run", "REC", "--out", "o", "--mag-calibration", ""), "--mag-calibration"),  # ran without it
    (("calibrate", "REC", "", "--out", "p.json"), "RECORDING"),
])
def test_an_empty_path_argument_is_refused(tmp_path, args, named):
    rec = str(corpus_path("seed/capstonewalk_12steps_8.2m.mat"))
    r = pdrkit(*(rec if a == "REC" else a for a in args), cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == f"pdrkit {args[0]}: error: {named}: an empty path (give a folder or file name)"
    assert not list(tmp_path.iterdir())


def test_a_closed_stdout_is_not_an_internal_error(tmp_path):
    """`pdrkit info REC | head -1`: the reader goes away; quiet, with SIGPIPE's status (141), not
    "internal error" and 1."""
    with subprocess.Popen([sys.executable, "-m", "pdrkit", "info", str(corpus_path("sensorlogger/inhand-20-steps-Zyf"))],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE) as p:
        p.stdout.close()  # before it writes
        err = p.stderr.read().decode()
        rc = p.wait(60)
    assert rc == 141 and err == "", err


def test_calibrate_with_a_distance_counts_linear_acceleration_steps(tmp_path):
    """A linear-acceleration-only phyphox walk: `run` and `calibrate --gps` count its steps, and so
    does `calibrate --distance` (it said "no accelerometer stream, cannot count steps")."""
    out = tmp_path / "p.json"
    r = pdrkit("calibrate", corpus_path("phyphox/sannatikk-walk"), "--distance", "405", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "544 steps" in r.stdout and json.loads(out.read_text())["weinberg_k"] > 0


def test_a_bad_magnetometer_calibration_file_is_named(tmp_path):
    bad = tmp_path / "cal.json"
    bad.write_text('{"foo": 1}')
    rec = corpus_path("sensorlogger/inhand-20-steps-Zyf")
    r = pdrkit("run", rec, "--out", tmp_path / "o", "--no-figures", "--mag-calibration", bad)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert str(bad) in r.stderr and str(rec) not in r.stderr


def test_calibrate_creates_the_profile_folder(tmp_path):
    out = tmp_path / "new" / "dir" / "p.json"
    r = pdrkit("calibrate", corpus_path("seed/capstonewalk_12steps_8.2m.mat"), "--out", out)
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["weinberg_k"] > 0


def test_a_southern_location_as_the_readme_writes_it(tmp_path):
    # `--location -37.8,144.96` (the README's LAT,LON form) was taken by argparse for an option:
    # "expected one argument", exit 2, for every southern-hemisphere user (found by a geo audit helper).
    rec = corpus_path("seed/fieldwalk3.mat")
    r = pdrkit("run", rec, "--out", tmp_path / "a", "--no-figures", "--no-report", "--location", "-37.8,144.96")
    assert r.returncode == 0, r.stderr
    r2 = pdrkit("run", rec, "--out", tmp_path / "b", "--no-figures", "--no-report", "--location=-37.8,144.96")
    assert r2.returncode == 0, r2.stderr
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in "ab")
    assert a["declination_deg"] == b["declination_deg"] is not None
