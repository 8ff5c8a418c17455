"""numpy-only equivalents of the few :mod:`scipy.signal` (and one :mod:`scipy.integrate`) functions
pdrkit's pipeline uses.

``import scipy.signal`` costs about a second (it imports scipy.stats, interpolate, optimize, ...), a
third of the time budget of ``pdrkit run`` on an hour of data.  This module imports numpy only and
reproduces, with the same semantics as scipy 1.17:

=========================  ====================================================================
:func:`butter_sos`         ``scipy.signal.butter(order, Wn, btype, output="sos")`` (same pairing)
:func:`sosfilt_zi`         ``scipy.signal.sosfilt_zi(sos)``
:func:`sosfilt`            ``scipy.signal.sosfilt(sos, x, axis, zi)``
:func:`sosfiltfilt`        ``scipy.signal.sosfiltfilt(sos, x, axis, padlen=...)`` (odd padding)
:func:`find_peaks`         ``scipy.signal.find_peaks(x, height=, distance=, prominence=)``
:func:`hann_periodic`      ``scipy.signal.get_window("hann", n)``
:func:`resample_poly_up`   ``scipy.signal.resample_poly(x, up, 1)`` (Kaiser 5.0 window)
:func:`cumulative_trapezoid` ``scipy.integrate.cumulative_trapezoid(y, t, axis=0, initial=0)``
=========================  ====================================================================

How the IIR filters avoid a per-sample loop
-------------------------------------------
A second-order section ``(b0 + b1 q + b2 q^2) / (1 + a1 q + a2 q^2)`` (``q`` the unit delay) with the
transposed direct-form state ``zi`` of scipy is, exactly, the FIR ``u = b0 x_k + b1 x_{k-1} +
b2 x_{k-2}`` plus ``zi[0]`` at ``k = 0`` and ``zi[1]`` at ``k = 1``, followed by the all-pole filter
``1 / (1 + a1 q + a2 q^2)``.  The all-pole part is a cascade of two first-order recurrences
``y_k = p y_{k-1} + c_k`` (real poles), or, for a complex-conjugate pair, ``2 Re`` of one complex
recurrence with residue ``p / (p - conj(p))`` (when the pair is well separated; otherwise the cascade
of the two complex recurrences).  Each first-order recurrence is solved in blocks of length ``m``
with ``|p|^m >= exp(-300)``, all blocks at once: inside a block ``y_k = p^k cumsum_j(c_j p^-j)``;
then a Python loop over the blocks (not the samples) chains them by their last values and adds
``p^(k+1) y_before`` to each.  No impulse response is truncated: the solution is exact up to
floating-point rounding.

Error bound.  The powers ``p^k`` are computed as ``exp(k L_hi) exp(k L_lo)`` with ``L = log p`` split
so that ``k L_hi`` is exact, so each has a relative error of a few ulps whatever ``k``.  The rounding
of the block cumulative sums adds at most about ``eps * min(m, 1 / (1 - |p|)) * sum_j |c_j| |p|^(k-j)``
to each output, and the partial-fraction residue amplifies rounding by ``|p / (p - conj(p))|``
(at most 500; beyond that the cascade is used).  Against scipy's sample-by-sample recursion, which
has its own error of the same order, the measured difference on 360,000-sample signals (Butterworth
orders 1-4, low-pass and band-pass with cutoffs from 0.3 Hz at 200 Hz to 0.9 x Nyquist, zero-phase)
is below ``1e-11 * max|x|`` (see tests/test_dsp.py).  Inside a block the scaled terms reach
``|x| e^300``, so signals above about 1e178 in magnitude overflow to NaN (scipy's loop does not);
no sensor comes near that (``pdrkit.recording.MAX_ABS_VALUE`` drops samples above 1e9).
"""

from __future__ import annotations

import functools
import math
import numbers

import numpy as np

from .arrays import is_finite_real, row_blocks
from .errors import PdrkitError

__all__ = [
    "butter_sos",
    "butter_sos_wn",
    "sosfilt_zi",
    "sosfilt",
    "sosfiltfilt",
    "find_peaks",
    "hann_periodic",
    "resample_poly_up",
    "cumulative_trapezoid",
]

# ----------------------------------------------------------------------------------------------
# Butterworth design (scipy.signal.butter: buttap, lp2lp_zpk / lp2bp_zpk, bilinear_zpk, zpk2sos)
# ----------------------------------------------------------------------------------------------

_BTYPES = {"lowpass": "lowpass", "low": "lowpass", "bandpass": "bandpass", "band": "bandpass"}


def butter_sos(order, cutoff_hz, rate_hz, btype="lowpass"):
    """Digital Butterworth filter as second-order sections.

    Same as ``scipy.signal.butter(order, Wn, btype=btype, output="sos")`` with
    ``Wn = cutoff_hz / (rate_hz / 2)``, i.e. ``scipy.signal.butter(order, cutoff_hz, btype=btype,
    fs=rate_hz, output="sos")``.

    Parameters
    ----------
    order : int
        Filter order, >= 1 (a band-pass of order ``N`` has ``2N`` poles).
    cutoff_hz : float or (float, float)
        -3 dB frequency of a low-pass, or the ``(low, high)`` edges of a band-pass, Hz; strictly
        between 0 and ``rate_hz / 2``.
    rate_hz : float
        Sampling rate, Hz.
    btype : {"lowpass", "bandpass"}
        Also accepted: ``"low"``, ``"band"``.

    Returns
    -------
    sos : ndarray, shape (n_sections, 6)
        ``[b0, b1, b2, 1, a1, a2]`` per section, the gain in the first section.
    """
    if not _is_positive_finite(rate_hz):
        raise PdrkitError(f"'rate_hz' must be a positive finite rate in Hz; got {rate_hz!r}")
    try:
        cut = np.asarray(cutoff_hz, dtype=float)
    except (TypeError, ValueError) as e:
        raise PdrkitError(f"'cutoff_hz' must be a frequency or a (low, high) pair in Hz; got {cutoff_hz!r}") from e
    nyq = float(rate_hz) / 2
    if cut.ndim > 1 or cut.size not in (1, 2) or not np.all(np.isfinite(cut)):
        raise PdrkitError(f"'cutoff_hz' must be a frequency or a (low, high) pair in Hz; got {cutoff_hz!r}")
    if np.any(cut <= 0) or np.any(cut >= nyq):
        raise PdrkitError(
            f"'cutoff_hz' must be strictly between 0 and rate_hz/2 = {nyq:g} Hz; got {cutoff_hz!r}"
        )
    return butter_sos_wn(order, cut / nyq, btype)


def butter_sos_wn(order, wn, btype="lowpass"):
    """:func:`butter_sos` with normalised critical frequencies, as ``scipy.signal.butter(order, wn,
    btype=btype, output="sos")``.

    Parameters
    ----------
    order : int
    wn : float or (float, float)
        Critical frequency (or band edges) as a fraction of the Nyquist frequency, in (0, 1).
    btype : {"lowpass", "bandpass"}

    Returns
    -------
    sos : ndarray, shape (n_sections, 6)
    """
    if isinstance(order, bool) or not isinstance(order, numbers.Integral) or order < 1:
        raise PdrkitError(f"'order' must be an integer >= 1; got {order!r}")
    order = int(order)
    kind = _BTYPES.get(btype) if isinstance(btype, str) else None
    if kind is None:
        raise PdrkitError(f"'btype' must be 'lowpass' or 'bandpass'; got {btype!r}")
    try:
        w = np.asarray(wn, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise PdrkitError(f"'wn' must be a number or a (low, high) pair; got {wn!r}") from e
    if w.ndim > 1 or not np.all(np.isfinite(w)) or np.any(w <= 0) or np.any(w >= 1):
        raise PdrkitError(f"'wn' must be strictly between 0 and 1 (fraction of Nyquist); got {wn!r}")
    if kind == "lowpass" and w.size != 1:
        raise PdrkitError(f"a low-pass needs one cutoff frequency; got {wn!r}")
    if kind == "bandpass":
        if w.size != 2:
            raise PdrkitError(f"a band-pass needs a (low, high) pair of frequencies; got {wn!r}")
        if not w[0] < w[1]:
            raise PdrkitError(f"the band-pass's low edge must be below its high edge; got {wn!r}")

    return _butter_design(order, kind, tuple(float(x) for x in w.reshape(-1))).copy()


@functools.lru_cache(maxsize=256)
def _butter_design(order: int, kind: str, wn: tuple) -> np.ndarray:
    """The sections of :func:`butter_sos_wn` (arguments checked there), cached: the live stream
    designs the same few filters on every batch.  Callers get a copy."""
    w = np.asarray(wn, dtype=np.float64)
    # buttap
    m = np.arange(-order + 1, order, 2, dtype=np.float64)
    p = -np.exp(1j * np.pi * m / (2 * order))
    z = np.array([], dtype=np.float64)
    k = 1.0
    fs = 2.0
    warped = 2 * fs * np.tan(np.pi * w / fs)
    if kind == "lowpass":
        wo = float(warped.reshape(-1)[0])
        degree = len(p) - len(z)
        z, p, k = wo * z, wo * p, k * wo**degree
    else:
        bw = float(warped[1] - warped[0])
        wo = float(np.sqrt(warped[0] * warped[1]))
        degree = len(p) - len(z)
        z_lp = (z * bw / 2).astype(np.complex128)
        p_lp = (p * bw / 2).astype(np.complex128)
        z = np.concatenate((z_lp + np.sqrt(z_lp**2 - wo**2), z_lp - np.sqrt(z_lp**2 - wo**2)))
        p = np.concatenate((p_lp + np.sqrt(p_lp**2 - wo**2), p_lp - np.sqrt(p_lp**2 - wo**2)))
        z = np.concatenate((z, np.zeros(degree)))
        k = k * bw**degree
    # bilinear_zpk
    degree = len(p) - len(z)
    fs2 = 2.0 * fs
    z_z = (fs2 + z) / (fs2 - z)
    p_z = (fs2 + p) / (fs2 - p)
    z_z = np.concatenate((z_z, -np.ones(degree)))
    k_z = k * np.real(np.prod(fs2 - z) / np.prod(fs2 - p))
    sos = _zpk2sos_nearest(z_z, p_z, k_z)
    sos.flags.writeable = False
    return sos


def _poly(roots):
    """scipy.signal._polyutils.poly (numpy.poly for a 1-D sequence of roots)."""
    roots = np.atleast_1d(np.asarray(roots))
    if roots.shape[0] == 0:
        return np.asarray(1.0, dtype=np.real(roots).dtype)
    a = np.ones((1,), dtype=roots.dtype)
    one = np.ones_like(roots[0])
    for r in roots:
        a = np.convolve(a, np.stack((one, -r)), mode="full")
    if np.iscomplexobj(a):
        c = np.asarray(roots, dtype=np.complex128)
        if np.all(np.sort(np.imag(c)) == np.sort(np.imag(np.conj(c)))):
            a = np.asarray(np.real(a), copy=True)
    return a


def _single_zpksos(z, p):
    sos = np.zeros(6)
    b = np.multiply(np.atleast_1d(np.asarray(1.0)), _poly(z))
    a = np.atleast_1d(_poly(p))
    sos[3 - len(b):3] = b
    sos[6 - len(a):6] = a
    return sos


def _cplxreal(z):
    """scipy.signal._filter_design._cplxreal: complex pairs (positive imaginary halves) and reals."""
    z = np.atleast_1d(z)
    if z.size == 0:
        return z, z
    tol = 100 * np.finfo((1.0 * z).dtype).eps
    z = z[np.lexsort((abs(z.imag), z.real))]
    real_indices = abs(z.imag) <= tol * abs(z)
    zr = z[real_indices].real
    if len(zr) == len(z):
        return np.array([]), zr
    z = z[~real_indices]
    zp = z[z.imag > 0]
    zn = z[z.imag < 0]
    if len(zp) != len(zn):
        raise PdrkitError("internal: a complex root has no matching conjugate")
    same_real = np.diff(zp.real) <= tol * abs(zp[:-1])
    diffs = np.diff(np.concatenate(([0], same_real, [0])))
    run_starts = np.nonzero(diffs > 0)[0]
    run_stops = np.nonzero(diffs < 0)[0]
    for i in range(len(run_starts)):
        start = run_starts[i]
        stop = run_stops[i] + 1
        for chunk in (zp[start:stop], zn[start:stop]):
            chunk[...] = chunk[np.lexsort([abs(chunk.imag)])]
    if any(abs(zp - zn.conj()) > tol * abs(zn)):
        raise PdrkitError("internal: a complex root has no matching conjugate")
    zc = (zp + zn.conj()) / 2
    return zc, zr


def _nearest_real_complex_idx(fro, to, which):
    order = np.argsort(np.abs(fro - to))
    if which == "any":
        return order[0]
    mask = np.isreal(fro[order])
    if which == "complex":
        mask = ~mask
    return order[np.nonzero(mask)[0][0]]


def _zpk2sos_nearest(z, p, k):
    """scipy.signal.zpk2sos(z, p, k) for a digital filter (pairing="nearest")."""
    z, p = np.asarray(z), np.asarray(p)
    if len(z) == len(p) == 0:
        return np.asarray([[k, 0.0, 0.0, 1.0, 0.0, 0.0]])
    p = np.concatenate((p, np.zeros(max(len(z) - len(p), 0))))
    z = np.concatenate((z, np.zeros(max(len(p) - len(z), 0))))
    n_sections = (max(len(p), len(z)) + 1) // 2
    if len(p) % 2 == 1:
        p = np.concatenate((p, [0.0]))
        z = np.concatenate((z, [0.0]))
    z = np.concatenate(_cplxreal(z))
    p = np.concatenate(_cplxreal(p))
    k = float(np.real(k))

    def idx_worst(v):
        return np.argmin(np.abs(1 - np.abs(v)))

    sos = np.zeros((n_sections, 6))
    for si in range(n_sections - 1, -1, -1):
        p1_idx = idx_worst(p)
        p1 = p[p1_idx]
        p = np.delete(p, p1_idx)
        if np.isreal(p1) and np.isreal(p).sum() == 0:
            z1_idx = _nearest_real_complex_idx(z, p1, "real")
            z1 = z[z1_idx]
            z = np.delete(z, z1_idx)
            sos[si] = _single_zpksos([z1, 0], [p1, 0])
        elif len(p) + 1 == len(z) and not np.isreal(p1) and np.isreal(p).sum() == 1 and np.isreal(z).sum() == 1:
            z1_idx = _nearest_real_complex_idx(z, p1, "complex")
            z1 = z[z1_idx]
            z = np.delete(z, z1_idx)
            sos[si] = _single_zpksos([z1, z1.conj()], [p1, p1.conj()])
        else:
            if np.isreal(p1):
                prealidx = np.flatnonzero(np.isreal(p))
                p2_idx = prealidx[idx_worst(p[prealidx])]
                p2 = p[p2_idx]
                p = np.delete(p, p2_idx)
            else:
                p2 = p1.conj()
            if len(z) > 0:
                z1_idx = _nearest_real_complex_idx(z, p1, "any")
                z1 = z[z1_idx]
                z = np.delete(z, z1_idx)
                if not np.isreal(z1):
                    sos[si] = _single_zpksos([z1, z1.conj()], [p1, p2])
                elif len(z) > 0:
                    z2_idx = _nearest_real_complex_idx(z, p1, "real")
                    z2 = z[z2_idx]
                    z = np.delete(z, z2_idx)
                    sos[si] = _single_zpksos([z1, z2], [p1, p2])
                else:
                    sos[si] = _single_zpksos([z1], [p1, p2])
            else:
                sos[si] = _single_zpksos([], [p1, p2])
    sos[0][:3] *= k
    return sos


# ----------------------------------------------------------------------------------------------
# IIR filtering without a per-sample loop
# ----------------------------------------------------------------------------------------------

#: Within a block of a first-order recurrence, |p|^-j stays below exp(_LOG_SPAN).
_LOG_SPAN = 300.0
#: A conjugate pair whose residue |p / (p - conj p)| exceeds this is filtered as a cascade instead.
_MAX_RESIDUE = 500.0


def _dekker_split(v: float) -> tuple[float, float]:
    """``v = hi + lo`` with ``hi`` of at most 26 significant bits, so ``k * hi`` is exact for k < 2^27."""
    c = 134217729.0 * v  # 2^27 + 1
    hi = c - (c - v)
    return hi, v - hi


def _exact_powers(p, k: np.ndarray) -> np.ndarray:
    """``p ** k`` for integer-valued ``k`` (|k| < 2^27), each to a few ulps: ``exp(k L_hi) exp(k L_lo)``
    with ``L = log p = L_hi + L_lo`` split so that ``k L_hi`` is exact."""
    if isinstance(p, complex):
        lr, li = math.log(abs(p)), math.atan2(p.imag, p.real)
        out = np.ones(k.shape, dtype=np.complex128)
        for part_r, part_i in zip(_dekker_split(lr), _dekker_split(li)):
            ang = k * part_i
            out *= np.exp(k * part_r) * (np.cos(ang) + 1j * np.sin(ang))
        return out
    hi, lo = _dekker_split(math.log(abs(p)))
    out = np.exp(k * hi) * np.exp(k * lo)
    if p < 0:
        out[np.mod(k, 2) == 1] *= -1.0
    return out


def _power_table(p, start: int, stop: int) -> np.ndarray:
    """``p ** k`` for ``k = start .. stop - 1`` (start may be negative), as the outer product of two
    small exact tables (so one more rounding at most)."""
    count = stop - start
    tab = max(int(math.isqrt(max(count - 1, 0))) + 1, 1)
    lo = _exact_powers(p, np.arange(tab, dtype=np.float64))
    hi = _exact_powers(p, start + tab * np.arange(-(-count // tab), dtype=np.float64))
    return (hi[:, None] * lo[None, :]).reshape(-1)[:count]


#: Samples (times rows) filtered at a time: the working arrays of all sections stay in the CPU cache.
_CHUNK = 32768


class _FirstOrder:
    """Solver of ``y_k = p y_{k-1} + g c_k`` along the last axis, chunk by chunk (``g`` a constant
    gain folded into the powers).

    The powers of ``p`` for one block are computed once and reused by every chunk and call (e.g.
    the two passes of :func:`sosfiltfilt`).
    """

    def __init__(self, p, gain=1.0):
        self.p = p
        self.gain = gain
        self.is_complex = isinstance(p, complex) or isinstance(gain, complex)
        ap = abs(p)
        if ap == 0.0:
            self.m = 0
            return
        la = abs(math.log(ap))
        m = _CHUNK if la == 0.0 else int(min(_CHUNK, max(1.0, math.floor(_LOG_SPAN / la))))
        self.m = m
        pw = _power_table(p, 0, m + 1)
        self.pw = pw[:m]  # p^k, k = 0..m-1
        self.pinv = _power_table(p, -(m - 1), 1)[::-1] * gain  # g p^-k, k = 0..m-1
        self.pm = complex(pw[m]) if isinstance(p, complex) else float(pw[m])

    def solve(self, c: np.ndarray, y_prev: np.ndarray, real_out: bool = False):
        """Solve for input ``c`` (shape (r, L)) after the value ``y_prev`` (shape (r,)).

        Returns ``(y, y_last)``: the solution (its real part if ``real_out``) and its full last value.
        """
        r, n = c.shape
        m = self.m
        if m == 0:
            y = c * self.gain
            return (y.real.copy() if real_out and np.iscomplexobj(y) else y), y[:, -1].copy()
        if n <= m:
            s = c * self.pinv[:n]
            s[:, 0] += self.p * y_prev
            np.cumsum(s, axis=-1, out=s)
            pw = self.pw[:n]
            y_last = s[:, -1] * pw[-1]
            s *= pw
            return (s.real if real_out and np.iscomplexobj(s) else s), y_last
        # blocks of m, all at once; then chain them by their last values: y_k = p^k (S_k + p y_before)
        nb = -(-n // m)
        cp = np.zeros((r, nb * m), dtype=np.result_type(c, self.pinv))
        cp[:, :n] = c
        s = cp.reshape(r, nb, m)
        s *= self.pinv
        np.cumsum(s, axis=-1, out=s)
        last = (s[:, :, -1] * self.pw[-1]).tolist()
        p, pm = self.p, self.pm
        carry = []
        ends = []
        for row, e in zip(last, np.asarray(y_prev).tolist()):
            out = [0.0] * nb
            for b in range(nb):
                out[b] = p * e
                e = row[b] + pm * e
            carry.append(out)
        s += np.asarray(carry)[:, :, None]
        s *= self.pw
        y = s.reshape(r, nb * m)[:, :n]
        y_last = y[:, -1].copy()
        if real_out and np.iscomplexobj(y):
            y = y.real.copy()
        return y, y_last


class _Section:
    """One second-order section: its FIR numerator, then its all-pole part as first-order stages."""

    def __init__(self, sec: np.ndarray):
        self.b0, self.b1, self.b2, _, self.a1, self.a2 = (float(v) for v in sec)
        self.taps = np.array([self.b0, self.b1, self.b2])  # u_k = b0 x_k + b1 x_{k-1} + b2 x_{k-2}
        a1, a2 = self.a1, self.a2
        self.kind = "fir"
        self.stages: list[_FirstOrder] = []
        if a2 == 0.0:
            if a1 != 0.0:
                self.kind = "real"
                self.stages = [_FirstOrder(-a1)]
            return
        disc = a1 * a1 - 4.0 * a2
        if disc >= 0.0:
            s = math.sqrt(disc)
            p1 = (-a1 - s) / 2 if a1 >= 0 else (-a1 + s) / 2
            p2 = a2 / p1
            self.kind = "real"
            self.stages = [_FirstOrder(p1), _FirstOrder(p2)]
            return
        p = complex(-a1 / 2, math.sqrt(-disc) / 2)
        residue = p / (p - p.conjugate())
        if abs(residue) <= _MAX_RESIDUE:
            self.kind = "pair"
            self.stages = [_FirstOrder(p, 2.0 * residue)]
        else:
            self.kind = "cascade"
            self.stages = [_FirstOrder(p), _FirstOrder(p.conjugate())]


def _sections(sos: np.ndarray) -> tuple:
    """The prepared :class:`_Section` of each row of ``sos`` (read-only after construction),
    cached by value: the live stream filters every batch with the same few designs, and preparing
    a section (its power tables) costs about as much as filtering a minute of samples."""
    sos = np.ascontiguousarray(sos, dtype=np.float64)
    return _sections_cached(sos.shape, sos.tobytes())


@functools.lru_cache(maxsize=32)  # at most about 2 MB each (power tables of up to _CHUNK samples)
def _sections_cached(shape: tuple, data: bytes) -> tuple:
    return tuple(_Section(sec) for sec in np.frombuffer(data, dtype=np.float64).reshape(shape))


class _SectionRun:
    """The state of one section while a signal of ``r`` rows passes through it chunk by chunk."""

    def __init__(self, sec: _Section, r: int, zi: np.ndarray | None):
        self.sec = sec
        self.zi = zi  # (r, 2), injected at samples 0 and 1
        self.x_hist = np.zeros((r, 2))  # x_{k-2}, x_{k-1}
        self.y_hist = np.zeros((r, 2))
        self.w = [np.zeros(r, dtype=complex if st.is_complex else float) for st in sec.stages]
        self.k = 0  # global index of the next sample

    def step(self, x: np.ndarray) -> np.ndarray:
        sec = self.sec
        r, n = x.shape
        xx = np.concatenate((self.x_hist, x), axis=1)
        u = np.empty((r, n))
        for i in range(r):
            u[i] = np.convolve(xx[i], sec.taps, mode="valid")
        if self.zi is not None and self.k < 2:
            for j in range(self.k, min(2, self.k + n)):
                u[:, j - self.k] += self.zi[:, j]
        y = u
        last = len(sec.stages) - 1
        for i, st in enumerate(sec.stages):
            y, self.w[i] = st.solve(y, self.w[i], real_out=(i == last))
        self.x_hist = xx[:, -2:].copy()
        self.y_hist = np.concatenate((self.y_hist, y[:, -2:]), axis=1)[:, -2:]
        self.k += n
        return y

    def final_state(self) -> np.ndarray:
        """The transposed direct-form II state scipy's sosfilt returns after the last sample."""
        sec = self.sec
        x2, x1 = self.x_hist[:, 0], self.x_hist[:, 1]
        y2, y1 = self.y_hist[:, 0], self.y_hist[:, 1]
        zf = np.empty((x1.shape[0], 2))
        zf[:, 1] = sec.b2 * x1 - sec.a2 * y1
        if self.k >= 2:
            z1_prev = sec.b2 * x2 - sec.a2 * y2
        else:
            z1_prev = self.zi[:, 1] if self.zi is not None else 0.0
        zf[:, 0] = sec.b1 * x1 - sec.a1 * y1 + z1_prev
        return zf


def _run_sections(sections, x2, zi3, out=None, chunk_rows=None):
    """Cascade ``x2`` (r, n), n >= 1, through prepared sections from states ``zi3`` (n_sections, r,
    2) or rest, into ``out`` (r, n) if given (it may be a reversed view); returns ``(y, zf)``.
    The signal goes through in chunks of ``max(4096, _CHUNK // chunk_rows)`` samples (default
    ``chunk_rows = r``); each row's result depends on the chunk length only, so rows filtered one
    at a time with the chunk length of a batch give the batch's bits."""
    r, n = x2.shape
    runs = [_SectionRun(sec, r, None if zi3 is None else zi3[i]) for i, sec in enumerate(sections)]
    y = np.empty((r, n)) if out is None else out
    step = max(4096, _CHUNK // (r if chunk_rows is None else chunk_rows))
    for a in range(0, n, step):
        c = x2[:, a:a + step]
        for run in runs:
            c = run.step(c)
        y[:, a:a + step] = c
    return y, np.stack([run.final_state() for run in runs])


def _check_sos(sos) -> np.ndarray:
    try:
        s = np.asarray(sos, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise PdrkitError("'sos' must be a real array of shape (n_sections, 6)") from e
    if s.ndim == 1 and s.size == 6:
        s = s[None, :]
    if s.ndim != 2 or s.shape[1] != 6 or s.shape[0] < 1:
        raise PdrkitError(f"'sos' must have shape (n_sections, 6); got {np.shape(sos)}")
    if not np.all(s[:, 3] == 1):
        raise PdrkitError("'sos' must have a leading denominator coefficient sos[:, 3] of 1")
    if not np.all(np.isfinite(s)):
        raise PdrkitError("'sos' must be finite")
    return s


def _check_x(x, name="x") -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise PdrkitError(f"'{name}' must be a real numeric array") from e
    if a.ndim == 0:
        raise PdrkitError(f"'{name}' must be an array of at least one dimension; got a scalar")
    return a


def _check_axis(axis, ndim) -> int:
    if isinstance(axis, bool) or not isinstance(axis, numbers.Integral) or not -ndim <= axis < ndim:
        raise PdrkitError(f"'axis' must be an integer in [-{ndim}, {ndim}); got {axis!r}")
    return int(axis) % ndim


def sosfilt_zi(sos) -> np.ndarray:
    """Step-response steady state of each section, as ``scipy.signal.sosfilt_zi(sos)``.

    Parameters
    ----------
    sos : array_like, shape (n_sections, 6)

    Returns
    -------
    zi : ndarray, shape (n_sections, 2)
        The transposed-direct-form states for a constant input of 1.
    """
    s = _check_sos(sos)
    zi = np.empty((s.shape[0], 2))
    scale = 1.0
    for i, sec in enumerate(s):
        b, a = sec[:3], sec[3:]
        iminusa = np.eye(2) - np.array([[-a[1], -a[2]], [1.0, 0.0]]).T
        zi[i] = scale * np.linalg.solve(iminusa, b[1:] - a[1:] * b[0])
        scale *= np.sum(b) / np.sum(a)
    return zi


def sosfilt(sos, x, axis=-1, zi=None):
    """Filter ``x`` with cascaded second-order sections, as ``scipy.signal.sosfilt``.

    Parameters
    ----------
    sos : array_like, shape (n_sections, 6)
    x : array_like
        Signal; filtered along ``axis``.
    axis : int
    zi : array_like, optional
        Initial states, shape ``(n_sections, ..., 2, ...)``: ``x``'s shape with ``axis`` replaced by 2.

    Returns
    -------
    y : ndarray
        Same shape as ``x``.
    zf : ndarray
        Final states (only when ``zi`` is given), shaped like ``zi``.
    """
    s = _check_sos(sos)
    a = _check_x(x)
    ax = _check_axis(axis, a.ndim)
    xt = np.moveaxis(a, ax, -1)
    lead = xt.shape[:-1]
    n = xt.shape[-1]
    x2 = np.ascontiguousarray(xt.reshape(-1, n))
    zi3 = None
    if zi is not None:
        want = (s.shape[0],) + a.shape[:ax] + (2,) + a.shape[ax + 1:]
        zarr = np.asarray(zi, dtype=np.float64)
        if zarr.shape != want:
            raise PdrkitError(f"'zi' must have shape {want}; got {zarr.shape}")
        zi3 = np.moveaxis(zarr, ax + 1, -1).reshape(s.shape[0], -1, 2)
    if n == 0:
        y2, zf = x2.copy(), (zi3.copy() if zi3 is not None else None)
    else:
        y2, zf = _run_sections(_sections(s), x2, zi3)
    y = np.moveaxis(y2.reshape(lead + (n,)), -1, ax)
    if zi is None:
        return y
    zf = np.moveaxis(zf.reshape((s.shape[0],) + lead + (2,)), -1, ax + 1)
    return y, zf


def sosfiltfilt(sos, x, axis=-1, padlen=None, *, chunk_rows=None):
    """Zero-phase filtering (forward then backward), as ``scipy.signal.sosfiltfilt(sos, x, axis=axis,
    padtype="odd", padlen=padlen)``.

    The signal is extended at both ends by ``padlen`` samples of odd reflection; each pass starts
    from the sections' step-response state (:func:`sosfilt_zi`) scaled by its first sample.

    Parameters
    ----------
    sos : array_like, shape (n_sections, 6)
    x : array_like
        Signal, filtered along ``axis`` (e.g. ``axis=0`` for an ``(n, 3)`` array).
    axis : int
    padlen : int, optional
        Extension at each end, samples; default ``3 * (2 * n_sections + 1 - min(#(b2 == 0),
        #(a2 == 0)))``.  ``x`` must be longer than ``padlen`` along ``axis``.
    chunk_rows : int, optional
        Filter in the chunks used for this many signals at once (default: the number of signals in
        ``x``): the columns of an ``(n, 3)`` array filtered one at a time with ``chunk_rows=3`` give
        the same bits as the ``(n, 3)`` array filtered at once, with a third of its memory.

    Returns
    -------
    y : ndarray
        Same shape as ``x``.
    """
    s = _check_sos(sos)
    a = _check_x(x)
    ax = _check_axis(axis, a.ndim)
    ns = s.shape[0]
    if padlen is None:
        ntaps = 2 * ns + 1 - min(int((s[:, 2] == 0).sum()), int((s[:, 5] == 0).sum()))
        edge = 3 * ntaps
    else:
        if isinstance(padlen, bool) or not isinstance(padlen, numbers.Integral) or padlen < 0:
            raise PdrkitError(f"'padlen' must be a non-negative integer; got {padlen!r}")
        edge = int(padlen)
    if chunk_rows is not None and (isinstance(chunk_rows, bool) or not isinstance(chunk_rows, numbers.Integral) or chunk_rows < 1):
        raise PdrkitError(f"'chunk_rows' must be a positive integer; got {chunk_rows!r}")
    n = a.shape[ax]
    if n <= edge:
        raise PdrkitError(f"'x' must be longer than padlen = {edge} samples along axis {axis}; it has {n}")
    xt = np.moveaxis(a, ax, -1)
    lead = xt.shape[:-1]
    x2 = xt.reshape(-1, n)
    if edge > 0:
        ext = np.concatenate(
            (
                2 * x2[:, :1] - x2[:, edge:0:-1],
                x2,
                2 * x2[:, -1:] - x2[:, -2:-(edge + 2):-1],
            ),
            axis=1,
        )
    else:
        ext = np.ascontiguousarray(x2)
    ndim = a.ndim
    del x2, xt, a, x  # the extension is a copy (or a contiguous view of the input): the input is freed here unless the caller keeps it
    zi = sosfilt_zi(s)
    sections = _sections(s)
    r, n_ext = ext.shape
    fwd = np.empty((r, n_ext))
    # the forward pass is written time-reversed, ready for the backward pass
    _run_sections(sections, ext, zi[:, None, :] * ext[None, :, :1], out=fwd[:, ::-1], chunk_rows=chunk_rows)
    del ext  # at most two signal-sized arrays during the backward pass (memory of long recordings)
    bwd = np.empty((r, n_ext))
    _run_sections(sections, fwd, zi[:, None, :] * fwd[None, :, :1], out=bwd[:, ::-1], chunk_rows=chunk_rows)
    y = bwd[:, edge:n_ext - edge] if edge > 0 else bwd
    y = y.reshape(lead + (n,))
    return np.moveaxis(y, -1, ax) if ax != ndim - 1 else y


# ----------------------------------------------------------------------------------------------
# Peaks (scipy.signal.find_peaks with height, distance, prominence)
# ----------------------------------------------------------------------------------------------


def _unpack_condition(interval, x, peaks, name):
    """scipy's ``_unpack_condition_args``: a minimum, or a (min, max) pair; arrays are per sample."""
    try:
        imin, imax = interval
    except (TypeError, ValueError):
        imin, imax = (interval, None)
    out = []
    for v in (imin, imax):
        if isinstance(v, np.ndarray):
            if v.size != x.size:
                raise PdrkitError(f"an array bound of '{name}' must have one value per sample of 'x'")
            v = v[peaks]
        out.append(v)
    return out


def _select_by_property(values, pmin, pmax):
    keep = np.ones(values.size, dtype=bool)
    if pmin is not None:
        keep &= pmin <= values
    if pmax is not None:
        keep &= values <= pmax
    return keep


def _select_by_peak_distance(peaks: np.ndarray, priority: np.ndarray, distance) -> np.ndarray:
    """scipy's greedy selection: from the highest peak down, drop every peak closer than ``distance``
    to a kept one (ties in height ordered by ``np.argsort``, as scipy does)."""
    n = peaks.size
    d = math.ceil(distance)
    order = np.argsort(priority)
    lo = np.searchsorted(peaks, peaks - d + 1, side="left")
    hi = np.searchsorted(peaks, peaks + d, side="left")
    idx = np.arange(n)
    crowded = (lo < idx) | (hi > idx + 1)
    keep = bytearray(b"\x01") * n
    lo_l, hi_l = lo.tolist(), hi.tolist()
    for j in order[crowded[order]][::-1].tolist():
        if keep[j]:
            a, b = lo_l[j], hi_l[j]
            if a < j:
                keep[a:j] = bytes(j - a)
            if b > j + 1:
                keep[j + 1:b] = bytes(b - j - 1)
    return np.frombuffer(bytes(keep), dtype=np.uint8).astype(bool)


class _SparseTable:
    """Range queries on a fixed array by doubling tables: ``level[k][j]`` covers ``[j, j + 2^k)``."""

    def __init__(self, values: np.ndarray, argmin_prefer_right: bool | None = None):
        self.values = values
        self.prefer_right = argmin_prefer_right
        if argmin_prefer_right is None:  # range maxima
            levels = [values]
            while (1 << len(levels)) <= values.size:
                half = 1 << (len(levels) - 1)
                prev = levels[-1]
                levels.append(np.maximum(prev[:-half], prev[half:]))
        else:  # position of the range minimum, ties to the right or to the left
            levels = [np.arange(values.size)]
            while (1 << len(levels)) <= values.size:
                half = 1 << (len(levels) - 1)
                prev = levels[-1]
                levels.append(self._better(prev[:-half], prev[half:]))
        self.levels = levels

    def _better(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Of positions ``a`` and ``b``, the one with the lower value; on a tie the right- (or left-)
        most."""
        va, vb = self.values[a], self.values[b]
        if self.prefer_right:
            take_b = (vb < va) | ((vb == va) & (b > a))
        else:
            take_b = (vb < va) | ((vb == va) & (b < a))
        return np.where(take_b, b, a)

    def argmin(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Position of the minimum of ``values[lo..hi]`` (inclusive, lo <= hi)."""
        k = np.frexp((hi - lo + 1).astype(np.float64))[1] - 1
        out = np.empty(lo.size, dtype=np.intp)
        for lev in np.unique(k).tolist():
            sel = k == lev
            tab = self.levels[lev]
            out[sel] = self._better(tab[lo[sel]], tab[hi[sel] - (1 << lev) + 1])
        return out

    def previous_greater(self, i: np.ndarray) -> np.ndarray:
        """For each ``i``, the largest ``j < i`` with ``values[j] > values[i]``, or -1."""
        h = self.values[i]
        pos = i - 1  # values[pos + 1 .. i - 1] <= h so far
        for lev in range(len(self.levels) - 1, -1, -1):
            tab = self.levels[lev]
            start = pos - (1 << lev) + 1
            ok = start >= 0
            ok[ok] = tab[start[ok]] <= h[ok]
            pos = np.where(ok, pos - (1 << lev), pos)
        return pos

    def next_greater(self, i: np.ndarray) -> np.ndarray:
        """For each ``i``, the smallest ``j > i`` with ``values[j] > values[i]``, or ``values.size``."""
        h = self.values[i]
        pos = i + 1
        for lev in range(len(self.levels) - 1, -1, -1):
            tab = self.levels[lev]
            ok = pos < tab.size
            ok[ok] = tab[pos[ok]] <= h[ok]
            pos = np.where(ok, pos + (1 << lev), pos)
        return pos


class _Turns:
    """A 1-D signal seen as runs of equal values, reduced to its turning runs: the local maxima and
    minima of the run sequence, the first and last runs included (they are always one or the other).
    Consecutive turning runs alternate between maximum and minimum."""

    def __init__(self, x: np.ndarray):
        n = x.size
        change = x[1:] != x[:-1]
        if n >= 2 and change.all():  # no plateaus: runs are samples
            up = x[1:] > x[:-1]
            inner = np.flatnonzero(up[1:] != up[:-1]) + 1
            runs = np.concatenate(([0], inner, [n - 1]))
            self.start = self.end = runs
        else:
            bound = np.flatnonzero(change)  # run r ends at bound[r], r = 0..R-2
            if bound.size == 0:  # constant (or one-sample) signal: no turns
                self.start = self.end = self.value = np.zeros(0, dtype=np.intp)
                self.is_max = np.zeros(0, dtype=bool)
                self.peak_turns = self.peaks = np.zeros(0, dtype=np.intp)
                return
            up = x[bound + 1] > x[bound]
            inner = np.flatnonzero(up[1:] != up[:-1]) + 1
            runs = np.concatenate(([0], inner, [bound.size]))
            self.start = np.concatenate(([0], bound[runs[1:] - 1] + 1))
            self.end = np.concatenate((bound[runs[:-1]], [n - 1]))
        self.value = x[self.start]
        self.is_max = np.empty(runs.size, dtype=bool)
        self.is_max[0] = not up[0]
        self.is_max[1:-1] = up[inner - 1]
        self.is_max[-1] = up[-1]
        # interior maxima: scipy's peaks (plateau midpoints, rounded down)
        self.peak_turns = np.flatnonzero(self.is_max[1:-1]) + 1
        self.peaks = (self.start[self.peak_turns] + self.end[self.peak_turns]) // 2

    def prominences(self, peak_turns: np.ndarray):
        """scipy's ``peak_prominences(x, peaks, wlen=None)`` for peaks given by their turning runs.

        scipy walks from each peak to the nearest strictly higher sample on each side and takes the
        lowest sample on the way (the one nearest the peak on ties).  That sample is in one of the
        valleys (minimum runs) between the peak and the nearest strictly higher maximum run, so the
        walk reduces to range queries on the sequence of maxima and the valleys between them.
        """
        if peak_turns.size == 0:
            return np.zeros(0), np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        tmax = np.flatnonzero(self.is_max)  # the maxima among the turns
        nm = tmax.size
        # valley j: the minimum turn just left of maximum j (j = 0..nm-1), or right of the last (nm)
        vturn = np.empty(nm + 1, dtype=np.intp)
        vturn[:nm] = np.maximum(tmax - 1, 0)
        vturn[nm] = min(tmax[-1] + 1, self.is_max.size - 1)
        vval = self.value[vturn].astype(np.float64)
        vval[:nm][tmax == 0] = np.inf
        if tmax[-1] + 1 >= self.is_max.size:
            vval[nm] = np.inf
        which = np.searchsorted(tmax, peak_turns)  # index of each peak among the maxima
        heights = _SparseTable(self.value[tmax].astype(np.float64))
        left_barrier = heights.previous_greater(which)  # -1 if none
        right_barrier = heights.next_greater(which)  # nm if none
        lj = _SparseTable(vval, argmin_prefer_right=True).argmin(left_barrier + 1, which)
        rj = _SparseTable(vval, argmin_prefer_right=False).argmin(which + 1, right_barrier)
        prom = self.value[peak_turns] - np.maximum(vval[lj], vval[rj])
        return prom, self.end[vturn[lj]].astype(np.intp), self.start[vturn[rj]].astype(np.intp)


def find_peaks(x, *, height=None, distance=None, prominence=None):
    """Local maxima of a 1-D signal, as ``scipy.signal.find_peaks(x, height=height,
    distance=distance, prominence=prominence)`` (with ``wlen=None``).

    A peak is a sample (the middle of a plateau, rounded down) with lower neighbours on both sides;
    the first and last samples never are.  Then, in scipy's order: keep peaks at least ``height``
    high; keep peaks at least ``distance`` samples apart, the higher first; compute the prominence
    of the remaining peaks on the whole signal and keep those at least ``prominence``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Finite signal.
    height, prominence : float or (float or None, float or None), optional
        Minimum, or ``(min, max)``, peak height / prominence (units of ``x``).
    distance : float, optional
        Minimum distance between peaks, samples (>= 1).

    Returns
    -------
    peaks : ndarray of intp
        Sample indices, increasing.
    properties : dict
        ``"peak_heights"`` when ``height`` is given; ``"prominences"``, ``"left_bases"``,
        ``"right_bases"`` when ``prominence`` is given -- as scipy returns them.
    """
    a = _check_x(x)
    if a.ndim != 1:
        raise PdrkitError(f"'x' must be a 1-D array; got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise PdrkitError("'x' must be finite (no NaN or infinity)")
    if distance is not None:
        if not isinstance(distance, numbers.Real) or not math.isfinite(distance) or distance < 1:
            raise PdrkitError(f"'distance' must be a finite number of samples >= 1; got {distance!r}")
    turns = _Turns(a)
    peaks = turns.peaks
    peak_runs = turns.peak_turns
    props: dict[str, np.ndarray] = {}
    if height is not None:
        hs = a[peaks]
        hmin, hmax = _unpack_condition(height, a, peaks, "height")
        keep = _select_by_property(hs, hmin, hmax)
        peaks, peak_runs = peaks[keep], peak_runs[keep]
        props["peak_heights"] = hs[keep]
    if distance is not None:
        keep = _select_by_peak_distance(peaks, a[peaks], distance)
        peaks, peak_runs = peaks[keep], peak_runs[keep]
        props = {key: v[keep] for key, v in props.items()}
    if prominence is not None:
        prom, lb, rb = turns.prominences(peak_runs)
        props["prominences"], props["left_bases"], props["right_bases"] = prom, lb, rb
        pmin, pmax = _unpack_condition(prominence, a, peaks, "prominence")
        keep = _select_by_property(prom, pmin, pmax)
        peaks = peaks[keep]
        props = {key: v[keep] for key, v in props.items()}
    return peaks.astype(np.intp, copy=False), props


# ----------------------------------------------------------------------------------------------
# Windows and resampling
# ----------------------------------------------------------------------------------------------


def hann_periodic(n) -> np.ndarray:
    """Periodic Hann window, as ``scipy.signal.get_window("hann", n)``.

    Parameters
    ----------
    n : int
        Window length, samples (>= 1).

    Returns
    -------
    w : ndarray, shape (n,)
    """
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
        raise PdrkitError(f"'n' must be a positive integer window length; got {n!r}")
    n = int(n)
    if n == 1:
        return np.ones(1)
    m = n + 1
    fac = np.linspace(-np.pi, np.pi, m)
    w = np.zeros(m)
    w += 0.5 * np.cos(0 * fac)
    w += 0.5 * np.cos(1 * fac)
    return w[:-1]


def _kaiser_lowpass(numtaps: int, cutoff: float, beta: float) -> np.ndarray:
    """scipy.signal.firwin(numtaps, cutoff, window=("kaiser", beta)) for a low-pass."""
    alpha = 0.5 * (numtaps - 1)
    m = np.arange(0, numtaps, dtype=np.float64) - alpha
    h = 0 + cutoff * np.sinc(cutoff * m)
    h -= 0.0 * np.sinc(0.0 * m)
    h *= np.kaiser(numtaps, beta)
    h /= np.sum(h * np.cos(np.pi * m * 0.0))
    return h


def resample_poly_up(x, up) -> np.ndarray:
    """Upsample by an integer factor with a Kaiser-windowed sinc, as ``scipy.signal.resample_poly(x,
    up, 1)`` (window ``("kaiser", 5.0)``, zero padding beyond the ends).

    Parameters
    ----------
    x : array_like, shape (n,)
    up : int
        Upsampling factor, >= 1.

    Returns
    -------
    y : ndarray, shape (n * up,)
        ``y[k * up] ~ x[k]``; the output rate is ``up`` times the input's.
    """
    if isinstance(up, bool) or not isinstance(up, numbers.Integral) or up < 1:
        raise PdrkitError(f"'up' must be an integer >= 1; got {up!r}")
    up = int(up)
    a = _check_x(x)
    if a.ndim != 1:
        raise PdrkitError(f"'x' must be a 1-D array; got shape {a.shape}")
    if up == 1:
        return a.copy()
    n = a.size
    if n == 0:
        return np.zeros(0)
    half_len = 10 * up
    h = _kaiser_lowpass(2 * half_len + 1, 1.0 / up, 5.0) * up
    # full convolution of the zero-stuffed signal with h, one polyphase branch at a time:
    # full[q * up + phase] = sum_k x[k] h[(q - k) * up + phase]
    rows = n + -(-h.size // up)
    full = np.zeros((rows, up))
    for phase in range(up):
        c = np.convolve(a, h[phase::up])
        full[: c.size, phase] = c
    return full.reshape(-1)[half_len: half_len + n * up].copy()


def cumulative_trapezoid(y, t) -> np.ndarray:
    """``scipy.integrate.cumulative_trapezoid(y, t, axis=0, initial=0)``: the running trapezoid
    integral of ``y`` (shape (n,) or (n, k)) over the times ``t`` (shape (n,)), 0 at the first
    sample (importing scipy.integrate alone costs about 0.5 s)."""
    y = np.asarray(y, dtype=float)
    t = np.asarray(t, dtype=float)
    out = np.zeros_like(y)
    # A block of intervals at a time, the running sum carried into the next block (prepended to its
    # increments, so each sum is the same sequential one): a block's temporaries, not three series.
    for block in row_blocks(max(y.shape[0] - 1, 0)):
        a, b = block.start, block.stop
        dt = t[a + 1:b + 1] - t[a:b]
        inc = 0.5 * (y[a + 1:b + 1] + y[a:b]) * (dt[:, None] if y.ndim == 2 else dt)
        if a == 0:
            np.cumsum(inc, axis=0, out=out[1:b + 1])
        else:
            out[a + 1:b + 1] = np.cumsum(np.concatenate((out[a:a + 1], inc), axis=0), axis=0)[1:]
    return out


def _is_positive_finite(v) -> bool:
    return is_finite_real(v) and v > 0
