"""The speed-ups of one run (issue 15, item 3) give exactly what the plain formulations give.

Each fast path is run beside the general code it short-cuts (disabled with ``monkeypatch``) on inputs
built to take it and inputs built to leave it, and the results must be equal bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from pdrkit import sanity


def _streams():
    """(name, t, v) cases: clean, with reported gaps, mostly gaps, and damaged ones (full path)."""
    rng = np.random.default_rng(7)
    t = np.arange(5000) * 0.01 + rng.normal(0, 1e-4, 5000)
    v = rng.normal(0, 3, (5000, 3))
    yield "accelerometer", t, v
    yield "gyroscope", np.r_[t[:2000], t[2000:] + 2.5], v  # one 2.5 s gap: reported
    yield "magnetometer", np.r_[t[:1000], t[1000:2000] + 3, t[2000:] + 9], v * 20  # gaps
    yield "pressure", np.r_[np.arange(40) * 0.01, 1 + np.arange(20) * 55.0], rng.normal(1e5, 10, (60, 1))  # mostly gaps
    yield "orientation", t, v[:, 0]  # one column given as 1-D
    yield "accelerometer", t, np.asfortranarray(v)  # not C-ordered: copied
    bad = v.copy()
    bad[10, 1] = np.nan
    yield "accelerometer", t, bad  # a nan value: the full path drops the row
    yield "gyroscope", t, np.where(np.arange(5000)[:, None] == 99, 1e3, v)  # out of range
    yield "accelerometer", np.r_[t[:100], t[99:]], np.r_[v[:100], v[99:]]  # a repeated time
    yield "accelerometer", np.r_[t[:3000], t[3000:] + 100.0], v  # a 100 s gap cuts the stream
    yield "accelerometer", t[::-1].copy(), v  # reversed rows
    yield "accelerometer", t[:1], v[:1]
    # 1 kHz for 3 s, then 100 Hz for 40 s (found by a review helper: the fast path's test for batched
    # delivery assumed the mean step is at least the period, so a NaN row elsewhere changed the result)
    t2 = np.r_[np.arange(0.0, 3.0, 0.001), 3.0 + np.arange(1, 4001) * 0.01]
    yield "accelerometer", t2, np.column_stack([np.sin(t2), np.cos(t2), 9.81 + 0 * t2])


@pytest.mark.parametrize("case", range(13))
def test_clean_stream_in_order_path_equals_full_path(case, monkeypatch):
    name, t, v = list(_streams())[case]
    fast = sanity.clean_stream(name, t, v)
    with monkeypatch.context() as m:
        m.setattr(sanity, "_clean_in_order", lambda *a: None)
        full = sanity.clean_stream(name, t, v)
    assert repr(fast.actions) == repr(full.actions)  # repr: t_s may be nan
    for a, b in ((fast.t, full.t), (fast.v, full.v)):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert np.array_equal(a.view(np.int64), b.view(np.int64))  # bit for bit, nan and -0 included
        assert a.flags.c_contiguous and a.flags.writeable
    if case in (0, 1, 2, 3):  # built to take the fast path
        assert sanity._clean_in_order(name, np.asarray(t, float), np.asarray(v, float).reshape(len(t), -1),
                                      sanity.SanitySettings()) is not None


# --------------------------------------------------------------------- generic CSV block by block
from pdrkit import simulate as sim  # noqa: E402
from pdrkit.io import generic_csv, read  # noqa: E402

_GPS_FIELDS = ("t_s", "lat_deg", "lon_deg", "alt_m", "speed_mps", "course_deg", "accuracy_m")


def _bits(a):
    a = np.ascontiguousarray(a, dtype=float)
    return a.shape, a.view(np.int64).tobytes()


def _snapshot(rec):
    """Everything a reader decides, as exact bits."""
    out = {name: (_bits(s.t_s), _bits(s.values)) for name, s in rec.streams.items()}
    out["gps"] = None if rec.gps is None else [_bits(getattr(rec.gps, f)) for f in _GPS_FIELDS]
    out["meta"] = repr(sorted(rec.metadata.items())), rec.start_time, rec.format
    return out


def _both_paths(path, monkeypatch):
    """(block-wise read, whole-file read, whether the block-wise path was taken) of ``path``."""
    monkeypatch.setattr(generic_csv, "CHUNK_ROWS", 7)  # many blocks, a short last one
    whole_calls = []
    real_whole = generic_csv._read_whole
    monkeypatch.setattr(generic_csv, "_read_whole", lambda *a: whole_calls.append(1) or real_whole(*a))
    blocks = _snapshot(read(path))
    took_blocks = not whole_calls
    with monkeypatch.context() as m:
        m.setattr(generic_csv, "_read_blocks", lambda *a: None)
        whole = _snapshot(read(path))
    return blocks, whole, took_blocks


def test_generic_csv_blocks_equal_whole_file_on_a_simulated_walk(tmp_path, monkeypatch):
    walk = sim.simulate_walk(sim.WalkSettings(duration_s=12.0, rate_hz=50.0), seed=3)
    path = sim.write_simulation(walk, tmp_path / "walk")
    blocks, whole, took_blocks = _both_paths(path, monkeypatch)
    assert took_blocks
    assert blocks == whole


_ODD = {
    # integer nanosecond clock, units to scale (g, deg/s, nT, degrees, hPa), an empty and an inf cell
    "units.csv": "t_ns,acc_x_g,acc_y_g,acc_z_g,gyro_x_dps,gyro_y_dps,gyro_z_dps,mag_x_nT,mag_y_nT,mag_z_nT,"
                 "azimuth_deg,pitch_deg,roll_deg,pressure_hpa,lat,lon\n"
                 + "".join(f"{1_600_000_000_000_000_000 + 10_000_000 * i},0.{i % 7},{'' if i == 9 else 0.1},1,"
                           f"{i},0,0,1000,2000,{'inf' if i == 30 else 3000},{i * 3},1,2,1013.{i},"
                           f"{'-37.8,144.9' if i % 10 == 0 else ','}\n" for i in range(40)),
    # a junk cell in the 4th block: that column is not numeric in the whole file (whole-file path)
    "junk.csv": "t_s,acc_x,acc_y,acc_z\n" + "".join(f"{i * 0.01:.2f},{'x' if i == 25 else i},0,9.8\n" for i in range(40)),
    # lone '\r' line ends: more rows than '\n' line ends (the arrays grow)
    "cr.csv": "t_s,acc_x,acc_y,acc_z\r" + "".join(f"{i * 0.01:.2f},{i},0,9.8\r" for i in range(40)),
    # ISO date-times as the clock (whole-file path)
    "iso.csv": "time,acc_x,acc_y,acc_z\n" + "".join(f"2024-05-01T10:00:{i // 10:02d}.{i % 10}Z,{i},0,9.8\n" for i in range(40)),
    # integer values in some blocks, decimals in others; epoch milliseconds without a unit
    "ints.csv": "timestamp,gyro_x,gyro_y,gyro_z\n" + "".join(f"{1_700_000_000_000 + 10 * i},{i if i < 20 else i / 3},0,0\n" for i in range(40)),
}


@pytest.mark.parametrize("name", sorted(_ODD))
def test_generic_csv_blocks_equal_whole_file_on_odd_files(name, tmp_path, monkeypatch):
    path = tmp_path / name
    path.write_bytes(_ODD[name].encode())
    blocks, whole, took_blocks = _both_paths(path, monkeypatch)
    assert blocks == whole
    assert took_blocks == (name not in ("junk.csv", "iso.csv"))


# ------------------------------------------------------------------- moving mean from slices
from pdrkit.arrays import moving_mean_zero_padded  # noqa: E402


def _moving_mean_by_index(x, w):
    """The index-array form the slices replace."""
    n = x.shape[0]
    c = np.zeros(n + 1)
    np.cumsum(x, out=c[1:])
    i = np.arange(n)
    return (c[np.clip(i + (w - 1) // 2 + 1, 0, n)] - c[np.clip(i - w // 2, 0, n)]) / w


@pytest.mark.parametrize("n", [0, 1, 2, 5, 17, 40, 41, 1000])
def test_moving_mean_slices_equal_index_form(n):
    rng = np.random.default_rng(n)
    x = rng.normal(size=n) * 10.0 ** rng.integers(-3, 4, size=n)
    for w in range(1, 45):
        a, b = moving_mean_zero_padded(x, w), _moving_mean_by_index(x, w)
        assert a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64)), w
    # and np.convolve's centring, which the docstring promises
    np.testing.assert_allclose(moving_mean_zero_padded(x, 7), np.convolve(x, np.ones(7) / 7, mode="same")
                               if n >= 7 else moving_mean_zero_padded(x, 7), atol=1e-9 * max(1.0, np.abs(x).max(initial=0)) * 7)


# ------------------------------------------------------ integrated distance axis by axis
from pdrkit._dsp import cumulative_trapezoid  # noqa: E402
from pdrkit.step_length import integrated_distance  # noqa: E402


@pytest.mark.parametrize("n", [2, 3, 1000, 40001])
def test_integrated_distance_axis_by_axis_equals_matrix_form(n):
    rng = np.random.default_rng(n)
    t = np.cumsum(rng.uniform(0.005, 0.015, n))
    a = rng.normal(0, 2, (n, 3)) + [0.3, 4.0, 9.0]
    lin = a - np.median(a, axis=0)  # the matrix form the loop replaces
    x = cumulative_trapezoid(cumulative_trapezoid(lin, t), t)
    ref = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(x, axis=0), axis=1))])
    _, got = integrated_distance(t, a)
    assert np.array_equal(got.view(np.int64), ref.view(np.int64))


# ------------------------------------------------------------- GPX text without xml.sax
def test_gpx_escaping_equals_saxutils():
    import itertools
    from xml.sax import saxutils

    import html

    from pdrkit import outputs

    chars = ["a", "&", "<", ">", '"', "'", "\n", "\r", "\t", "&amp;", " ", "é"]
    for k in range(4):
        for combo in itertools.product(chars, repeat=k):
            s = "".join(combo)
            assert html.escape(s, quote=False) == saxutils.escape(s)
            assert outputs._quoteattr(s) == saxutils.quoteattr(s)


def test_finite_rows_equals_all_isfinite():
    from pdrkit.arrays import finite_rows

    rng = np.random.default_rng(5)
    for k in (1, 2, 3, 7):
        a = rng.normal(size=(500, k))
        a[rng.random((500, k)) < 0.05] = np.nan
        a[rng.random((500, k)) < 0.02] = -np.inf
        assert np.array_equal(finite_rows(a), np.all(np.isfinite(a), axis=1))
    assert finite_rows(np.empty((4, 0))).tolist() == [True] * 4


# ------------------------------------------------------------------ one BLAS thread in the CLI
@pytest.mark.parametrize("given", [None, "3"])
def test_cli_sets_one_blas_thread_unless_given(given):
    import os
    import subprocess
    import sys

    code = ("import os\nfrom pdrkit import cli\ntry:\n    cli.main(['--version'])\nexcept SystemExit:\n    pass\n"
            "print(os.environ.get('OPENBLAS_NUM_THREADS'), os.environ.get('MKL_NUM_THREADS'))")
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split()[-2:] == [given or "1", "1"]


@pytest.mark.parametrize("n", [20, 4100, 50_000])
def test_sosfiltfilt_column_by_column_with_chunk_rows_equals_all_columns(n):
    """Filtering the columns of an (n, 3) array one at a time with ``chunk_rows=3`` gives the bits of
    filtering the array at once (the chunk length, not the row count, shapes each row's rounding)."""
    from pdrkit._dsp import butter_sos, sosfiltfilt
    x = np.random.default_rng(n).normal(9.0, 2.0, (n, 3))
    sos = butter_sos(2, 0.5, 100.0, btype="lowpass")
    whole = sosfiltfilt(sos, x, axis=0, padlen=18)
    for i in range(3):
        np.testing.assert_array_equal(sosfiltfilt(sos, x[:, i].copy(), padlen=18, chunk_rows=3), whole[:, i])


def _gravity_directions_whole(t, a, touts, cutoff_hz):
    """gravity_directions as first written: the three axes resampled, filtered and normalised at once."""
    from pdrkit._dsp import butter_sos, sosfiltfilt
    from pdrkit.arrays import interp_columns
    rate = 1.0 / float(np.median(np.diff(t)))
    n = int(np.floor((t[-1] - t[0]) * rate)) + 1
    tu = t[0] + np.arange(n) / rate
    au = sosfiltfilt(butter_sos(2, cutoff_hz, rate, btype="lowpass"), interp_columns(tu, t, a), axis=0, padlen=18)
    out = []
    for tout in touts:
        g = interp_columns(tout, tu, au)
        norm = np.linalg.norm(g, axis=1, keepdims=True)
        norm[norm == 0] = 1.0
        out.append(g / norm)
    return out


def test_gravity_directions_axis_by_axis_equals_all_axes_at_once():
    from pdrkit.heading.compass import gravity_directions
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.009, 0.011, 150_000))  # more rows than one block of the normalisation
    a = rng.normal(0.0, 2.0, (t.size, 3)) + [0.5, 3.0, 9.0]
    touts = [t[::2], t, t[::2].copy(), np.linspace(t[0], t[-1], 7777)]
    got = gravity_directions(t, a, touts, 0.5)
    assert got[2] is got[0]  # equal times: the same result
    for g, w in zip(got, _gravity_directions_whole(t, a, touts, 0.5)):
        np.testing.assert_array_equal(g, w)


@pytest.mark.parametrize("n", [2, 11, 4_003, 40_000])
def test_field_consistency_block_rotations_in_chunks_equal_the_whole_array(n):
    from pdrkit.heading.field_consistency import _block_rotations, _blocks
    rng = np.random.default_rng(n)
    t = np.cumsum(rng.uniform(0.009, 0.011, n))
    w = rng.normal(0.0, 1.0, (n, 3))
    starts = _blocks(t, 20.0)
    rv = np.zeros((n, 3))
    rv[:-1] = 0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None]
    whole = np.add.reduceat(rv, starts, axis=0)
    for per_chunk in (1, 7, 8192):
        np.testing.assert_array_equal(_block_rotations(t, w, starts, per_chunk), whole)


@pytest.mark.parametrize("case", ["denser", "sparser", "outside", "nan and inf times", "left/right"])
def test_interp_columns_by_blocks_of_rows_equal_np_interp_of_whole_columns(case):
    """interp_columns and InterpolatedColumns (blocks of output rows, each from the samples around
    it, a row-wise transform and a subtraction applied to those samples only) equal np.interp of the
    whole transformed columns."""
    from pdrkit.arrays import InterpolatedColumns, interp_columns
    from pdrkit.magnetometer import MagneticCalibration
    rng = np.random.default_rng(len(case))
    m = 150_000 if case != "sparser" else 20_000
    t = np.cumsum(rng.uniform(0.005, 0.015, m))
    v = rng.normal(0.0, 30.0, (m, 3))
    t_out = np.sort(rng.uniform(t[0], t[-1], 200_000))
    t_out[::13] = t[rng.integers(0, m, t_out[::13].size)]  # exact sample times
    t_out.sort()
    kw = {}
    if case == "outside":
        t_out = np.linspace(t[0] - 50.0, t[-1] + 50.0, 150_001)
    if case == "nan and inf times":
        t_out[[5, 70_000, -3]] = [np.nan, np.inf, -np.inf]
    if case == "left/right":
        t_out = np.linspace(t[0] - 5.0, t[-1] + 5.0, 100_000)
        kw = dict(left=np.nan, right=-1.0)
    cal = MagneticCalibration(np.eye(3) + rng.normal(0, 0.05, (3, 3)), rng.normal(0, 5, 3), 50.0, "ellipsoid")
    sub = rng.normal(0, 0.1, 3)
    cv = cal.apply(v) - sub
    whole = np.column_stack([np.interp(t_out, t, cv[:, i], **kw) for i in range(3)])
    np.testing.assert_array_equal(interp_columns(t_out, t, v, transform=cal.apply, subtract=sub, **kw), whole)
    lazy = InterpolatedColumns(t_out, t, v, transform=cal.apply, subtract=sub, **kw)
    assert lazy.shape == whole.shape
    for a, b in [(0, 7), (7, 70_001), (70_001, t_out.size), (100, 100)]:
        np.testing.assert_array_equal(lazy[a:b], whole[a:b])
    plain = np.column_stack([np.interp(t_out, t, v[:, i], **kw) for i in range(3)])
    np.testing.assert_array_equal(interp_columns(t_out, t, v, **kw), plain)


@pytest.mark.parametrize("case", ["jumps", "continuous", "nan", "exact pi steps", "short"])
def test_unwrap_by_blocks_equals_np_unwrap(case):
    from pdrkit.angles import unwrap
    rng = np.random.default_rng(len(case))
    n = 7 if case == "short" else 200_003
    p = np.cumsum(rng.normal(0.0, 0.05, n))
    if case != "continuous":
        p = np.remainder(p + np.pi, 2 * np.pi) - np.pi  # wrapped: jumps of about 2 pi
    if case == "nan":
        p[[10, 70_000, 131_072]] = np.nan
    if case == "exact pi steps":
        p[1::1000] = p[0::1000][: p[1::1000].size] + np.pi
        p[2::1000] = p[1::1000][: p[2::1000].size] - np.pi
    np.testing.assert_array_equal(unwrap(p), np.unwrap(p))


def _attitude_whole(rv):
    """The field test's quaternion scan over the whole array at each step (its first form)."""
    from pdrkit.heading.field_consistency import _quat_mul, _rotvec_quaternions
    n = rv.shape[0]
    q = np.zeros((n, 4))
    q[:, 0] = 1.0
    q[1:] = _rotvec_quaternions(rv[:-1])
    step = 1
    while step < n:
        q[step:] = _quat_mul(q[:-step], q[step:])
        q[step:] /= np.linalg.norm(q[step:], axis=1, keepdims=True)
        step *= 2
    return q


@pytest.mark.parametrize("rows", [1, 5, 16384])
def test_field_test_scan_and_centred_mean_by_blocks_equal_the_whole_arrays(rows, monkeypatch):
    from pdrkit.heading import field_consistency as fc
    rng = np.random.default_rng(rows)
    rv = rng.normal(0.0, 0.05, (3001, 3))
    x = rng.normal(0.0, 1.0, (3001, 3))
    c = np.concatenate([np.zeros((1, 3)), np.cumsum(x, axis=0)])
    i = np.arange(x.shape[0])
    lo, hi = np.clip(i - 10, 0, x.shape[0]), np.clip(i + 11, 0, x.shape[0])
    monkeypatch.setattr(fc, "_ROWS", rows)
    np.testing.assert_array_equal(fc._attitude_from_rotvecs(rv), _attitude_whole(rv))
    np.testing.assert_array_equal(fc._centred_mean(x, 10), (c[hi] - c[lo]) / (hi - lo)[:, None])


@pytest.mark.parametrize("per_chunk", [1, 3, 4096])
def test_bin_measurements_by_chunks_of_nodes_equal_one_chunk(per_chunk, monkeypatch):
    from pdrkit.heading import smoother
    rng = np.random.default_rng(per_chunk)
    t = np.arange(30_000) * 0.01
    ref = np.cumsum(rng.normal(0, 0.01, t.size))
    z = np.where(rng.random(t.size) < 0.7, ref + rng.normal(0, 0.2, t.size) + 7.0, np.nan)
    v = np.where(rng.random(t.size) < 0.05, np.inf, 0.04)
    nodes = t[::20].copy()
    nodes[-1] = t[-1] - 0.5  # samples after the last node go to it
    monkeypatch.setattr(smoother, "_NODES_PER_CHUNK", 10 ** 9)
    whole = smoother.bin_measurements(t, z, v, ref, nodes, correlation_s=5.0)
    monkeypatch.setattr(smoother, "_NODES_PER_CHUNK", per_chunk)
    got = smoother.bin_measurements(t, z, v, ref, nodes, correlation_s=5.0)
    for a, b in zip(got, whole):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("shape", [(1,), (2,), (70_001,), (140_000, 3)])
def test_cumulative_trapezoid_by_blocks_equals_one_cumsum(shape):
    from pdrkit._dsp import cumulative_trapezoid
    rng = np.random.default_rng(shape[0])
    t = np.cumsum(rng.uniform(0.005, 0.015, shape[0]))
    y = rng.normal(0.0, 3.0, shape)
    y[:2] = -0.0  # a first increment of -0.0 stays -0.0
    dt = np.diff(t)[:, None] if y.ndim == 2 else np.diff(t)
    want = np.zeros_like(y)
    np.cumsum(0.5 * (y[1:] + y[:-1]) * dt, axis=0, out=want[1:])
    got = cumulative_trapezoid(y, t)
    np.testing.assert_array_equal(got, want)
    assert np.array_equal(np.signbit(got), np.signbit(want))
