"""The phone's 3-D attitude from the full gyroscope, tilt corrected by gravity, and the heading rate it gives.

Today's gyroscope heading (``HeadingSettings(gyro_attitude="vertical")``) integrates ``-omega . u``,
the rate about each sample's vertical ``u`` taken from the low-passed accelerometer.  Two things go
wrong when the phone swings or is tilted while walking:

* the low-passed vertical lags and is pulled by the swing's centripetal and step accelerations, so
  ``u`` is wrong exactly when the phone rotates most;
* even with the right vertical, the integral of the rate about the vertical is not the heading of
  the phone: the heading (the azimuth of the device y axis projected on the horizontal, what the
  compass measures) changes by ``-(omega_x u_x + omega_z u_z) / (u_x^2 + u_z^2)``, and the two differ
  by ``u_y omega_y`` terms that do not average out under coning (a phone turning about an axis tilted
  from the vertical by ``a`` turns the heading by 360 degrees per revolution, the rate about the
  vertical integrates to ``360 cos a``).

:func:`estimate_attitude` propagates the attitude with the full gyroscope and corrects its tilt
towards the accelerometer's direction with a time constant ``tilt_time_constant_s`` (a Mahony
filter's proportional term, ``k_p = 1 / tau``, on the gravity direction; no integral term: the
gyroscope bias is removed before).  The tilt part of the attitude is the device-frame vertical ``u``
and obeys the linear recurrence ``u_k = (1 - alpha) exp(-[omega_k dt]x) u_(k-1) + alpha a_k / |a_k|``
with ``alpha = dt / tau``; it is solved exactly as a scan of affine maps in chunks of about
``sqrt(n)`` samples (batched 3x3 products within all chunks at once, then the chunks' start states
in turn), in blocks of ``SCAN_BLOCK`` samples each started from the last state of the one before
(so memory does not grow with the length), so an hour at 100 Hz runs 6 blocks of about 2 x 256
small numpy steps instead of 360,000.  :func:`axis_azimuth` carries a horizontal reference the same
way, for the azimuth of a device axis (an upright phone's heading);
:func:`carry_tilt_and_reference` runs both recursions a batch at a time (``pdrkit live``).  The heading follows from ``u`` and ``omega`` by the exact rate above
(the rate about the vertical where the y axis is within ``max_upright_rad`` of vertical and the
heading of its projection is ill-conditioned), and the attitude quaternion from ``u`` and the heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._dsp import cumulative_trapezoid
from .errors import PdrkitError

__all__ = ["AttitudeSettings", "AttitudeEstimate", "estimate_attitude", "heading_rate", "tilt_from_gyro_and_gravity",
           "gyro_bias_from_gravity", "axis_azimuth", "carry_tilt_and_reference", "SCAN_BLOCK"]


@dataclass(frozen=True)
class AttitudeSettings:
    """Tuning of :func:`estimate_attitude`.

    Parameters
    ----------
    tilt_time_constant_s : float
        Time constant of the tilt correction towards the accelerometer's direction, s (Mahony
        ``k_p = 1 / tau``).  Long enough to average the steps' accelerations (2 Hz) and a swinging
        arm's centripetal pull, short enough that an uncorrected gyroscope bias of 0.5 deg/s tilts
        the estimate by only ``0.5 * tau`` deg.  Default 2 s.
    max_upright_rad : float
        Where the device y axis is more than this above or below the horizontal
        (``|u_y| > sin(max_upright_rad)``), the heading of its projection is ill-conditioned and the
        heading rate is the rate about the vertical, rad.  Default 70 deg (the compass's upright limit).
    tilt_bias : bool
        Estimate the gyroscope bias across the vertical from gravity (:func:`gyro_bias_from_gravity`)
        and remove it before propagating the tilt: an uncorrected bias ``b`` tilts the estimate by
        about ``b tau`` (an iPhone 5's raw 0.1 rad/s: 11 deg at ``tau`` = 2 s).  Not used for the
        heading rate (the heading's own bias correction, from the compass, stays in charge).  Off by
        default: it recovers the Tyrex iPhone's bias (0.104 against the motion capture's 0.100 rad/s
        on x) but gives 20-27 deg/s of nonsense on three IPIN 2023 loops (21_1, 21_2, 52_1) and
        1.4 deg/s where the capture says 0.1 on the Tyrex Nexus.
    bias_window_s : float
        Averaging window of that estimate, s.
    """

    tilt_time_constant_s: float = 2.0
    max_upright_rad: float = math.radians(70.0)
    tilt_bias: bool = False
    bias_window_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("tilt_time_constant_s", "max_upright_rad", "bias_window_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise PdrkitError(f"AttitudeSettings: '{name}' must be a positive number; got {v!r}")
        if self.max_upright_rad > math.pi / 2:
            raise PdrkitError(f"AttitudeSettings: 'max_upright_rad' must be at most pi/2; got {self.max_upright_rad!r}")


@dataclass(frozen=True, eq=False)
class AttitudeEstimate:
    """Attitude at the gyroscope's samples.

    Attributes
    ----------
    t_s : ndarray, shape (n,)
        Gyroscope sample times, s.
    up : ndarray, shape (n, 3)
        Unit vertical (up) in device axes.
    heading_rad : ndarray, shape (n,)
        Heading of the device y axis' horizontal projection, rad clockwise, **relative** (0 at the
        first sample), unwrapped: the integral of ``heading_rate_radps``.
    heading_rate_radps : ndarray, shape (n,)
        Its rate, rad/s, clockwise positive (:func:`heading_rate`).
    yaw_rate_radps : ndarray, shape (n,)
        Rate of turn about the world vertical, ``-omega . u``, rad/s, clockwise positive.
    """

    t_s: np.ndarray
    up: np.ndarray
    heading_rad: np.ndarray
    heading_rate_radps: np.ndarray
    yaw_rate_radps: np.ndarray

    def quaternion(self) -> np.ndarray:
        """World-from-device attitude quaternions ``(w, x, y, z)``, shape (n, 4), world axes
        east/north/up with north at heading 0 (the relative heading's zero)."""
        return _quaternion_from_up_heading(self.up, self.heading_rad)


def _rotations(omega_dt: np.ndarray) -> np.ndarray:
    """``exp(-[w]x)`` for each row ``w`` of ``omega_dt`` (rad), shape (n, 3, 3): how a
    world-fixed vector's device coordinates change over a sample (Rodrigues, element by element)."""
    x, y, z = omega_dt[:, 0], omega_dt[:, 1], omega_dt[:, 2]
    theta2 = x * x + y * y + z * z
    # sin(t)/t and (1 - cos(t))/t^2: their series (error < 1e-9 below 0.3 rad), exact above
    s1 = 1.0 - theta2 * (1.0 / 6.0 - theta2 / 120.0)
    c1 = 0.5 - theta2 * (1.0 / 24.0 - theta2 / 720.0)
    big = np.flatnonzero(theta2 > 0.09)
    if big.size:
        th = np.sqrt(theta2[big])
        s1[big] = np.sin(th) / th
        c1[big] = (1.0 - np.cos(th)) / theta2[big]
    c = 1.0 - c1 * theta2
    R = np.empty((omega_dt.shape[0], 3, 3))
    # exp(-[w]x) = I - s1 [w]x + c1 [w]x^2, and [w]x^2 = w w^T - |w|^2 I
    R[:, 0, 0] = c + c1 * x * x
    R[:, 1, 1] = c + c1 * y * y
    R[:, 2, 2] = c + c1 * z * z
    R[:, 0, 1] = c1 * x * y + s1 * z
    R[:, 1, 0] = c1 * x * y - s1 * z
    R[:, 0, 2] = c1 * x * z - s1 * y
    R[:, 2, 0] = c1 * x * z + s1 * y
    R[:, 1, 2] = c1 * y * z + s1 * x
    R[:, 2, 1] = c1 * y * z - s1 * x
    return R


def tilt_from_gyro_and_gravity(t_s, gyro_radps, acc_mps2, *, tilt_time_constant_s: float = 2.0) -> np.ndarray:
    """Device-frame vertical from the gyroscope, corrected towards the accelerometer's direction.

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Sample times, s, increasing.
    gyro_radps : array_like, shape (n, 3)
        Angular rate, device axes, rad/s, bias removed.
    acc_mps2 : array_like, shape (n, 3)
        Specific force (with gravity) at the same times, device axes, m/s^2.
    tilt_time_constant_s : float
        Correction time constant, s.

    Returns
    -------
    ndarray, shape (n, 3)
        Unit up vectors in device axes.
    """
    t = np.asarray(t_s, float).reshape(-1)
    w = np.asarray(gyro_radps, float)
    a = np.asarray(acc_mps2, float)
    if w.shape != (t.size, 3) or a.shape != (t.size, 3):
        raise PdrkitError(f"'gyro_radps' and 'acc_mps2' must have shape ({t.size}, 3); got {w.shape} and {a.shape}")
    n = t.size
    if n == 0:
        return np.zeros((0, 3))
    dt_all = np.diff(t, prepend=t[0])

    def block(i0, i1):
        # u_k = A_k u_(k-1) + b_k ; u_0 = a_dir_0
        norm = np.linalg.norm(a[i0:i1], axis=1, keepdims=True)
        a_dir = np.divide(a[i0:i1], norm, out=np.tile([0.0, 0.0, 1.0], (i1 - i0, 1)), where=norm > 0)
        dt = dt_all[i0:i1]
        A, b = _tilt_maps(_rotations(w[i0:i1] * dt[:, None]), dt, a_dir, tilt_time_constant_s)
        if i0 == 0:
            b[0] = a_dir[0]
            A[0] = 0.0
        return A, b

    u = _blocked_scan(block, n)
    return u / np.linalg.norm(u, axis=1, keepdims=True)


def _tilt_maps(rot, dt, a_dir, tau):
    """The tilt recursion's maps ``u_k = (1 - alpha_k) rot_k u_(k-1) + alpha_k a_dir_k``, alpha = dt / tau
    (clipped to 1): ``(A, b)``, shapes (k, 3, 3) and (k, 3); ``rot`` from :func:`_rotations`."""
    alpha = np.clip(dt / tau, 0.0, 1.0)
    rot *= (1.0 - alpha)[:, None, None]
    return rot, alpha[:, None] * a_dir


def _reference_maps(rot, up):
    """The reference recursion's maps ``P_k rot_k`` with ``P_k = I - u_k u_k^T`` (in place of ``rot``)."""
    rot -= up[:, :, None] * np.einsum("ij,ijk->ik", up, rot)[:, None, :]
    return rot


#: Samples per block of the scans below: their (block, 3, 3) maps are what they hold in memory at
#: once (a block's maps and their scan copies, about 25 MB), whatever the recording's length.
SCAN_BLOCK = 1 << 16


def _blocked_scan(block, n: int, *, renormalise: bool = False) -> np.ndarray:
    """All states of an affine recursion ``x_k = A_k x_(k-1) + b_k``, ``block(i0, i1)`` giving the
    maps ``(A, b)`` of samples ``i0:i1`` (the first block's ``A[0] = 0``, ``b[0]`` the start).

    One block (``n <= SCAN_BLOCK``) is :func:`_affine_scan` itself; longer inputs are scanned a
    block at a time, each block started from the last state of the one before (exact: its first
    map applied to that state), so memory does not grow with ``n``.  ``renormalise`` scales the
    carried state to unit length (for a recursion whose direction is what counts).
    """
    if n <= SCAN_BLOCK:
        return _affine_scan(*block(0, n))
    out = np.empty((n, 3))
    last = None
    for i0 in range(0, n, SCAN_BLOCK):
        i1 = min(i0 + SCAN_BLOCK, n)
        A, b = block(i0, i1)
        if last is not None:
            b[0] = A[0] @ last + b[0]
            A[0] = 0.0
        out[i0:i1] = _affine_scan(A, b)
        last = out[i1 - 1]
        if renormalise:
            last = last / max(float(np.linalg.norm(last)), 1e-300)
    return out


def axis_azimuth(t_s, gyro_radps, up, axis) -> np.ndarray:
    """Azimuth of a device-fixed axis from the full gyroscope and a tilt estimate, rad clockwise, unwrapped.

    A world-fixed horizontal reference ``n`` (the relative north) is carried in device coordinates
    by the gyroscope, ``n_k = P_k exp(-[w_k dt_k]x) n_(k-1)``, and kept horizontal by ``P_k = I - u_k
    u_k^T``, the projection off the tilt estimate's up ``u_k`` (to first order the smallest rotation
    that takes the gyroscope's attitude onto the tilt correction's); the recursion is linear, so it is
    solved as the tilt's is (:func:`_affine_scan`).  The azimuth of ``axis`` is then
    ``atan2(axis . (n x u), axis . n)``.  Unlike the integral of a heading *rate*, which is a
    linearisation at each sample and does not commute with a fast swing, this is the azimuth of the
    attitude itself: on the ipin2019 rectangle (a phone swinging in a pocket, 50 Hz), integrating the
    rate of the x axis' heading gives 110-111 deg corners where this gives 98 (7 of them the bias, 0.15
    deg/s).

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Sample times, s, increasing.
    gyro_radps : array_like, shape (n, 3)
        Angular rate, device axes, rad/s, bias removed.
    up : array_like, shape (n, 3)
        Unit up vectors in device axes at the same times (:func:`tilt_from_gyro_and_gravity`).
    axis : array_like, shape (3,)
        The device axis, unit; it must stay away from the vertical (its azimuth is ill-conditioned there).

    Returns
    -------
    ndarray, shape (n,)
        Azimuth, rad clockwise, 0 at the first sample's reference (a relative heading), unwrapped.
    """
    t = np.asarray(t_s, float).reshape(-1)
    w = np.asarray(gyro_radps, float)
    u = np.asarray(up, float)
    e = np.asarray(axis, float).reshape(-1)
    if w.shape != (t.size, 3) or u.shape != (t.size, 3) or e.shape != (3,):
        raise PdrkitError(f"'gyro_radps' and 'up' must have shape ({t.size}, 3) and 'axis' shape (3,); got {w.shape}, {u.shape}, {e.shape}")
    if t.size == 0:
        return np.zeros(0)
    dt_all = np.diff(t, prepend=t[0])

    def block(i0, i1):
        A = _reference_maps(_rotations(w[i0:i1] * dt_all[i0:i1, None]), u[i0:i1])
        b = np.zeros((i1 - i0, 3))
        if i0 == 0:
            n0 = e - (e @ u[0]) * u[0]  # the reference starts along the axis' own horizontal projection
            b[0] = n0 / max(float(np.linalg.norm(n0)), 1e-12)
            A[0] = 0.0
        return A, b

    n = _blocked_scan(block, t.size, renormalise=True)
    east = np.cross(n, u)
    return np.unwrap(np.arctan2(east @ e, n @ e))


def carry_tilt_and_reference(dt_s, gyro_radps, acc_dir, tilt_prev, ref_prev, *,
                             tilt_time_constant_s: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """The next states of :func:`tilt_from_gyro_and_gravity`'s and :func:`axis_azimuth`'s recursions
    from the last ones, a batch of samples at a time (causal: ``pdrkit live``).

    The same recursions: fed the same samples in batches, the states are those of one offline scan
    (to rounding).  The tilt's state is not normalised (the offline scan normalises only its
    output), so divide it by its norm for the unit up vector.

    Parameters
    ----------
    dt_s : array_like, shape (k,)
        Time from each sample to the one before (the first: to the sample of the previous
        states), s, >= 0.
    gyro_radps : array_like, shape (k, 3)
        Angular rate, device axes, rad/s.
    acc_dir : array_like, shape (k, 3) or (3,)
        Unit accelerometer direction (specific force, up at rest) the tilt is pulled towards.
    tilt_prev : array_like, shape (3,)
        The tilt recursion's last state (an up direction, any length), device axes.
    ref_prev : array_like, shape (3,)
        The reference's last state (horizontal, any length), device axes.
    tilt_time_constant_s : float
        As :func:`tilt_from_gyro_and_gravity`, s, > 0.

    Returns
    -------
    tilt : ndarray, shape (k, 3)
        The tilt recursion's states (not normalised).
    reference : ndarray, shape (k, 3)
        The reference, unit; the azimuth of a device axis ``e`` is ``atan2(e . (n x u), e . n)``
        with ``u`` the unit tilt.

    Raises
    ------
    PdrkitError
        Shapes that do not match, a negative or non-finite ``dt_s``, or a time constant that is not
        a positive number.
    """
    dt = np.asarray(dt_s, float).reshape(-1)
    w = np.asarray(gyro_radps, float)
    k = dt.size
    a = np.asarray(acc_dir, float)
    if w.shape != (k, 3) or a.shape not in ((k, 3), (3,)) or np.shape(tilt_prev) != (3,) or np.shape(ref_prev) != (3,):
        raise PdrkitError(f"'gyro_radps' must have shape ({k}, 3), 'acc_dir' ({k}, 3) or (3,), 'tilt_prev' and "
                          f"'ref_prev' (3,); got {w.shape}, {a.shape}, {np.shape(tilt_prev)}, {np.shape(ref_prev)}")
    if not np.all(np.isfinite(dt)) or np.any(dt < 0):
        raise PdrkitError("'dt_s' must be finite and >= 0 s")
    tau = tilt_time_constant_s
    if not (isinstance(tau, (int, float)) and math.isfinite(tau) and tau > 0):
        raise PdrkitError(f"'tilt_time_constant_s' must be a positive number of seconds; got {tau!r}")
    if k == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    rot = _rotations(w * dt[:, None])
    A, b = _tilt_maps(rot.copy(), dt, np.broadcast_to(a, (k, 3)), tau)
    b[0] = A[0] @ np.asarray(tilt_prev, float) + b[0]
    A[0] = 0.0
    tilt = _affine_scan(A, b)
    u = tilt / np.linalg.norm(tilt, axis=1, keepdims=True)
    A = _reference_maps(rot, u)
    b = np.zeros((k, 3))
    b[0] = A[0] @ np.asarray(ref_prev, float)
    A[0] = 0.0
    n = _affine_scan(A, b)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return tilt, n


def _affine_scan(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """All states of ``x_k = A_k x_(k-1) + b_k`` (``x_(-1) = 0``); A (n, 3, 3), b (n, 3).

    Exact, in chunks of ``L ~ sqrt(n)`` samples: within every chunk at once, the last state from a
    zero start and the product of the maps (``L`` batched steps); then the chunks' start states one
    after another (``n / L`` small steps); then every chunk's states from its start (``L`` steps).
    """
    n = A.shape[0]
    L = max(1, int(math.ceil(math.sqrt(n))))
    m = -(-n // L)
    pad = m * L - n
    if pad:
        A = np.concatenate([A, np.broadcast_to(np.eye(3), (pad, 3, 3))])
        b = np.concatenate([b, np.zeros((pad, 3))])
    A = np.ascontiguousarray(A.reshape(m, L, 3, 3).transpose(1, 0, 2, 3))  # step j of every chunk: A[j]
    b = np.ascontiguousarray(b.reshape(m, L, 3).transpose(1, 0, 2))
    end = np.zeros((m, 3))  # each chunk's last state from a zero start ...
    P = np.broadcast_to(np.eye(3), (m, 3, 3))  # ... and the product of its maps
    for j in range(L):
        end = np.einsum("mij,mj->mi", A[j], end) + b[j]
        P = A[j] @ P
    start = np.zeros((m, 3))  # the true state before each chunk
    for c in range(1, m):
        start[c] = end[c - 1] + P[c - 1] @ start[c - 1]
    x = np.empty((L, m, 3))
    xj = start
    for j in range(L):
        xj = np.einsum("mij,mj->mi", A[j], xj) + b[j]
        x[j] = xj
    x = x.transpose(1, 0, 2)
    return x.reshape(m * L, 3)[:n]


def heading_rate(gyro_radps, up, *, max_upright_rad: float = math.radians(70.0)) -> np.ndarray:
    """Rate of the heading of the device y axis' horizontal projection, rad/s clockwise.

    ``-(w_x u_x + w_z u_z) / (u_x^2 + u_z^2)``; where ``|u_y| > sin(max_upright_rad)`` (y axis near
    vertical) the rate about the vertical, ``-w . u``.  Shapes (n, 3) in, (n,) out.

    Parameters
    ----------
    gyro_radps : array_like, shape (n, 3)
        Angular rate, device axes, rad/s (bias removed).
    up : array_like, shape (n, 3)
        Upward unit vectors, device axes (e.g. the low-passed accelerometer direction).
    max_upright_rad : float
        Angle of the y axis above or below the horizontal beyond which the rate about the vertical
        is used, rad.

    Returns
    -------
    ndarray, shape (n,)
        Heading rate, rad/s, positive clockwise (seen from above).
    """
    w = np.asarray(gyro_radps, float)
    u = np.asarray(up, float)
    about_vertical = -np.einsum("ij,ij->i", w, u)
    horiz2 = u[:, 0] ** 2 + u[:, 2] ** 2
    upright = np.abs(u[:, 1]) > math.sin(max_upright_rad)
    exact = -(w[:, 0] * u[:, 0] + w[:, 2] * u[:, 2]) / np.where(upright, 1.0, horiz2)
    return np.where(upright, about_vertical, exact)


def _box(x: np.ndarray, half: int) -> np.ndarray:
    """Centred moving mean over ``2 half + 1`` rows of ``x`` (n, k); rows too near an end are nan."""
    c = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    out = np.full(x.shape, np.nan)
    w = 2 * half + 1
    if x.shape[0] >= w:
        out[half:x.shape[0] - half] = (c[w:] - c[:-w]) / w
    return out


#: Block length of the bias estimate's averages, s.
_BIAS_BLOCK_S = 0.05


def gyro_bias_from_gravity(t_s, gyro_radps, acc_dir, *, window_s: float = 2.0, ridge: float = 0.03) -> np.ndarray:
    """Constant gyroscope bias, rad/s (3,), from how the gravity direction turns in device axes.

    A world-fixed vertical ``u`` obeys ``du/dt = u x (w - b)``; averaged over a centred window of
    ``window_s`` (which commutes with d/dt, and whose derivative is the difference of the window's
    end samples over its length), ``<u> x b = <u x w> - d<u>/dt``, a linear least-squares problem in
    ``b`` (with a ridge of ``ridge`` per sample).  The component along the mean vertical, which
    gravity sees only as far as the tilt varies, is removed from the result (it hardly moves the
    tilt).  Computed on 50 ms block means; uniform sampling is assumed (``t_s`` median spacing).

    Parameters
    ----------
    t_s : array_like, shape (n,)
    gyro_radps : array_like, shape (n, 3)
    acc_dir : array_like, shape (n, 3)
        Unit accelerometer directions (specific force, up at rest) at the same times.
    """
    t = np.asarray(t_s, float)
    w = np.asarray(gyro_radps, float)
    u = np.asarray(acc_dir, float)
    if t.size < 3:
        return np.zeros(3)
    dt = float(np.median(np.diff(t)))
    # u and u x w averaged over blocks of ~50 ms (exact block means; the windows below span 40 blocks)
    k = max(1, int(round(_BIAS_BLOCK_S / max(dt, 1e-6))))
    m = t.size // k
    if m < 3:
        return np.zeros(3)
    c = np.empty_like(u)
    c[:, 0] = u[:, 1] * w[:, 2] - u[:, 2] * w[:, 1]
    c[:, 1] = u[:, 2] * w[:, 0] - u[:, 0] * w[:, 2]
    c[:, 2] = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
    ublk = u[: m * k].reshape(m, k, 3).mean(axis=1)
    cblk = c[: m * k].reshape(m, k, 3).mean(axis=1)
    dtb = k * dt
    half = max(1, int(round(window_s / dtb / 2)))
    if m < 2 * half + 3:
        return np.zeros(3)
    ub = _box(ublk, half)
    dudt = np.full(ublk.shape, np.nan)
    dudt[half:-half] = (ublk[2 * half:] - ublk[:-2 * half]) / (2 * half * dtb)
    r = _box(cblk, half) - dudt
    ok = np.all(np.isfinite(ub), axis=1) & np.all(np.isfinite(r), axis=1)
    ub, r = ub[ok], r[ok]
    # ub x b = r  ->  [ub]x b = r ; normal equations sum [ub]x^T [ub]x = sum (|ub|^2 I - ub ub^T)
    N = np.sum(ub * ub) * np.eye(3) - ub.T @ ub
    rhs_n = np.sum(np.cross(r, ub), axis=0)  # [ub]x^T r = -ub x r = r x ub
    N += ridge * max(1, ok.sum()) * np.eye(3)
    b = np.linalg.solve(N, rhs_n)
    mean_up = ub.mean(axis=0)
    mean_up /= max(float(np.linalg.norm(mean_up)), 1e-12)
    return b - (b @ mean_up) * mean_up


def estimate_attitude(t_s, gyro_radps, acc_t_s, acc_mps2, *, settings: AttitudeSettings | None = None) -> AttitudeEstimate:
    """3-D attitude at the gyroscope's samples (see the module docstring).

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Gyroscope times, s.
    gyro_radps : array_like, shape (n, 3)
        Angular rate, device axes, rad/s, bias removed.
    acc_t_s : array_like, shape (m,)
        Accelerometer times, s (interpolated onto ``t_s``).
    acc_mps2 : array_like, shape (m, 3)
        Specific force with gravity, device axes, m/s^2.
    settings : AttitudeSettings, optional

    Returns
    -------
    AttitudeEstimate
    """
    s = settings or AttitudeSettings()
    t = np.asarray(t_s, float).reshape(-1)
    ta = np.asarray(acc_t_s, float).reshape(-1)
    acc = np.asarray(acc_mps2, float)
    if acc.shape != (ta.size, 3):
        raise PdrkitError(f"'acc_mps2' must have shape ({ta.size}, 3); got {acc.shape}")
    a = np.column_stack([np.interp(t, ta, acc[:, j]) for j in range(3)])
    w = np.asarray(gyro_radps, float)
    w_tilt = w
    if s.tilt_bias:
        norm = np.linalg.norm(a, axis=1, keepdims=True)
        a_dir = a / np.where(norm > 0, norm, 1.0)
        w_tilt = w - gyro_bias_from_gravity(t, w, a_dir, window_s=s.bias_window_s)
    up = tilt_from_gyro_and_gravity(t, w_tilt, a, tilt_time_constant_s=s.tilt_time_constant_s)
    rate = heading_rate(w, up, max_upright_rad=s.max_upright_rad)
    yaw = -np.einsum("ij,ij->i", w, up)
    return AttitudeEstimate(t, up, cumulative_trapezoid(rate, t), rate, yaw)


def _quaternion_from_up_heading(up: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """World (east, north, up) from device quaternions given the device-frame up and the y heading."""
    u = up / np.linalg.norm(up, axis=1, keepdims=True)
    y = np.array([0.0, 1.0, 0.0])
    h = y - u[:, 1:2] * u  # device y projected on the horizontal, device coordinates
    hn = np.linalg.norm(h, axis=1, keepdims=True)
    h = np.where(hn > 1e-9, h / np.where(hn > 1e-9, hn, 1.0), np.array([1.0, 0.0, 0.0]))
    side = np.cross(h, u)  # 90 deg clockwise of h seen from above
    c, sn = np.cos(heading)[:, None], np.sin(heading)[:, None]
    north = c * h - sn * side
    east = sn * h + c * side
    R = np.stack([east, north, u], axis=1)  # rows: world axes in device coordinates
    return _matrix_to_quaternion(R)


def _matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) of rotation matrices (n, 3, 3), the largest-component branch."""
    tr = np.trace(R, axis1=1, axis2=2)
    q = np.empty((R.shape[0], 4))
    d = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    k = np.argmax(d, axis=1)
    for i in range(4):
        m = k == i
        Rm = R[m]
        if i == 0:
            r = np.sqrt(1.0 + tr[m]) * 2
            q[m] = np.column_stack([0.25 * r, (Rm[:, 2, 1] - Rm[:, 1, 2]) / r, (Rm[:, 0, 2] - Rm[:, 2, 0]) / r,
                                    (Rm[:, 1, 0] - Rm[:, 0, 1]) / r])
        else:
            a, b, c = (i - 1), i % 3, (i + 1) % 3
            r = np.sqrt(1.0 + Rm[:, a, a] - Rm[:, b, b] - Rm[:, c, c]) * 2
            vec = np.empty((m.sum(), 3))
            vec[:, a] = 0.25 * r
            vec[:, b] = (Rm[:, b, a] + Rm[:, a, b]) / r
            vec[:, c] = (Rm[:, c, a] + Rm[:, a, c]) / r
            q[m] = np.column_stack([(Rm[:, c, b] - Rm[:, b, c]) / r, vec])
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)
