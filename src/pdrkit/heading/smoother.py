"""Kalman filter and Rauch-Tung-Striebel smoother over the state [heading, yaw bias].

The gyroscope's yaw rate is the input, one or more absolute heading streams (compass, the phone's
orientation, a building-direction prior) are measurements with per-sample variances.  The model, on
any time grid ``t_k`` (``dt_k = t_{k+1} - t_k``)::

    heading_{k+1} = heading_k + gyro_delta_k - bias_k * dt_k + w_h      (rad)
    bias_{k+1}    = bias_k + w_b                                       (rad/s)
    z_{j,k}       = heading_k + v_{j,k},   var(v_{j,k}) = var_{j,k}    (rad; inf: no measurement)

``gyro_delta_k`` is the integral of the measured yaw rate over the interval (rad), ``w_h`` a white
heading noise of intensity ``heading_noise_rad2ps`` and ``w_b`` a bias random walk of intensity
``bias_walk_rad2ps3``, discretised exactly (``Q = [[q_h dt + q_t |gyro_delta| + q_b dt^3/3, -q_b dt^2/2],
[-q_b dt^2/2, q_b dt]]``), plus ``turn_noise_rad2prad`` (``q_t``) per radian turned.  Headings are unwrapped (continuous); every innovation is wrapped to (-pi, pi], so a
measurement near +-pi is used correctly whatever the number of turns already made.

:func:`smooth_heading` runs the causal filter forward (what a live mode can do) and the RTS smoother
backward (what a whole recording allows: a trusted stretch later corrects the heading before it);
:class:`HeadingBiasFilter` is the same filter one sample at a time, and the batch forward pass calls
the very same update, so the two agree to the last bit (tested).

The loops are plain Python over scalars: run them on a coarse grid (a few Hz; the correction to the
integrated gyroscope is slow) and interpolate the correction back (:func:`bin_measurements`).
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass

import numpy as np

from ..errors import PdrkitError

__all__ = ["SmootherSettings", "HeadingBiasFilter", "HeadingSmoothing", "smooth_heading", "bin_measurements"]

_TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    """Wrap one angle to (-pi, pi]."""
    return a - _TWO_PI * math.floor((a + math.pi) / _TWO_PI) if not -math.pi < a <= math.pi else a


def _positive(name: str, v, *, zero_ok: bool = False, inf_ok: bool = False) -> None:
    ok = isinstance(v, (int, float)) and not math.isnan(v) and (v >= 0 if zero_ok else v > 0)
    if ok and math.isinf(v) and not inf_ok:
        ok = False
    if not ok:
        raise PdrkitError(f"'{name}' must be a {'non-negative' if zero_ok else 'positive'} number; got {v!r}")


@dataclass(frozen=True)
class SmootherSettings:
    """Noise model of :func:`smooth_heading`.

    Parameters
    ----------
    heading_noise_rad2ps : float
        Intensity of the white heading noise (the gyroscope's angle random walk squared), rad^2/s.
    turn_noise_rad2prad : float
        Heading variance added per radian the gyroscope turns, rad^2/rad: scale-factor, misalignment and
        tilt errors grow with rotation, not with time (a still phone gains none).
    bias_walk_rad2ps3 : float
        Intensity of the yaw-bias random walk, rad^2/s^3: over ``T`` s the bias changes by
        ``sqrt(bias_walk_rad2ps3 * T)`` rad/s (default: 0.5 deg/s per minute, as ``HeadingSettings``).  0: a constant bias.
    initial_bias_var_rad2ps2 : float
        Prior variance of the yaw bias left after the still-period estimate, (rad/s)^2.  0: the bias is
        held at ``initial_bias_radps`` (with ``bias_walk_rad2ps3 = 0``: a heading-only filter).
    initial_heading_var_rad2 : float
        Prior variance of the initial heading, rad^2; inf: unknown (the first measurement sets it).
    still_bias_sd_radps : float
        Where the phone is known to be still (``still=`` of :func:`smooth_heading`), the yaw bias is
        measured as 0 (the still-period mean is already removed) with this standard deviation, rad/s: a
        zero angular-rate update, so a still phone keeps its heading instead of following the compass.
    """

    heading_noise_rad2ps: float = math.radians(0.1) ** 2
    turn_noise_rad2prad: float = math.radians(1.0) ** 2
    bias_walk_rad2ps3: float = math.radians(0.5) ** 2 / 60.0
    initial_bias_var_rad2ps2: float = math.radians(0.5) ** 2
    initial_heading_var_rad2: float = math.inf
    still_bias_sd_radps: float = math.radians(0.01)

    def __post_init__(self) -> None:
        _positive("heading_noise_rad2ps", self.heading_noise_rad2ps, zero_ok=True)
        _positive("turn_noise_rad2prad", self.turn_noise_rad2prad, zero_ok=True)
        _positive("bias_walk_rad2ps3", self.bias_walk_rad2ps3, zero_ok=True)
        _positive("initial_bias_var_rad2ps2", self.initial_bias_var_rad2ps2, zero_ok=True)
        _positive("initial_heading_var_rad2", self.initial_heading_var_rad2, inf_ok=True)
        _positive("still_bias_sd_radps", self.still_bias_sd_radps)


#: Stand-in for an infinite initial heading variance, rad^2: large against any measurement
#: variance (the first gain is 1 - 1e-8 for a (10 deg)^2 compass), small enough for double precision.
_UNKNOWN_VAR_RAD2 = 1e6


class HeadingBiasFilter:
    """The causal filter, one step at a time: ``predict(dt_s, gyro_delta_rad)`` then
    ``update(z_rad, var_rad2)`` for each measurement of the new instant.

    Attributes ``heading_rad`` (unwrapped), ``bias_radps`` and ``covariance`` (2 x 2) give the state.
    """

    def __init__(self, settings: SmootherSettings | None = None, *, initial_heading_rad: float = 0.0,
                 initial_bias_radps: float = 0.0) -> None:
        self.settings = settings if settings is not None else SmootherSettings()
        if not isinstance(self.settings, SmootherSettings):
            raise PdrkitError(f"'settings' must be a SmootherSettings; got {type(self.settings).__name__}")
        p0 = self.settings.initial_heading_var_rad2
        self._x = [float(initial_heading_rad), float(initial_bias_radps)]
        self._p = [_UNKNOWN_VAR_RAD2 if math.isinf(p0) else float(p0), 0.0, self.settings.initial_bias_var_rad2ps2]

    @property
    def heading_rad(self) -> float:
        return self._x[0]

    @property
    def bias_radps(self) -> float:
        return self._x[1]

    @property
    def covariance(self) -> np.ndarray:
        a, b, c = self._p
        return np.array([[a, b], [b, c]])

    def predict(self, dt_s: float, gyro_delta_rad: float, *, still: bool = False) -> None:
        """Propagate over ``dt_s`` seconds in which the gyroscope turned by ``gyro_delta_rad``
        (``still``: the phone was still, so the heading gained no process noise).

        The heading moves by ``gyro_delta_rad - bias_radps * dt_s``; its variance grows by the
        settings' heading noise (per second and per radian turned) and the bias random walk.

        Parameters
        ----------
        dt_s : float
            Time since the last instant, s.
        gyro_delta_rad : float
            Integrated gyroscope heading change over ``dt_s``, rad clockwise.
        still : bool
            The phone was still over ``dt_s``: no heading process noise (the bias still walks).

        Returns
        -------
        None
            The state (``heading_rad``, ``bias_radps``, ``covariance``) is updated in place.
        """
        self._x, self._p = _predict(self._x, self._p, float(dt_s), float(gyro_delta_rad), self.settings, still)

    def update(self, z_rad: float, var_rad2: float) -> None:
        """Fuse one absolute heading ``z_rad`` of variance ``var_rad2`` (inf or NaN heading: ignored).

        The innovation ``z_rad - heading_rad`` is wrapped to one turn, so ``z_rad`` may have any
        wrapping; the update also corrects the bias through their covariance.

        Parameters
        ----------
        z_rad : float
            Absolute heading, rad clockwise from north (e.g. the compass); not finite: ignored.
        var_rad2 : float
            Its variance, rad^2; not finite: the measurement is ignored.

        Returns
        -------
        None
            The state is updated in place.
        """
        self._x, self._p = _update(self._x, self._p, float(z_rad), float(var_rad2))

    def still(self) -> None:
        """The phone is still now: measure the yaw bias as 0 (``settings.still_bias_sd_radps``)."""
        self._x, self._p = _update_bias(self._x, self._p, self.settings.still_bias_sd_radps ** 2)


def _predict(x, p, dt, du, s: SmootherSettings, still=False):
    h, b = x
    a, c, d = p  # P = [[a, c], [c, d]]
    qb = s.bias_walk_rad2ps3
    qh = 0.0 if still else s.heading_noise_rad2ps * dt + s.turn_noise_rad2prad * abs(du)
    # F P F^T + Q with F = [[1, -dt], [0, 1]]
    a2 = a - 2.0 * dt * c + dt * dt * d + qh + qb * dt ** 3 / 3.0
    c2 = c - dt * d - qb * dt * dt / 2.0
    d2 = d + qb * dt
    return [h + du - b * dt, b], [a2, c2, d2]


def _update(x, p, z, var):
    if not (math.isfinite(z) and math.isfinite(var)):
        return x, p
    h, b = x
    a, c, d = p
    s = a + var
    k0, k1 = a / s, c / s
    nu = _wrap(z - h)
    return [h + k0 * nu, b + k1 * nu], [a - k0 * a, c - k0 * c, d - k1 * c]


def _update_bias(x, p, var):
    h, b = x
    a, c, d = p
    s = d + var
    k0, k1 = c / s, d / s
    nu = -b
    return [h + k0 * nu, b + k1 * nu], [a - k0 * c, c - k0 * d, d - k1 * d]


@dataclass(frozen=True, eq=False)
class HeadingSmoothing:
    """Result of :func:`smooth_heading`, arrays of shape (n,) on the input grid.

    Attributes
    ----------
    filtered_heading_rad, filtered_bias_radps, filtered_heading_var_rad2
        The causal (forward) filter: heading (unwrapped, rad), yaw bias (rad/s), heading variance (rad^2).
    smoothed_heading_rad, smoothed_bias_radps, smoothed_heading_var_rad2
        The RTS smoother: the same given all measurements, before and after.
    measurements_used : tuple of int
        Number of finite measurements fused, per stream.
    """

    filtered_heading_rad: np.ndarray
    filtered_bias_radps: np.ndarray
    filtered_heading_var_rad2: np.ndarray
    smoothed_heading_rad: np.ndarray
    smoothed_bias_radps: np.ndarray
    smoothed_heading_var_rad2: np.ndarray
    measurements_used: tuple


def _check_streams(n: int, measurements) -> list:
    out = []
    for j, m in enumerate(measurements):
        try:
            z, var = (np.asarray(v, dtype=float) for v in m)
        except (TypeError, ValueError) as e:
            raise PdrkitError(f"'measurements[{j}]' must be a (z_rad, var_rad2) pair of arrays") from e
        if z.shape != (n,) or var.shape != (n,):
            raise PdrkitError(f"'measurements[{j}]' arrays must have shape ({n},); got {z.shape} and {var.shape}")
        if np.any(var[np.isfinite(var)] <= 0):
            raise PdrkitError(f"'measurements[{j}]' variances must be positive (inf: no measurement)")
        use = np.isfinite(z) & np.isfinite(var)
        out.append((np.where(use, z, np.nan), np.where(use, var, np.inf)))
    return out


def smooth_heading(t_s, gyro_delta_rad, measurements, *, settings: SmootherSettings | None = None,
                   initial_heading_rad: float = 0.0, initial_bias_radps: float = 0.0, still=None) -> HeadingSmoothing:
    """Forward Kalman filter and backward RTS smoother over [heading, yaw bias].

    Parameters
    ----------
    t_s : array (n,)
        Strictly increasing times, s.
    gyro_delta_rad : array (n,)
        Heading change the gyroscope measured from ``t_s[k-1]`` to ``t_s[k]``, rad clockwise
        (``gyro_delta_rad[0]`` is ignored).
    measurements : sequence of (z_rad, var_rad2) pairs of arrays (n,)
        Absolute headings (rad clockwise from north, any branch) and their variances (rad^2); NaN
        heading or inf variance: no measurement at that instant.  At one instant the streams are fused
        in the given order.
    settings : SmootherSettings, optional
    initial_heading_rad, initial_bias_radps : float
        Prior mean of the state at ``t_s[0]`` (heading: used only with a finite prior variance).
    still : bool array (n,), optional
        Instants where the phone is known to be still: the interval ending there adds no heading noise,
        and the yaw bias is measured as 0 (zero angular-rate update, before the headings).

    Returns
    -------
    HeadingSmoothing
    """
    s = settings if settings is not None else SmootherSettings()
    if not isinstance(s, SmootherSettings):
        raise PdrkitError(f"'settings' must be a SmootherSettings; got {type(s).__name__}")
    t = np.asarray(t_s, dtype=float)
    du = np.asarray(gyro_delta_rad, dtype=float)
    if t.ndim != 1 or t.size < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise PdrkitError("'t_s' must be a non-empty 1-D array of strictly increasing finite times")
    if du.shape != t.shape or not np.all(np.isfinite(du[1:])):
        raise PdrkitError(f"'gyro_delta_rad' must be finite with shape {t.shape}; got {du.shape}")
    streams = _check_streams(t.size, measurements)
    n = t.size
    if still is None:
        still_l = [False] * n
    else:
        st = np.asarray(still, dtype=bool)
        if st.shape != t.shape:
            raise PdrkitError(f"'still' must have shape {t.shape}; got {st.shape}")
        still_l = st.tolist()
    flt = HeadingBiasFilter(s, initial_heading_rad=initial_heading_rad, initial_bias_radps=initial_bias_radps)
    if math.isinf(s.initial_heading_var_rad2):
        first = [int(np.argmax(np.isfinite(z))) for z, _ in streams if np.isfinite(z).any()]
        if first:  # start from the first measurement's branch so the unwrapped heading stays near it
            k = min(first)
            z0 = next(z[k] for z, _ in streams if np.isfinite(z[k]))
            flt._x[0] = float(z0) - float(np.sum(du[1:k + 1]))
    dt = np.diff(t)
    buf = _forward(flt._x, flt._p, dt, du, streams, still_l, s)
    fwd = np.frombuffer(buf, dtype=float).reshape(n, 10)
    sm = np.frombuffer(_rts(buf, dt), dtype=float).reshape(n, 5)[::-1]
    return HeadingSmoothing(
        filtered_heading_rad=fwd[:, 5].copy(), filtered_bias_radps=fwd[:, 6].copy(), filtered_heading_var_rad2=fwd[:, 7].copy(),
        smoothed_heading_rad=sm[:, 0].copy(), smoothed_bias_radps=sm[:, 1].copy(), smoothed_heading_var_rad2=sm[:, 2].copy(),
        measurements_used=tuple(int(np.isfinite(z).sum()) for z, _ in streams),
    )


def _forward(x0, p0, dt, du, streams, still_l, s: SmootherSettings) -> array:
    """The forward filter: per node ``k``, 10 doubles ``[h, b, a, c, d]`` predicted, then the same
    filtered (``P = [[a, c], [c, d]]``), as one flat ``array('d')`` (8 bytes a value, not a Python
    object each).  The operations of :func:`_predict`, :func:`_update_bias` and :func:`_update`,
    written out in the loop in the same order (the same bits; the streaming filter is the
    reference, ``tests/test_smoother.py``).  The inputs are made Python lists a chunk of
    ``_NODES_PER_LIST`` nodes at a time (a list of floats costs 32 bytes a value)."""
    hn, tn = s.heading_noise_rad2ps, s.turn_noise_rad2prad
    qb = s.bias_walk_rad2ps3
    var_still = s.still_bias_sd_radps ** 2
    inf, pi, floor = math.inf, math.pi, math.floor
    h, b = x0
    a, c, d = p0
    out = array("d")
    put = out.extend
    n = du.shape[0]
    for k0 in range(0, n, _NODES_PER_LIST):
        k1 = min(k0 + _NODES_PER_LIST, n)
        dus, stl = du[k0:k1].tolist(), still_l[k0:k1]
        dtl = dt[k0 - 1:k1 - 1].tolist() if k0 else [0.0] + dt[:k1 - 1].tolist()  # dtl[i]: the interval ending at node k0 + i
        zs = [(z[k0:k1].tolist(), v[k0:k1].tolist()) for z, v in streams]
        for i in range(k1 - k0):
            if k0 + i:
                e, u = dtl[i], dus[i]
                qh = 0.0 if stl[i] else hn * e + tn * abs(u)
                # F P F^T + Q with F = [[1, -dt], [0, 1]]
                a, c, d = (a - 2.0 * e * c + e * e * d + qh + qb * e ** 3 / 3.0, c - e * d - qb * e * e / 2.0, d + qb * e)
                h = h + u - b * e
            put((h, b, a, c, d))
            if stl[i]:
                sv = d + var_still
                k0_, k1_ = c / sv, d / sv
                nu = -b
                h, b = h + k0_ * nu, b + k1_ * nu
                a, c, d = a - k0_ * c, c - k0_ * d, d - k1_ * d
            for z, v in zs:
                if v[i] != inf:
                    sv = a + v[i]
                    k0_, k1_ = a / sv, c / sv
                    nu = z[i] - h
                    if not -pi < nu <= pi:
                        nu = nu - _TWO_PI * floor((nu + pi) / _TWO_PI)
                    h, b = h + k0_ * nu, b + k1_ * nu
                    a, c, d = a - k0_ * a, c - k0_ * c, d - k1_ * c
            put((h, b, a, c, d))
    return out


#: Nodes whose inputs :func:`_forward` and :func:`_rts` hold as Python lists at a time.
_NODES_PER_LIST = 8192


def _rts(f: array, dt: np.ndarray) -> array:
    """Backward pass: x_s[k] = x_f[k] + C (x_s[k+1] - x_p[k+1]), C = P_f[k] F^T P_p[k+1]^-1.

    ``f`` is :func:`_forward`'s output (10 values per node); returns ``[h, b, a, c, d]`` smoothed
    per node, last node first, as one flat ``array('d')``."""
    n = len(f) // 10
    j = 10 * (n - 1)
    sh, sb, sa, sc, sd = f[j + 5], f[j + 6], f[j + 7], f[j + 8], f[j + 9]
    out = array("d", (sh, sb, sa, sc, sd))
    put = out.extend
    lo = n - 1
    for k in range(n - 2, -1, -1):
        if k < lo:  # the intervals as a Python list a chunk at a time
            lo = max(k + 1 - _NODES_PER_LIST, 0)
            dtl = dt[lo:k + 1].tolist()
        j = 10 * k
        a, c, d = f[j + 7], f[j + 8], f[j + 9]
        e = dtl[k - lo]
        # P_f F^T with F = [[1, -e], [0, 1]]
        m00, m01, m10, m11 = a - e * c, c, c - e * d, d
        pa, pc, pd = f[j + 12], f[j + 13], f[j + 14]
        det = pa * pd - pc * pc
        if det <= 0.0:
            det = 1e-300
        ia, ic, id_ = pd / det, -pc / det, pa / det
        c00, c01 = m00 * ia + m01 * ic, m00 * ic + m01 * id_
        c10, c11 = m10 * ia + m11 * ic, m10 * ic + m11 * id_
        dh, db = sh - f[j + 10], sb - f[j + 11]
        sh, sb = f[j + 5] + c00 * dh + c01 * db, f[j + 6] + c10 * dh + c11 * db
        # P_s = P_f + C (P_s[k+1] - P_p[k+1]) C^T
        ea, ec, ed = sa - pa, sc - pc, sd - pd
        t00, t01 = c00 * ea + c01 * ec, c00 * ec + c01 * ed
        t10, t11 = c10 * ea + c11 * ec, c10 * ec + c11 * ed
        sa, sc, sd = a + t00 * c00 + t01 * c01, c + t00 * c10 + t01 * c11, d + t10 * c10 + t11 * c11
        put((sh, sb, sa, sc, sd))
    return out


#: Nodes per chunk of :func:`bin_measurements`.
_NODES_PER_CHUNK = 4096


def _bin_chunk(t, z, v, ref, nodes, j0, j1, sums):
    """Add the samples ``t, z, v, ref`` (all of nodes ``j0 .. j1-1`` and no other) into ``sums``."""
    ok = np.isfinite(z) & np.isfinite(v) & (v > 0)
    idx = np.searchsorted(nodes, t[ok], side="left").clip(0, nodes.size - 1) - j0
    w = 1.0 / v[ok]
    r = z[ok] - ref[ok]
    r = r - _TWO_PI * np.floor((r + math.pi) / _TWO_PI)
    # circular weighted mean of the residuals per node
    sw, sc, ss = sums
    sw[j0:j1] = np.bincount(idx, w, j1 - j0)
    sc[j0:j1] = np.bincount(idx, w * np.cos(r), j1 - j0)
    ss[j0:j1] = np.bincount(idx, w * np.sin(r), j1 - j0)


def bin_measurements(t_s, z_rad, var_rad2, reference_rad, t_nodes_s, *, correlation_s: float = 0.0):
    """One measurement per coarse node from fine-grid heading samples.

    Node ``i`` gathers the finite samples in ``(t_nodes_s[i-1], t_nodes_s[i]]`` (node 0: those at or
    before it), averages their wrapped differences from ``reference_rad`` (a fine heading that the
    measurement corrects, e.g. the integrated gyroscope) with inverse-variance weights, and refers the
    mean to the reference at the node.  The node's variance is the weighted mean's, times
    ``correlation_s / dt`` when the samples' errors are correlated over ``correlation_s`` seconds
    (``dt`` the fine spacing): one independent heading per ``correlation_s``.

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Fine-grid times, s, increasing.
    z_rad : array_like, shape (n,)
        Heading samples, rad clockwise from north, any wrapping; nan where there is none.
    var_rad2 : array_like, shape (n,)
        Their variances, rad^2; a sample with a non-finite or non-positive variance is left out.
    reference_rad : array_like, shape (n,)
        The fine reference heading, rad, unwrapped.
    t_nodes_s : array_like, shape (m,)
        Node times, s, increasing; samples after the last node go to the last node.
    correlation_s : float
        Correlation time of the samples' errors, s, >= 0 (0: independent samples).

    Returns
    -------
    z_nodes_rad, var_nodes_rad2 : arrays (m,)
        NaN / inf where a node has no sample.  ``z_nodes_rad`` is unwrapped like the reference
        (the reference interpolated at the node plus the wrapped mean difference), rad;
        ``var_nodes_rad2`` is ``max(correlation_s / dt, 1) / sum(1 / var)``, rad^2.

    Raises
    ------
    PdrkitError
        ``correlation_s`` is not a finite number >= 0.
    """
    t = np.asarray(t_s, dtype=float)
    z = np.asarray(z_rad, dtype=float)
    v = np.asarray(var_rad2, dtype=float)
    ref = np.asarray(reference_rad, dtype=float)
    nodes = np.asarray(t_nodes_s, dtype=float)
    _positive("correlation_s", correlation_s, zero_ok=True)
    sw, sc, ss = np.zeros(nodes.size), np.zeros(nodes.size), np.zeros(nodes.size)
    ordered = t.size > 1 and bool(np.all(t[1:] >= t[:-1])) and bool(np.all(nodes[1:] >= nodes[:-1]))
    # In time order, a chunk of nodes gathers a contiguous run of samples: its sums are those of the
    # whole array (the same samples added in the same order), with a chunk's temporaries only.
    step = _NODES_PER_CHUNK if ordered else max(nodes.size, 1)
    for j0 in range(0, nodes.size, step):
        j1 = min(j0 + step, nodes.size)
        s0 = 0 if j0 == 0 else int(np.searchsorted(t, nodes[j0 - 1], side="right"))
        s1 = t.size if j1 == nodes.size else int(np.searchsorted(t, nodes[j1 - 1], side="right"))
        _bin_chunk(t[s0:s1], z[s0:s1], v[s0:s1], ref[s0:s1], nodes, j0, j1, (sw, sc, ss))
    has = sw > 0
    ref_nodes = np.interp(nodes, t, ref)
    z_out = np.full(nodes.size, np.nan)
    z_out[has] = ref_nodes[has] + np.arctan2(ss[has], sc[has])
    dt_fine = float(np.median(np.diff(t), overwrite_input=True)) if t.size > 1 else 1.0  # (the same median, no copy)
    factor = max(correlation_s / dt_fine, 1.0)
    var_out = np.full(nodes.size, np.inf)
    var_out[has] = factor / sw[has]
    return z_out, var_out
