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


@pytest.mark.parametrize("case", range(12))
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
