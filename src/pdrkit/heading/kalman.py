"""One-state Kalman filter fusing the gyroscope's yaw rate with compass headings (the seed's design, done right).

Model (heading ``theta`` in radians clockwise from north, kept continuous/unwrapped)::

    predict   theta_k^- = theta_{k-1} + u_k * dt_k          u: yaw rate, rad/s (the input)
              P_k^-     = P_{k-1} + q * dt_k                 q: heading random-walk intensity, rad^2/s
    update    nu_k      = wrap(y_k - theta_k^-)              y: compass heading; wrap to (-pi, pi]
              K_k       = P_k^- / (P_k^- + R / w_k)          R: compass heading variance, rad^2;
              theta_k   = theta_k^- + K_k * nu_k             w: weight in [0, 1] (0 = rejected)
              P_k       = (1 - K_k) * P_k^-

The gain is computed from the *prior* covariance ``P_k^-`` (the seed used the posterior of the previous
step, so its gain ignored ``Q``).  ``Q_k = q * dt_k`` is the variance the heading gains over one step:
for white gyro noise of per-sample variance ``s2`` (rad^2/s^2) at ``f`` Hz, ``q = s2 / f``, which is
what :func:`pdrkit.heading.noise.estimate_noise` measures on a still recording.  ``initial_variance_rad2 = inf`` (default)
means the first accepted compass heading sets the heading (gain 1).

Two implementations give the same answer (to rounding, tested to 1e-9 rad):

* :class:`HeadingKalman`: streaming, one ``update()`` per sample;
* :func:`fuse_heading`: batch over arrays, exactly reformulated for numpy.  The covariance recursion
  does not depend on the data; on a uniform time grid with accept/reject weights it has a closed form
  per run of accepted updates (a Moebius map with two fixed points), evaluated for all runs at once
  from one table of ``rho^j``.  Given the gains, the state recursion is linear
  (``theta_k = a_k theta_{k-1} + c_k``) once the compass is unwrapped relative to the prediction; it
  is solved in cache-sized chunks with cumulative products (``theta_k = Phi_k (theta_s + sum c_j /
  Phi_j)``), and each chunk's unwrapping is checked against its solution and corrected where an
  innovation falls outside (-pi, pi] (usually never).  Non-uniform ``dt`` or fractional weights use
  an exact per-sample loop for the gains only.

Defaults (:data:`DEFAULT_PROCESS_NOISE_RAD2PS`, :data:`DEFAULT_COMPASS_VARIANCE_RAD2`) are for a hand-held
phone while walking, where the compass errors are dominated by tilt errors and local disturbances rather
than sensor noise: q = (1 deg)^2 per second, R = (10 deg)^2.  At 50 Hz these give a steady-state gain of
0.014 (compass time constant about 1.4 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._dsp import sosfilt
from ..angles import TWO_PI, wrap_pi
from ..arrays import true_runs
from ..errors import PdrkitError

__all__ = [
    "HeadingKalmanSettings",
    "HeadingKalman",
    "fuse_heading",
    "DEFAULT_PROCESS_NOISE_RAD2PS",
    "DEFAULT_COMPASS_VARIANCE_RAD2",
]

#: Default heading random-walk intensity q: (1 deg)^2 per second, in rad^2/s.
DEFAULT_PROCESS_NOISE_RAD2PS = math.radians(1.0) ** 2
#: Default variance of one compass heading R: (10 deg)^2, in rad^2.
DEFAULT_COMPASS_VARIANCE_RAD2 = math.radians(10.0) ** 2

#: Relative tolerance for treating a time grid as uniform in the batch fast path.
_UNIFORM_RTOL = 1e-9
#: Block boundary for the cumulative-product solver: products stay above exp(-_LOG_FLOOR).
_LOG_FLOOR = 600.0


@dataclass(frozen=True)
class HeadingKalmanSettings:
    """Noise parameters of the heading filter.

    Parameters
    ----------
    process_noise_rad2ps : float
        q >= 0, heading random-walk intensity, rad^2/s; the prediction adds ``Q = q * dt``.
    compass_variance_rad2 : float
        R > 0, variance of one compass heading measurement, rad^2.
    initial_variance_rad2 : float
        P0 > 0, variance of the initial heading, rad^2; ``inf`` (default): the first accepted compass
        heading sets it.
    """

    process_noise_rad2ps: float = DEFAULT_PROCESS_NOISE_RAD2PS
    compass_variance_rad2: float = DEFAULT_COMPASS_VARIANCE_RAD2
    initial_variance_rad2: float = math.inf

    def __post_init__(self) -> None:
        q, r, p0 = self.process_noise_rad2ps, self.compass_variance_rad2, self.initial_variance_rad2
        if not (isinstance(q, (int, float)) and math.isfinite(q) and q >= 0):
            raise PdrkitError(f"'process_noise_rad2ps' must be a finite number >= 0 rad^2/s; got {q!r}")
        if not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise PdrkitError(f"'compass_variance_rad2' must be a finite number > 0 rad^2; got {r!r}")
        if not (isinstance(p0, (int, float)) and not math.isnan(p0) and p0 > 0):
            raise PdrkitError(f"'initial_variance_rad2' must be > 0 rad^2 (inf allowed); got {p0!r}")
        object.__setattr__(self, "process_noise_rad2ps", float(q))
        object.__setattr__(self, "compass_variance_rad2", float(r))
        object.__setattr__(self, "initial_variance_rad2", float(p0))

    def steady_state(self, dt_s: float) -> tuple[float, float]:
        """Steady-state gain and posterior variance (rad^2) for updates every ``dt_s`` seconds.

        Parameters
        ----------
        dt_s : float
            Time between compass updates, s (``Q = q * dt_s``).

        Returns
        -------
        gain : float
            Kalman gain K (dimensionless, in [0, 1)); 0 when q = 0.
        variance_rad2 : float
            Posterior heading variance after an update, rad^2 (``K * R``); 0 when q = 0.
        """
        Q, R = self.process_noise_rad2ps * float(dt_s), self.compass_variance_rad2
        if Q == 0:
            return 0.0, 0.0
        p1 = 2.0 * Q * R / (Q + math.sqrt(Q * Q + 4.0 * Q * R))
        return p1 / R, p1

    def time_constant_s(self, dt_s: float) -> float:
        """Time constant of the compass correction at steady state, seconds (inf if q = 0).

        Parameters
        ----------
        dt_s : float
            Time between compass updates, s.

        Returns
        -------
        float
            ``-dt_s / ln(1 - K)`` with K the steady-state gain (:meth:`steady_state`), s: the time
            over which a heading error decays by a factor e.
        """
        k, _ = self.steady_state(dt_s)
        return math.inf if k <= 0 else -float(dt_s) / math.log1p(-k) if k < 1 else 0.0

    def to_dict(self) -> dict:
        return {
            "process_noise_rad2ps": self.process_noise_rad2ps,
            "compass_variance_rad2": self.compass_variance_rad2,
            "initial_variance_rad2": None if math.isinf(self.initial_variance_rad2) else self.initial_variance_rad2,
        }


class HeadingKalman:
    """Streaming heading filter: call :meth:`update` once per sample.

    Parameters
    ----------
    settings : HeadingKalmanSettings, optional
    initial_heading_rad : float
        Heading before the first update (used until a compass heading is accepted when
        ``initial_variance_rad2`` is inf; a relative heading if none ever is).

    Attributes
    ----------
    heading_rad : float
        Current heading, rad clockwise from north, continuous (not wrapped).
    variance_rad2 : float
        Current posterior variance (inf until the first accepted compass heading, by default).
    gain : float
        Gain of the last update (0 if the compass was absent or rejected).
    """

    def __init__(self, settings: HeadingKalmanSettings | None = None, *, initial_heading_rad: float = 0.0):
        self.settings = settings if settings is not None else HeadingKalmanSettings()
        if not math.isfinite(initial_heading_rad):
            raise PdrkitError(f"'initial_heading_rad' must be finite; got {initial_heading_rad!r}")
        self.heading_rad = float(initial_heading_rad)
        self.variance_rad2 = self.settings.initial_variance_rad2
        self.gain = 0.0
        self._q = self.settings.process_noise_rad2ps
        self._r = self.settings.compass_variance_rad2

    def update(self, yaw_rate_radps: float, dt_s: float, compass_rad: float | None = None, compass_weight: float = 1.0) -> float:
        """Advance by ``dt_s`` with the yaw rate, then correct with a compass heading.

        Parameters
        ----------
        yaw_rate_radps : float
            Mean rate of change of heading over the step, rad/s, positive clockwise.
        dt_s : float
            Step, seconds, >= 0.
        compass_rad : float or None
            Compass heading, rad clockwise from north (any branch); None or nan: no update.
        compass_weight : float
            In [0, 1]: the measurement variance is ``R / compass_weight``; 0 rejects it.

        Returns
        -------
        float
            The posterior heading, rad, continuous.
        """
        if not dt_s >= 0:
            raise PdrkitError(f"'dt_s' must be >= 0 s; got {dt_s!r}")
        if not 0.0 <= compass_weight <= 1.0:
            raise PdrkitError(f"'compass_weight' must be in [0, 1]; got {compass_weight!r}")
        theta = self.heading_rad + yaw_rate_radps * dt_s
        p = self.variance_rad2 + self._q * dt_s
        k = 0.0
        if compass_rad is not None and compass_weight > 0 and math.isfinite(compass_rad):
            r = self._r / compass_weight
            nu = math.pi - math.fmod(math.pi - (compass_rad - theta), TWO_PI)
            if nu > math.pi:  # fmod keeps the sign of its argument
                nu -= TWO_PI
            elif nu <= -math.pi:
                nu += TWO_PI
            k = 1.0 if math.isinf(p) else p / (p + r)
            theta += k * nu
            p = k * r
        self.heading_rad, self.variance_rad2, self.gain = theta, p, k
        return theta


def fuse_heading(t_s, yaw_rate_radps, compass_rad, *, settings: HeadingKalmanSettings | None = None, valid=None, initial_heading_rad: float = 0.0) -> np.ndarray:
    """Batch heading filter; the same result as :class:`HeadingKalman` fed sample by sample.

    Equivalent to::

        kf = HeadingKalman(settings, initial_heading_rad=initial_heading_rad)
        out = [kf.update(yaw_rate_radps[k], t_s[k] - t_s[k - 1] if k else 0.0,
                         compass_rad[k], float(valid[k])) for k in range(n)]

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Sample times, seconds, non-decreasing.
    yaw_rate_radps : array_like, shape (n,)
        Mean heading rate over ``(t_{k-1}, t_k]``, rad/s, positive clockwise (element 0 unused).
    compass_rad : array_like, shape (n,)
        Compass headings, rad clockwise from north, any branch; nan where there is none.
    settings : HeadingKalmanSettings, optional
    valid : array_like of bool or float in [0, 1], shape (n,), optional
        Compass weights: False/0 rejects the update (e.g. magnetic disturbance); default all True.
    initial_heading_rad : float

    Returns
    -------
    ndarray, shape (n,)
        Heading, rad clockwise from north, continuous (unwrapped).
    """
    settings = settings if settings is not None else HeadingKalmanSettings()
    t, u, y, w = _validate_batch(t_s, yaw_rate_radps, compass_rad, valid)
    n = t.shape[0]
    if n == 0:
        return np.empty(0)
    if not math.isfinite(initial_heading_rad):
        raise PdrkitError(f"'initial_heading_rad' must be finite; got {initial_heading_rad!r}")
    # Series-long arrays are made in place where they can be (memory of long recordings; the same
    # numbers): the steps overwrite the intervals once the gains are made, the weights are masked in
    # their own copy, and the solver makes 1 - K a chunk at a time.
    dt = np.empty(n)
    dt[0] = 0.0
    np.subtract(t[1:], t[:-1], out=dt[1:])
    w[~np.isfinite(y)] = 0.0
    K = _gains(dt, w, settings)
    accepted = w > 0
    del w
    step = np.multiply(u, dt, out=dt)
    del dt
    step[0] = 0.0
    return _solve_state(step, y, K, accepted, float(initial_heading_rad))


def _validate_batch(t_s, yaw_rate_radps, compass_rad, valid):
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1:
        raise PdrkitError(f"'t_s' must be a 1-D array; got shape {t.shape}")
    n = t.shape[0]
    u = np.asarray(yaw_rate_radps, dtype=float)
    y = np.asarray(compass_rad, dtype=float)
    for name, a in (("yaw_rate_radps", u), ("compass_rad", y)):
        if a.shape != (n,):
            raise PdrkitError(f"'{name}' must have shape ({n},) like 't_s'; got {a.shape}")
    if not np.all(np.isfinite(t)):
        raise PdrkitError("'t_s' has non-finite values")
    if n > 1 and np.any(np.diff(t) < 0):
        raise PdrkitError("'t_s' must be non-decreasing")
    if n > 1 and not np.all(np.isfinite(u[1:])):
        raise PdrkitError("'yaw_rate_radps' has non-finite values")
    if valid is None:
        w = np.ones(n)
    else:
        w = np.array(valid, dtype=float)  # a copy: the caller's weights are masked in it
        if w.shape != (n,):
            raise PdrkitError(f"'valid' must have shape ({n},) like 't_s'; got {w.shape}")
        if not np.all((w >= 0) & (w <= 1)):
            raise PdrkitError("'valid' must be booleans or weights in [0, 1]")
    return t, u, y, w


def _gains(dt: np.ndarray, w: np.ndarray, s: HeadingKalmanSettings) -> np.ndarray:
    """Kalman gains K_k (0 where the compass is rejected); data-independent."""
    n = dt.shape[0]
    q, R, p0 = s.process_noise_rad2ps, s.compass_variance_rad2, s.initial_variance_rad2
    acc = w[1:] > 0
    binary = not bool(np.any((w[1:] != 1.0) & acc)) and w[0] in (0.0, 1.0)  # (no copy of the accepted weights)
    uniform = True
    if n > 2:
        d = dt[1:]
        # The mean step (not the median: a partial sort costs more than the rest of the filter).
        med = float(np.mean(d)) if binary else 0.0
        lo, hi = float(d.min()), float(d.max())
        uniform = med > 0 and max(hi - med, med - lo) <= _UNIFORM_RTOL * med
    elif n == 2:
        med = float(dt[1])
    else:
        med = 0.0
    if not (binary and uniform) or n < 2:
        return _gains_loop(dt, w, q, R, p0)

    K = np.zeros(n)
    # Sample 0: no prediction.
    if w[0] > 0:
        K[0] = 1.0 if math.isinf(p0) else p0 / (p0 + R)
        p_prev = K[0] * R
    else:
        p_prev = p0
    Q = q * med
    if not acc.any():
        return K
    # Runs of accepted updates among samples 1..n-1 (indices into the full arrays).
    starts, ends = true_runs(acc)
    starts += 1
    ends += 1  # exclusive
    lengths = ends - starts
    if Q == 0.0:
        return _gains_q0(K, starts, lengths, p_prev, R)
    sq = math.sqrt(Q * Q + 4.0 * Q * R)
    p1 = 2.0 * Q * R / (Q + sq)  # attracting fixed point (steady-state posterior variance)
    p2 = -0.5 * (Q + sq)  # repelling fixed point (negative)
    log_rho = math.log1p(-(2.0 * p1 + Q) / (R + Q + p1))
    k_ss = p1 / R
    # Steps after which a run is at steady state to machine precision (|C| < 1 always).
    conv = (math.log(1e-17) + math.log(p1 / (p1 - p2))) / log_rho
    j_conv = int(math.ceil(conv)) + 1 if math.isfinite(conv) and conv > 0 else 1
    # e_j = rho^j - 1 for j = 1..j_max, one table for every run.
    j_max = min(int(lengths.max()), j_conv)
    e_tab = np.expm1(np.arange(1, j_max + 1) * log_rho)
    g_run = _run_entry_ratios(starts, lengths, p_prev, Q, p1, p2, log_rho, e_tab.tolist(), j_max)
    # Per sample j = 1..L of each run (only the first j_conv; later ones are at steady state):
    # P_j = p1 + (p1 - p2) c (1 + e_j) / (1 - c - c e_j), i.e. K_j = k_ss + A rho_j / (g - e_j)
    # with rho_j = 1 + e_j, A = (p1 - p2) / R and g = (1 - c) / c per run.
    short = np.minimum(lengths, j_conv)
    K[1:] = acc
    K[1:] *= k_ss
    e1 = e_tab + 1.0
    ends_cum = np.cumsum(short)
    r0, n_runs = 0, short.shape[0]
    while r0 < n_runs:  # runs a block of about _GAIN_BLOCK samples at a time (memory; the same numbers)
        done = int(ends_cum[r0 - 1]) if r0 else 0
        r1 = min(max(int(np.searchsorted(ends_cum, done + _GAIN_BLOCK, "right")), r0 + 1), n_runs)
        sh = short[r0:r1]
        first = np.cumsum(sh) - sh
        j0 = np.arange(int(ends_cum[r1 - 1]) - done) - np.repeat(first, sh)  # j - 1
        idx = j0 + np.repeat(starts[r0:r1], sh)
        den = np.repeat(g_run[r0:r1], sh)
        den -= e_tab[j0]
        val = e1[j0]
        val /= den
        val *= (p1 - p2) / R
        val += k_ss
        K[idx] = val
        r0 = r1
    return K


def _run_entry_ratios(starts, lengths, p_prev, Q, p1, p2, log_rho, e_list, j_max) -> np.ndarray:
    """Per run of accepted updates, ``g = (1 - c) / c`` of the covariance entering it: the covariance
    chains through the previous runs and the prediction-only gaps between them (scalar work per run)."""
    g_run = np.empty(starts.shape[0])
    gap_prev_end = 0  # index of the last processed sample
    for i, (s0, L) in enumerate(zip(starts.tolist(), lengths.tolist())):
        p_before = p_prev + Q * (s0 - 1 - gap_prev_end)  # prediction-only steps since the last sample done
        if math.isinf(p_before):
            c, omc = 1.0, 0.0
        else:
            c = (p_before - p1) / (p_before - p2)
            omc = (p1 - p2) / (p_before - p2)
        g_run[i] = omc / c if c != 0.0 else math.inf
        # posterior variance after L accepted updates
        e = e_list[L - 1] if L <= j_max else math.expm1(L * log_rho)
        p_prev = p1 + (p1 - p2) * (c * (1.0 + e)) / (omc - c * e)
        gap_prev_end = s0 + L - 1
    return g_run


def _gains_q0(K, starts, lengths, p_prev, R):
    """q = 0: information adds up, 1/P_k = 1/P_start + j/R."""
    info_prev = 0.0 if math.isinf(p_prev) else 1.0 / p_prev
    for s0, L in zip(starts.tolist(), lengths.tolist()):
        j = np.arange(1, L + 1)
        P = 1.0 / (info_prev + j / R)
        K[s0 : s0 + L] = P / R
        info_prev = info_prev + L / R
    return K


def _gains_loop(dt, w, q, R, p0) -> np.ndarray:
    n = dt.shape[0]
    K = np.zeros(n)
    p = p0
    dtl, wl = dt.tolist(), w.tolist()
    for k in range(n):
        p += q * dtl[k]
        wk = wl[k]
        if wk > 0:
            r = R / wk
            g = 1.0 if math.isinf(p) else p / (p + r)
            K[k] = g
            p = g * r
    return K


#: Samples per chunk of the state solver: small enough that a chunk's temporaries stay in cache.
_CHUNK = 8192
#: Samples per block of the gains' transients (whole runs of accepted updates; a run longer than
#: this is a block of its own).
_GAIN_BLOCK = 262144
#: Cumulative products below this (exp(-_LOG_FLOOR)) start a new block of the recurrence.
_PHI_FLOOR = math.exp(-_LOG_FLOOR)
#: At most this many unwrapping corrections before the exact per-sample loop takes over.
_MAX_FIXES = 200


def _solve_state(step, y, K, accepted, x_init) -> np.ndarray:
    """theta_k = (1-K_k)(theta_{k-1} + step_k) + K_k z_k, z = compass unwrapped about the prediction.

    Solved chunk by chunk (``_CHUNK`` samples, so the temporaries stay in cache).  In each chunk z
    starts as the compass wrapped about the gyro dead reckoning from the previous chunk's last
    heading; after solving, z is right where the innovation z - prior lies in (-pi, pi].  At the
    first accepted sample where it does not, that sample and every later one in the chunk are
    re-wrapped about the current prior and the chunk is solved again from there (each pass fixes at
    least one sample; after ``_MAX_FIXES`` the exact per-sample loop finishes the job).
    """
    n = step.shape[0]
    x = np.empty(n)
    if not accepted.any():
        np.cumsum(step, out=x)
        x += x_init
        return x
    all_accepted = bool(accepted.all())
    a_buf = np.empty(min(_CHUNK, n))
    x_prev = x_init
    fixes = 0
    pos = 0
    buf = np.empty(min(_CHUNK, n))
    while pos < n:
        end = min(pos + _CHUNK, n)
        m = end - pos
        a = np.subtract(1.0, K[pos:end], out=a_buf[:m])
        # First guess: wrapped about the gyro dead reckoning from the last solved heading.
        gd = np.cumsum(step[pos:end])
        gd += x_prev
        z = y[pos:end] - gd
        _wrap_fast(z)
        z += gd
        if not all_accepted:
            z[~accepted[pos:end]] = 0.0  # unused (K = 0), but keep nan out of the products
        s = 0
        skip = -1
        while True:
            c = z[s:] * K[pos + s : end]
            c += a[s:] * step[pos + s : end]
            _recurrence_chunk(a[s:], c, x_prev, x[pos + s : end])
            # innovation z_k - (x_{k-1} + step_k)
            innov = buf[: m - s]
            innov[0] = z[s] - x_prev - step[pos + s]
            np.subtract(z[s + 1 :], x[pos + s : end - 1], out=innov[1:])
            innov[1:] -= step[pos + s + 1 : end]
            np.abs(innov, out=innov)
            cand = innov >= math.pi
            if not all_accepted:
                cand &= accepted[pos + s : end]
            if skip == s:
                cand[0] = False
            if not cand.any():
                break
            # Exact test on the candidates: valid innovations are in (-pi, pi].
            ci = np.flatnonzero(cand) + s
            prior_c = x[pos + ci - 1] + step[pos + ci]
            if ci[0] == 0:
                prior_c[0] = x_prev + step[pos]
            iv = z[ci] - prior_c
            bad = ci[(iv > math.pi) | (iv <= -math.pi)]
            if not bad.size:
                break
            b = int(bad[0])
            if fixes >= _MAX_FIXES:
                xb = float(x[pos + b - 1]) if pos + b > 0 else x_init
                return _solve_loop(step, y, K, accepted, x, pos + b, xb)
            fixes += 1
            if b > 0:
                x_prev = float(x[pos + b - 1])
            # Re-wrap this sample and all later ones about the prior of the current solution.
            pr = np.empty(m - b)
            pr[0] = x_prev
            pr[1:] = x[pos + b : end - 1]
            pr += step[pos + b : end]
            zz = y[pos + b : end] - pr
            zz = wrap_pi(zz)
            zz += pr
            if not all_accepted:
                zz[~accepted[pos + b : end]] = 0.0
            z[b:] = zz
            s = skip = b
        x_prev = float(x[end - 1])
        pos = end
    return x


def _wrap_fast(v: np.ndarray) -> None:
    """In place: v - 2 pi round(v / 2 pi), in [-pi, pi] (a first guess; the solver checks the branch)."""
    r = v * (1.0 / TWO_PI)
    np.rint(r, out=r)
    r *= TWO_PI
    v -= r


def _solve_loop(step, y, K, accepted, x, start, th):
    """Pathological inputs: the exact per-sample loop from ``start`` (heading ``th`` before it)."""
    for k in range(start, step.shape[0]):
        th = th + step[k]
        if accepted[k]:
            th = th + K[k] * float(wrap_pi(y[k] - th))
        x[k] = th
    return x


def _recurrence_chunk(a: np.ndarray, c: np.ndarray, x_prev: float, out: np.ndarray) -> None:
    """x_k = a_k x_{k-1} + c_k, a_k in [0, 1], on one chunk: x_k = Phi_k (x_s + sum_j c_j / Phi_j).

    Phi is the cumulative product of a from the block start; a block ends before Phi would drop
    below exp(-600) (so c / Phi stays finite).  If that happens within a short distance, the chunk
    is handed to :func:`_linear_recurrence` (constant-coefficient runs as one IIR filter).
    """
    n = a.shape[0]
    s = 0
    while s < n:
        xs = a[s] * x_prev + c[s]
        out[s] = xs
        if s + 1 < n:
            phi = np.cumprod(a[s + 1 :])
            if phi[-1] < _PHI_FLOOR:
                m = int(np.searchsorted(phi[::-1], _PHI_FLOOR, side="left"))  # how many are below
                e = n - m  # phi[: e - s - 1] >= floor
                if e - s < 256:
                    out[s:] = _linear_recurrence(a[s:], c[s:], x_prev)
                    return
                phi = phi[: e - s - 1]
            else:
                e = n
            r = c[s + 1 : e] / phi
            np.cumsum(r, out=r)
            r += xs
            r *= phi
            out[s + 1 : e] = r
            x_prev = float(out[e - 1])
            s = e
        else:
            s = n


#: Runs of constant coefficient at least this long are solved as one IIR filter (``pdrkit._dsp.sosfilt``, equal to scipy.signal.lfilter to rounding).
_MIN_IIR_RUN = 64


def _linear_recurrence(a: np.ndarray, c: np.ndarray, x_prev: float) -> np.ndarray:
    """x_k = a_k x_{k-1} + c_k with a_k in [0, 1].

    Runs of constant ``a`` (steady-state gain, or 1 where the compass is rejected) are solved with
    ``lfilter``/``cumsum``; the transients between them by blocks of cumulative products.
    """
    n = a.shape[0]
    out = np.empty(n)
    if n == 0:
        return out
    starts = np.flatnonzero(a[1:] != a[:-1]) + 1
    bounds = np.concatenate([[0], starts, [n]])
    lengths = np.diff(bounds)
    long_runs = np.flatnonzero(lengths >= _MIN_IIR_RUN)
    pos = 0
    for r in long_runs.tolist():
        s0, e0 = int(bounds[r]), int(bounds[r + 1])
        if s0 > pos:
            x_prev = _recurrence_blocks(a[pos:s0], c[pos:s0], x_prev, out[pos:s0])
        x_prev = _recurrence_constant(float(a[s0]), c[s0:e0], x_prev, out[s0:e0])
        pos = e0
    if pos < n:
        _recurrence_blocks(a[pos:], c[pos:], x_prev, out[pos:])
    return out


def _recurrence_constant(a: float, c: np.ndarray, x_prev: float, out: np.ndarray) -> float:
    if a == 1.0:
        np.cumsum(c, out=out)
        out += x_prev
    elif a == 0.0:
        out[:] = c
    else:
        # lfilter([1], [1, -a], c, zi=[a x_prev]) as one first-order section (numpy only).
        out[:], _ = sosfilt([[1.0, 0.0, 0.0, 1.0, -a, 0.0]], c, zi=[[a * x_prev, 0.0]])
    return float(out[-1])


def _recurrence_blocks(a: np.ndarray, c: np.ndarray, x_prev: float, out: np.ndarray) -> float:
    """Variable coefficients: x_k = Phi_k (x_s + sum c_j / Phi_j) within blocks where Phi > exp(-600)."""
    n = a.shape[0]
    with np.errstate(divide="ignore"):
        la = np.where(a > 0, np.log(np.where(a > 0, a, 1.0)), -10.0 * _LOG_FLOOR)
    neg_cum = -np.cumsum(la)  # non-decreasing
    s = 0
    while s < n:
        e = int(np.searchsorted(neg_cum, neg_cum[s] + _LOG_FLOOR, side="right"))
        e = max(e, s + 1)
        xs = a[s] * x_prev + c[s]
        out[s] = xs
        if e > s + 1:
            phi = np.cumprod(a[s + 1 : e])
            out[s + 1 : e] = phi * (xs + np.cumsum(c[s + 1 : e] / phi))
        x_prev = float(out[e - 1])
        s = e
    return x_prev
