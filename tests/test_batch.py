"""``pdrkit batch``: the results table, resume, bad input, and a real Dask cluster on loopback.

The folder used is a few short simulated walks (exact truth) plus small corpus recordings linked in
(a MATLAB Mobile file with a truth sidecar, a Sensor Logger folder, and the same file without its
sidecar), plus one damaged file.  The cluster test starts a real ``dask scheduler`` and two
``dask worker`` processes on 127.0.0.1 with free ports, and kills them at the end whatever happens.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import corpus_path
from pdrkit import batch, evaluation
from pdrkit.cli import main
from pdrkit.simulate import simulate_walk, write_simulation

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

SEED = "seed/capstonewalk_12steps_8.2m.mat"
SENSORLOGGER = "sensorlogger/inhand-28-steps-Ido"
#: Columns that measure time taken, not results: left out when two runs are compared.
TIMING_COLUMNS = ["elapsed_s"]
#: summary.json writes floats to 6 decimals; the table keeps the full value.
JSON_ROUNDING_M = 0.5e-6
#: Bounded waits (s): the cluster starting, one batch through it.
CLUSTER_START_S, BATCH_S = 60, 120


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.symlink_to(src)


def make_corpus(root: Path, n_sim: int = 4, *, duration_s: float = 30.0) -> Path:
    """Simulated walks, corpus recordings linked in (never copied), a damaged file."""
    for k in range(n_sim):
        write_simulation(simulate_walk(duration_s=duration_s, rate_hz=50.0, seed=k), root / f"sim/walk{k}")
    for rel in (SEED, SENSORLOGGER):
        src = corpus_path(rel)
        _link(src, root / rel)
        _link(src.with_name(src.name + ".truth.json"), root / (rel + ".truth.json"))
    _link(corpus_path(SEED), root / "notruth" / "walk.mat")
    (root / "broken").mkdir()
    (root / "broken" / "damaged.mat").write_bytes(b"not a mat file at all\n")
    return root


def _table(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "results.parquet").drop(columns=TIMING_COLUMNS)


def _output_files(out: Path) -> dict:
    """Every run file below ``out`` (summary.json without its timings), by relative path."""
    files = {}
    for p in sorted(out.rglob("*")):
        if p.is_file() and p.parent != out and p.name != batch.STATE_NAME:
            if p.name == "summary.json":
                d = json.loads(p.read_text())
                d.pop("timings_s", None)
                files[p.relative_to(out).as_posix()] = json.dumps(d, sort_keys=True)
            else:
                files[p.relative_to(out).as_posix()] = p.read_bytes()
    return files


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return make_corpus(tmp_path_factory.mktemp("corpus"))


@pytest.fixture(scope="module")
def local_run(folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    rep = batch.run_batch(folder, out, settings=batch.BatchSettings(figures=False), jobs=1, progress=False)
    return out, rep


class TestLocalBatch:
    def test_a_row_per_recording_with_truth_metrics(self, folder, local_run):
        out, rep = local_run
        df = _table(out)
        expected = sorted(["sim/walk0/walk.csv", "sim/walk1/walk.csv", "sim/walk2/walk.csv", "sim/walk3/walk.csv",
                           SEED, SENSORLOGGER, "notruth/walk.mat", "broken/damaged.mat"])
        assert list(df["path"]) == expected
        assert rep.ran == len(expected) and rep.reused == 0
        for rel in expected:
            if rel.startswith("broken"):
                continue
            summary = json.loads((out / rel / "summary.json").read_text())
            row = df.set_index("path").loc[rel]
            assert row["status"] == "ok"
            assert row["steps"] == summary["steps"]
            assert row["distance_m"] == pytest.approx(summary["distance_m"], abs=JSON_ROUNDING_M)
            assert row["distance_adaptive_m"] == pytest.approx(summary["distance_by_method_m"]["adaptive"],
                                                               abs=JSON_ROUNDING_M)
            assert row["heading_reference"] == (summary["heading_reference"] or "")
        by = df.set_index("path")
        # Truth columns only where a sidecar exists; the simulated truth is exact.
        sim = json.loads((folder / "sim/walk0/walk.csv.truth.json").read_text())
        assert by.loc["sim/walk0/walk.csv", "steps_true"] == sim["steps"]
        assert by.loc[SEED, "steps_true"] == 12
        assert not by.loc["notruth/walk.mat", "has_truth"] and pd.isna(by.loc["notruth/walk.mat", "steps_true"])
        # The same file with and without its sidecar: the same run.
        for c in ("steps", "distance_m", "distance_integrated_m"):
            assert by.loc["notruth/walk.mat", c] == by.loc[SEED, c]

    def test_unreadable_recording_is_a_row_with_its_one_line_error(self, local_run):
        out, _ = local_run
        by = _table(out).set_index("path")
        err = by.loc["broken/damaged.mat", "error"]
        assert by.loc["broken/damaged.mat", "status"] == "error"
        assert err.startswith("broken/damaged.mat: ") and "\n" not in err and "Traceback" not in err
        assert (by.drop(index="broken/damaged.mat")["status"] == "ok").all()

    def test_csv_and_parquet_hold_the_same_rows(self, local_run):
        out, _ = local_run
        csv = pd.read_csv(out / "results.csv", keep_default_na=False)
        pq = pd.read_parquet(out / "results.parquet")
        assert list(csv.columns) == list(pq.columns)
        assert list(csv["path"]) == list(pq["path"])
        assert list(csv["steps"].replace("", -1).astype(float)) == list(pq["steps"].fillna(-1))


def _cli(capsys, *argv) -> tuple[int, str, str]:
    rc = main(list(argv))
    got = capsys.readouterr()
    return rc, got.out, got.err


class TestResume:
    def test_second_run_does_nothing_and_touching_one_reruns_only_it(self, tmp_path, capsys):
        root = tmp_path / "corpus"
        for k in range(3):
            write_simulation(simulate_walk(duration_s=20.0, rate_hz=50.0, seed=k), root / f"w{k}")
        out = tmp_path / "out"
        rc, text, _ = _cli(capsys, "batch", str(root), "--out", str(out), "--no-figures", "--jobs", "1", "--no-progress")
        assert rc == 0 and text.startswith("ran 3 of 3 recordings")
        states = {k: (out / f"w{k}/walk.csv" / batch.STATE_NAME).stat().st_mtime_ns for k in range(3)}
        first = _table(out)

        rc, text, _ = _cli(capsys, "batch", str(root), "--out", str(out), "--no-figures", "--jobs", "1", "--no-progress")
        assert rc == 0 and text.startswith("nothing to do: all 3 recordings have complete outputs and unchanged inputs")
        assert {k: (out / f"w{k}/walk.csv" / batch.STATE_NAME).stat().st_mtime_ns for k in range(3)} == states
        pd.testing.assert_frame_equal(_table(out), first)

        later = time.time() + 5
        os.utime(root / "w1/walk.csv", (later, later))
        rc, text, _ = _cli(capsys, "batch", str(root), "--out", str(out), "--no-figures", "--jobs", "1", "--no-progress")
        assert rc == 0 and text.startswith("ran 1 of 3 recordings") and "2 unchanged" in text
        now = {k: (out / f"w{k}/walk.csv" / batch.STATE_NAME).stat().st_mtime_ns for k in range(3)}
        assert now[0] == states[0] and now[2] == states[2] and now[1] != states[1]
        pd.testing.assert_frame_equal(_table(out), first)

    def test_missing_output_file_reruns_that_recording(self, tmp_path, capsys):
        root = tmp_path / "corpus"
        for k in range(2):
            write_simulation(simulate_walk(duration_s=20.0, rate_hz=50.0, seed=k), root / f"w{k}")
        out = tmp_path / "out"
        _cli(capsys, "batch", str(root), "--out", str(out), "--no-figures", "--jobs", "1", "--no-progress")
        (out / "w0/walk.csv/heading.csv").unlink()
        rc, text, _ = _cli(capsys, "batch", str(root), "--out", str(out), "--no-figures", "--jobs", "1", "--no-progress")
        assert rc == 0 and text.startswith("ran 1 of 2 recordings")
        assert (out / "w0/walk.csv/heading.csv").is_file()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class TestBadInput:
    def test_unreachable_scheduler_is_one_line_and_exit_2(self, tmp_path, capsys, monkeypatch):
        monkeypatch.setattr(batch, "CONNECT_TIMEOUT_S", 2.0)
        root = tmp_path / "corpus"
        write_simulation(simulate_walk(duration_s=10.0, rate_hz=50.0, seed=0), root / "w")
        address = f"tcp://127.0.0.1:{_free_port()}"
        for cmd in (["batch", str(root), "--out", str(tmp_path / "out")], ["evaluate", str(root), "--out", str(tmp_path / "ev")]):
            rc, _, err = _cli(capsys, *cmd, "--scheduler", address, "--no-progress")
            assert rc == 2
            assert err.count("\n") == 1 and address in err and "cannot reach the Dask scheduler" in err
            assert "Traceback" not in err
        assert not (tmp_path / "out" / "w").exists()

    def test_a_malformed_scheduler_address_is_one_line_without_a_late_traceback(self, tmp_path):
        write_simulation(simulate_walk(duration_s=10.0, rate_hz=50.0, seed=0), tmp_path / "corpus" / "w")
        for cmd in ("batch", "evaluate"):
            proc = _pdrkit(cmd, str(tmp_path / "corpus"), "--out", str(tmp_path / cmd), "--scheduler", "notaurl",
                           "--no-progress")
            out, err = proc.communicate(timeout=120)
            assert proc.returncode == 2 and err.count("\n") == 1, err
            assert "notaurl: not a Dask scheduler address" in err and "Traceback" not in err

    def test_a_broken_truth_sidecar_leaves_the_recording_run_without_truth(self, tmp_path):
        write_simulation(simulate_walk(duration_s=10.0, rate_hz=50.0, seed=0), tmp_path / "a")
        (tmp_path / "a" / "walk.csv.truth.json").write_text("{not json")
        rep = batch.run_batch(tmp_path, tmp_path / "out", settings=batch.BatchSettings(figures=False), jobs=1,
                              progress=False)
        (row,) = rep.rows
        assert row["status"] == "ok" and row["has_truth"] is False and row["steps"] > 0
        assert row["error"].startswith("truth sidecar not used: ") and "walk.csv.truth.json" in row["error"]
        assert "\n" not in row["error"]
        assert (tmp_path / "out" / "a" / "walk.csv" / "summary.json").is_file()

    def test_what_counts_as_a_recording(self, tmp_path):
        write_simulation(simulate_walk(duration_s=10.0, rate_hz=50.0, seed=0), tmp_path / "a")
        (tmp_path / "a" / "README.md").write_text("notes")
        (tmp_path / "a" / "photo.png").write_bytes(b"\x89PNG")
        (tmp_path / "notes.txt").write_text("just some words\n")
        (tmp_path / "gone.csv.truth.json").write_text("{}")
        entries, unclaimed = batch.find_batch_recordings(tmp_path)
        assert [(e.rel, e.truth_path is not None) for e in entries] == [("a/walk.csv", True), ("gone.csv", True)]
        assert unclaimed == ["notes.txt"]
        rep = batch.run_batch(tmp_path, tmp_path / "out", settings=batch.BatchSettings(figures=False), jobs=1,
                              progress=False)
        gone = rep.rows[1]
        assert gone["status"] == "error" and gone["error"] == "gone.csv: no such file or folder"
        # The output folder inside the corpus is not searched: a rerun finds the same two, unchanged.
        again = batch.run_batch(tmp_path, tmp_path / "out", settings=batch.BatchSettings(figures=False), jobs=1,
                                progress=False)
        assert len(again.rows) == 2 and again.ran == 0

    def test_a_folder_of_phyphox_exports_is_searched_not_read_as_one(self, tmp_path):
        # phyphox's sniffer claims a folder for any export below it; a folder of exports (each with
        # its sidecar, or none) is a folder of recordings, one row each.
        walks = {"a": simulate_walk(duration_s=20.0, rate_hz=50.0, seed=0),
                 "b": simulate_walk(duration_s=30.0, rate_hz=50.0, seed=1)}
        for sidecars in (True, False):
            root = tmp_path / f"sidecars_{sidecars}"
            for name, sim in walks.items():
                export = root / "phyphox" / name
                _phyphox_export(sim, export)
                if sidecars:
                    (export.parent / (name + ".truth.json")).write_text(json.dumps({"steps": int(sim.step_t_s.size)}))
            entries, _ = batch.find_batch_recordings(root)
            assert [(e.rel, e.truth_path is not None) for e in entries] == [
                ("phyphox/a", sidecars), ("phyphox/b", sidecars)]
        rep = batch.run_batch(tmp_path / "sidecars_True", tmp_path / "out", settings=batch.BatchSettings(figures=False),
                              jobs=1, progress=False)
        assert [r["status"] for r in rep.rows] == ["ok", "ok"]
        assert [r["steps_true"] for r in rep.rows] == [walks["a"].step_t_s.size, walks["b"].step_t_s.size]

    def test_a_motion_capture_reference_is_not_a_row(self, tmp_path):
        # The Tyrex layout: <kind>/<name>/ (the phone's files) and qualisys/<name>.mat (its reference).
        walk = tmp_path / "tyrex" / "android" / "walk1"
        write_simulation(simulate_walk(duration_s=10.0, rate_hz=50.0, seed=0), walk)
        (walk.parent / "walk1.truth.json").write_text("{}")  # the folder is the recording, as Tyrex's are
        (tmp_path / "tyrex" / "qualisys").mkdir()
        (tmp_path / "tyrex" / "qualisys" / "walk1.mat").write_bytes(b"\x89HDF\r\n\x1a\n")
        (tmp_path / "tyrex" / "qualisys" / "other.mat").write_bytes(b"\x89HDF\r\n\x1a\n")  # no recording of its own
        entries, unclaimed = batch.find_batch_recordings(tmp_path)
        assert [e.rel for e in entries] == ["tyrex/android/walk1", "tyrex/qualisys/other.mat"]
        assert unclaimed == ["tyrex/qualisys/walk1.mat"]

    def test_every_sidecar_recording_of_the_corpus_is_a_row(self, corpus):
        # The corpus's phyphox/ and matlab-mobile/tclack88-pedometer/ folders are claimed by a reader
        # as a whole (a folder of exports, a folder of MATLAB Mobile files); their recordings are rows.
        entries, _ = batch.find_batch_recordings(corpus)
        with_truth = sorted(e.rel for e in entries if e.truth_path is not None)
        assert with_truth == [e.rel for e in evaluation.find_recordings(corpus) if e.truth_path is not None]

    def test_usage_errors(self, tmp_path, capsys):
        rc, _, err = _cli(capsys, "batch", str(tmp_path), "--out", str(tmp_path / "o"), "--ship-data")
        assert rc == 2 and "--ship-data" in err and err.count("\n") == 1
        rc, _, err = _cli(capsys, "batch", str(tmp_path / "nope"), "--out", str(tmp_path / "o"))
        assert rc == 2 and "corpus folder not found" in err


def _phyphox_export(sim, folder: Path) -> None:
    """A phyphox export folder of a simulated walk: its accelerometer as phyphox writes the table."""
    folder.mkdir(parents=True)
    lines = ['"Time (s)","Acceleration x (m/s^2)","Acceleration y (m/s^2)","Acceleration z (m/s^2)"']
    lines += [",".join(f"{v:.9E}" for v in row) for row in np.column_stack([sim.t_s + 0.01, sim.acc_mps2])]
    (folder / "Accelerometer.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")


# --------------------------------------------------------------------------------------------------
# A real Dask cluster on loopback


def _spawn(argv: list, log: Path) -> subprocess.Popen:
    with log.open("wb") as fh:  # the child keeps its own copy of the descriptor
        return subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two single-thread workers (no nanny, so killing one loses it)."""
    logs = tmp_path_factory.mktemp("dask")
    address = f"tcp://127.0.0.1:{_free_port()}"
    dask = [sys.executable, "-m", "dask"]
    procs = [_spawn(dask + ["scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
                            "--no-dashboard"], logs / "scheduler.log")]
    try:
        for k in range(2):
            procs.append(_spawn(dask + ["worker", address, "--nthreads", "1", "--nworkers", "1", "--no-nanny",
                                        "--no-dashboard", "--host", "127.0.0.1", "--death-timeout", "60",
                                        "--local-directory", str(logs / f"w{k}")], logs / f"worker{k}.log"))
        batch.wait_for_workers(address, 2, CLUSTER_START_S)
        yield address, procs, logs / "scheduler.log"
    finally:
        for p in procs:
            _kill(p)


def _pdrkit(*argv) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "pdrkit", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.corpus
def test_dask_cluster_matches_local_run_and_survives_a_killed_worker(folder, local_run, cluster, tmp_path):
    address, procs, scheduler_log = cluster
    out = tmp_path / "dask"
    proc = _pdrkit("batch", str(folder), "--out", str(out), "--scheduler", address, "--no-figures", "--no-progress")
    try:
        deadline = time.monotonic() + BATCH_S
        while not list(out.rglob(batch.STATE_NAME)) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "the batch ended before a worker could be killed"
        _kill(procs[1])  # a worker lost mid-run: Dask runs its tasks again on the other one
        text, err = proc.communicate(timeout=BATCH_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "Remove worker" in scheduler_log.read_text()  # the scheduler saw the worker go
    local_out, rep = local_run
    got, want = _table(out), _table(local_out)
    assert got["path"].is_unique and len(got) == len(rep.rows)
    pd.testing.assert_frame_equal(got, want)
    assert _output_files(out) == _output_files(local_out)

    # The same through the remaining worker with the bytes shipped (no shared paths used).
    shipped = tmp_path / "shipped"
    proc = _pdrkit("batch", str(folder), "--out", str(shipped), "--scheduler", address, "--ship-data",
                   "--no-figures", "--no-progress")
    text, err = proc.communicate(timeout=BATCH_S)
    assert proc.returncode == 0, err
    pd.testing.assert_frame_equal(_table(shipped), want)
    assert _output_files(shipped) == _output_files(local_out)


@pytest.mark.corpus
def test_evaluate_on_the_cluster_matches_local(folder, cluster, tmp_path):
    address = cluster[0]
    runs = {}
    for name, extra in (("local", ["--jobs", "1"]), ("dask", ["--scheduler", address])):
        proc = _pdrkit("evaluate", str(folder), "--out", str(tmp_path / name), "--no-progress", *extra)
        _, err = proc.communicate(timeout=BATCH_S)
        assert proc.returncode == 0, err
        runs[name] = pd.read_csv(tmp_path / name / "results.csv").drop(columns=TIMING_COLUMNS)
    assert len(runs["dask"]) == 6  # the recordings with a sidecar
    pd.testing.assert_frame_equal(runs["dask"], runs["local"])


_POOL_CHILD = """
import os, sys, time
from pdrkit.evaluation import local_pool
with local_pool(1) as pool:
    print(pool.submit(os.getpid).result(), flush=True)
    pool.submit(time.sleep, 60)
    time.sleep(60)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has ended
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux) to watch the worker")
def test_local_workers_end_when_their_parent_is_killed():
    # `kill -9` (or a job scheduler's time limit) on pdrkit batch/evaluate left its pool's workers
    # running on, orphaned, through the recordings they held (found in session 15).  A worker busy
    # for 60 s must now be gone within a few seconds of its parent's death.
    import signal
    import subprocess
    import sys
    import time

    child = subprocess.Popen([sys.executable, "-c", _POOL_CHILD], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(child.stdout.readline())
        assert _alive(worker)
        child.send_signal(signal.SIGKILL)
        child.wait(10)
        deadline = time.monotonic() + 5.0
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(worker), "the worker outlived its parent"
    finally:
        child.kill()
        child.wait(10)
        child.stdout.close()
