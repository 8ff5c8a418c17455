"""Quasi-static magnetic field test: is the measured field constant in the world frame?

Where nothing near the phone disturbs it, the Earth's field is the same vector everywhere the walker
goes; the phone sees it turn only because the phone turns.  So rotate each measured field vector by
the gyroscope's attitude change into one common frame: undisturbed, it stays put; walking past steel
or a cable, it moves.  The test (Afzal et al. 2011, "Use of Earth's magnetic field for mitigating
gyroscope errors regardless of magnetic perturbation"; the quasi-static field detector of many
pedestrian filters) is, per sample ``k``:

1. attitude ``R_k`` from the gyroscope alone (the product of the per-sample rotations, exact for
   piecewise-constant rates), device to a common frame;
2. ``w_k = R_k b_k``, the field in that frame (``b_k`` the calibrated field, device axes);
3. ``deviation_k`` = the angle between ``w_k`` and its mean over a centred window of ``window_s``:
   0 for a field constant in the world frame, whatever the phone does.

The gyroscope's own drift over one window (a residual bias of 0.5 deg/s gives 0.5 deg over 1 s)
sets the floor of the test.  Magnitude and dip are tested elsewhere (``heading``), this adds what
they miss: a disturbance of the field's direction at the Earth's magnitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..arrays import InterpolatedColumns, row_blocks
from ..errors import PdrkitError

__all__ = ["FieldConsistency", "field_consistency", "gyro_attitude_quaternions", "rotate_by_quaternions"]


@dataclass(frozen=True, eq=False)
class FieldConsistency:
    """Result of :func:`field_consistency`.

    Attributes
    ----------
    deviation_rad : ndarray (n,)
        Angle between each sample's field, rotated into the common frame, and its windowed mean, rad.
    window_s : float
        The window used, s.
    """

    deviation_rad: np.ndarray
    window_s: float

    def valid(self, gate_rad: float) -> np.ndarray:
        """Samples whose deviation is at most ``gate_rad`` (bool, (n,)).

        Parameters
        ----------
        gate_rad : float
            Largest accepted deviation, rad (``inf`` accepts every sample with a finite deviation;
            a nan deviation is never accepted).

        Returns
        -------
        ndarray of bool, shape (n,)
        """
        return self.deviation_rad <= gate_rad


def _quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton products of two (n, 4) arrays of [w, x, y, z] quaternions (``p q``: q first, then p)."""
    pw, px, py, pz = p.T
    qw, qx, qy, qz = q.T
    return np.column_stack([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ])


def gyro_attitude_quaternions(t_s, gyro_radps) -> np.ndarray:
    """Attitude relative to the first sample from the gyroscope alone, as unit quaternions [w, x, y, z].

    ``q_k`` rotates device-frame vectors at sample ``k`` into the device frame of sample 0.  Each
    interval's rotation uses the mean of its two end rates (constant over the interval); the running
    product is an inclusive scan in ``ceil(log2 n)`` vectorised passes (no per-sample loop; scipy's
    ``Rotation`` has no cumulative product and its import alone would double ``pdrkit run``'s).

    Parameters
    ----------
    t_s : array (n,)
    gyro_radps : array (n, 3)
        Angular rate about the device axes, rad/s (bias removed).
    """
    t = np.asarray(t_s, dtype=float)
    w = gyro_radps if isinstance(gyro_radps, InterpolatedColumns) else np.asarray(gyro_radps, dtype=float)
    if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] != t.shape[0]:
        raise PdrkitError(f"'gyro_radps' must have shape ({t.shape[0]}, 3); got {w.shape}")
    rv = np.zeros((t.size, 3))
    if t.size > 1:
        rv[1:] = 0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None]
    return _attitude_from_rotvecs(rv[1:], first=True)


def _rotvec_quaternions(rv: np.ndarray) -> np.ndarray:
    """Unit quaternions (m, 4) of rotation vectors (m, 3), rad."""
    ang = np.linalg.norm(rv, axis=1)
    half = 0.5 * ang
    s = np.where(ang > 0, np.sin(half) / np.where(ang > 0, ang, 1.0), 0.5)
    return np.column_stack([np.cos(half), rv * s[:, None]])


def _attitude_from_rotvecs(rv: np.ndarray, *, first: bool = False) -> np.ndarray:
    """Running product of the rotations ``rv`` (m, 3) (rotation vectors, body axes, rad).

    ``first``: prepend the identity (the attitude at the first sample), giving m + 1 rows; else row
    ``k`` is the attitude after the first ``k`` rotations, with row 0 the identity (the last rotation
    is then unused: the rotation ending the last block).
    """
    n = rv.shape[0] + 1 if first else rv.shape[0]
    q = np.zeros((n, 4))
    q[:, 0] = 1.0
    if n < 2:
        return q
    src = rv if first else rv[:-1]
    for rows in row_blocks(n - 1, _ROWS):
        q[1 + rows.start:1 + rows.stop] = _rotvec_quaternions(src[rows])
    step = 1
    while step < n:
        # q[k] <- q[k - step] q[k] for k >= step, a block of rows at a time from the end (each block
        # reads rows no later block has written: the same products as the whole-array step)
        for rows in reversed(row_blocks(n - step, _ROWS)):
            hi = slice(step + rows.start, step + rows.stop)
            prod = _quat_mul(q[rows], q[hi])
            prod /= np.linalg.norm(prod, axis=1, keepdims=True)
            q[hi] = prod
        step *= 2
    return q


def rotate_by_quaternions(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate each row of ``v`` (n, 3) by the matching unit quaternion of ``q`` (n, 4).

    ``v' = q v q*``, computed as ``v + 2 w (u x v) + u x (2 u x v)`` with ``q = [w, u]``.

    Parameters
    ----------
    q : ndarray, shape (n, 4)
        Unit quaternions ``[w, x, y, z]`` (e.g. :func:`gyro_attitude_quaternions`: device frame of
        sample k to that of sample 0); not normalised here.
    v : ndarray, shape (n, 3)
        Vectors, any unit (e.g. the magnetic field, uT).

    Returns
    -------
    ndarray, shape (n, 3)
        The rotated vectors, in ``v``'s unit.
    """
    qw = q[:, :1]
    qv = q[:, 1:]
    t = 2.0 * np.cross(qv, v)
    return v + qw * t + np.cross(qv, t)


def _centred_mean(x: np.ndarray, half: int) -> np.ndarray:
    c = np.empty((x.shape[0] + 1, x.shape[1]))
    c[0] = 0.0
    np.cumsum(x, axis=0, out=c[1:])  # the running sums written in place (the same sums)
    out = np.empty(x.shape)
    for rows in row_blocks(x.shape[0], _ROWS):  # row by row: the same numbers a block at a time
        i = np.arange(rows.start, rows.stop)
        lo = np.clip(i - half, 0, x.shape[0])
        hi = np.clip(i + half + 1, 0, x.shape[0])
        out[rows] = (c[hi] - c[lo]) / (hi - lo)[:, None]
    return out


#: Rows per block of the block-level arrays (a block of rows at a time: their temporaries stay small).
_ROWS = 16384


def _blocks(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """Start indices of consecutive blocks of about ``1 / rate_hz`` seconds."""
    dt = float(np.median(np.diff(t), overwrite_input=True))  # in place on the fresh differences: the same median
    m = max(int(round(1.0 / (rate_hz * dt))), 1)
    return np.arange(0, t.size, m)


def _block_rotations(t: np.ndarray, w: np.ndarray, starts: np.ndarray, blocks_per_chunk: int = 8192) -> np.ndarray:
    """Sum of the per-interval rotation vectors over each block (m, 3), rad: block ``j`` covers
    samples ``starts[j] .. starts[j+1]-1``, its rotation taken from its first sample's time to the
    next block's first sample's time.

    ``rv[k] = 0.5 (w[k+1] + w[k]) dt[k]`` (0 after the last sample) is computed in place for a chunk
    of whole blocks at a time, so only a chunk of it is in memory; each block's sum is over the same
    values in the same layout as over the whole array (the same bits).
    """
    n = t.size
    rv_b = np.empty((starts.size, 3))
    for j0 in range(0, starts.size, blocks_per_chunk):
        j1 = min(j0 + blocks_per_chunk, starts.size)
        r0, r1 = int(starts[j0]), (int(starts[j1]) if j1 < starts.size else n)
        hi = min(r1, n - 1)  # the intervals r0 .. hi-1 start in this chunk
        rv = np.empty((r1 - r0, 3))
        wc = w[r0:hi + 1]
        np.add(wc[1:], wc[:-1], out=rv[:hi - r0])
        del wc
        rv[:hi - r0] *= 0.5
        rv[:hi - r0] *= np.diff(t[r0:hi + 1])[:, None]
        rv[hi - r0:] = 0.0
        rv_b[j0:j1] = np.add.reduceat(rv, starts[j0:j1] - r0, axis=0)
    return rv_b


def field_consistency(t_s, mag_uT, gyro_radps, *, window_s: float = 1.0, rate_hz: float = 20.0) -> FieldConsistency:
    """Per-sample quasi-static field test (see the module docstring).

    Parameters
    ----------
    t_s : array (n,)
        Sample times, s (uniform or not).
    mag_uT : array (n, 3)
        Calibrated magnetic field, device axes, uT.
    gyro_radps : array (n, 3) or InterpolatedColumns
        Angular rate at the same times, device axes, rad/s, bias removed (an
        :class:`pdrkit.arrays.InterpolatedColumns` is used a chunk of rows at a time, never whole).
    window_s : float
        Length of the centred window over which the field must stay constant, s.
    rate_hz : float
        The test runs on blocks of ``1 / rate_hz`` s (field averaged, gyroscope rotation summed over
        each block; the first-order error of summing rotation vectors over 50 ms is far below the
        test's gate), and each sample gets its block's deviation, interpolated.

    Returns
    -------
    FieldConsistency
    """
    for name, v in (("window_s", window_s), ("rate_hz", rate_hz)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise PdrkitError(f"'{name}' must be a positive number; got {v!r}")
    t = np.asarray(t_s, dtype=float)
    b = np.asarray(mag_uT, dtype=float)
    w = gyro_radps if isinstance(gyro_radps, InterpolatedColumns) else np.asarray(gyro_radps, dtype=float)
    if t.ndim != 1 or b.shape != (t.size, 3):
        raise PdrkitError(f"'mag_uT' must have shape ({t.size}, 3); got {b.shape}")
    if w.shape != (t.size, 3):
        raise PdrkitError(f"'gyro_radps' must have shape ({t.size}, 3); got {w.shape}")
    if t.size < 2:
        return FieldConsistency(np.zeros(t.size), float(window_s))
    starts = _blocks(t, rate_hz)
    rv_b = _block_rotations(t, w, starts)
    count = np.diff(np.append(starts, t.size))
    u = np.add.reduceat(b, starts, axis=0)
    u /= count[:, None]  # the block means of the field
    t_b = np.add.reduceat(t, starts) / count
    del count
    q = _attitude_from_rotvecs(rv_b)
    for rows in row_blocks(u.shape[0], _ROWS):  # row by row, a block of rows at a time (the same numbers)
        # attitude at each block's middle (its field is the block mean): the block's start, then half its rotation
        qm = _quat_mul(q[rows], _rotvec_quaternions(0.5 * rv_b[rows]))
        norm = np.linalg.norm(u[rows], axis=1, keepdims=True)
        u[rows] = rotate_by_quaternions(qm, u[rows] / np.where(norm > 0, norm, 1.0))
    del q, rv_b
    dtb = float(np.median(np.diff(t_b))) if t_b.size > 1 else window_s
    half = max(int(round(0.5 * window_s / dtb)), 1)
    m = _centred_mean(u, half)
    dev_b = np.empty(u.shape[0])
    for rows in row_blocks(u.shape[0], _ROWS):
        mr = m[rows]
        mr /= np.maximum(np.linalg.norm(mr, axis=1, keepdims=True), 1e-12)
        dev_b[rows] = np.arccos(np.clip(np.einsum("ij,ij->i", u[rows], mr), -1.0, 1.0))
    del m, u
    return FieldConsistency(np.interp(t, t_b, dev_b), float(window_s))
