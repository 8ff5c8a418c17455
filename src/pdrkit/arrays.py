"""Array helpers shared by every module: runs of True, moving means, per-column interpolation, input
checks, symmetric banded solves, JSON-ready values.  A leaf module: it imports nothing from pdrkit but :mod:`pdrkit.errors`.

The three moving means differ only at the ends of the signal, and each caller depends on its own
edge rule, so each is kept under a name that says it.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from .errors import PdrkitError

__all__ = [
    "true_runs",
    "long_true_runs",
    "moving_mean_shrinking",
    "moving_mean_zero_padded",
    "moving_mean_edge_padded",
    "interp_columns",
    "InterpolatedColumns",
    "row_blocks",
    "as_vector",
    "as_en",
    "finite_rows",
    "solve_symmetric_banded",
    "is_finite_real",
    "json_values",
]


def is_finite_real(v) -> bool:
    """Whether ``v`` is a finite real number (Python's or numpy's; not a bool, a string or None).

    Parameters
    ----------
    v : object

    Returns
    -------
    bool
    """
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def json_values(x, digits: int | None = None):
    """``x`` (dicts, lists, tuples, arrays, numbers) as JSON values: dicts with str keys, lists,
    Python ints and floats, None for a float that is not finite (strict JSON has no NaN); floats
    rounded to ``digits`` decimals when given.  Anything else is returned as it is.

    Parameters
    ----------
    x : object
        Nested dicts, lists, tuples, ndarrays and numbers (walked recursively).
    digits : int or None
        Decimals to round floats to; None: not rounded.

    Returns
    -------
    object
        The JSON-ready value (tuples become lists, numpy integers Python ints).
    """
    if isinstance(x, dict):
        return {str(k): json_values(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_values(v, digits) for v in x]
    if isinstance(x, np.ndarray):
        return json_values(x.tolist(), digits)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return None if not math.isfinite(v) else (v if digits is None else round(v, digits))
    if isinstance(x, np.integer):
        return int(x)
    return x


def true_runs(mask) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (exclusive) indices of the runs of True in a 1-D boolean mask.

    Parameters
    ----------
    mask : array_like of bool, shape (n,)

    Returns
    -------
    starts, ends : ndarray of int, shape (k,)
        One pair per run, in order.
    """
    edge = np.zeros(1, dtype=np.int8)  # int8 throughout: a byte a sample, not int64's eight
    d = np.diff(np.concatenate([edge, np.asarray(mask, dtype=bool).view(np.int8), edge]))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def long_true_runs(t_s, mask, min_duration_s: float) -> list[tuple[int, int]]:
    """``(start, end)`` index pairs (end exclusive) of the runs of True that last at least
    ``min_duration_s`` seconds, from their first to their last sample's time ``t_s``.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Sample times, s, non-decreasing.
    mask : array_like of bool, shape (n,)
    min_duration_s : float
        Shortest run kept, s (a single sample lasts 0 s).

    Returns
    -------
    list of (int, int)
        In time order.
    """
    starts, ends = true_runs(mask)
    return [(s, e) for s, e in zip(starts, ends) if t_s[e - 1] - t_s[s] >= min_duration_s]


def moving_mean_shrinking(x: np.ndarray, window_samples: float) -> np.ndarray:
    """Centred mean over ``round(window_samples)`` samples; near the ends, the mean of the samples
    that exist (the window shrinks).  A window of one sample or less returns ``x`` itself.

    Parameters
    ----------
    x : ndarray, shape (n,)
    window_samples : float
        Window length, samples (rounded to a whole number).

    Returns
    -------
    ndarray, shape (n,)
        A new array, or ``x`` itself (not a copy) for a window of one sample or less.
    """
    w = int(round(window_samples))
    if w <= 1:
        return x
    c = np.concatenate([[0.0], np.cumsum(x)])
    half = w // 2
    out = np.empty(x.size)
    for rows in row_blocks(x.size):  # a block of rows at a time (memory of long recordings; the same numbers)
        k = np.arange(rows.start, rows.stop)
        lo = np.clip(k - half, 0, x.size)
        hi = np.clip(k - half + w, 0, x.size)
        out[rows] = (c[hi] - c[lo]) / (hi - lo)
    return out


def finite_rows(a) -> np.ndarray:
    """Which rows of ``a`` (shape (n, k)) hold only finite values: ``np.all(np.isfinite(a), axis=1)``,
    one column at a time (a reduction over 3 columns per row is about 15 times slower).

    Parameters
    ----------
    a : array_like, shape (n, k)
        Any other shape is reduced over all axes but the first (a 1-D array: its elements).

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    fin = np.isfinite(np.asarray(a, dtype=float))
    if fin.ndim != 2 or fin.shape[1] == 0:
        return np.all(fin, axis=1) if fin.ndim == 2 else np.all(fin.reshape(fin.shape[0], -1), axis=1)
    ok = fin[:, 0].copy()
    for i in range(1, fin.shape[1]):
        ok &= fin[:, i]
    return ok


def moving_mean_zero_padded(x, w: int) -> np.ndarray:
    """Mean over ``w`` samples centred as ``np.convolve(x, np.ones(w) / w, mode="same")`` (zeros
    beyond the ends), by cumulative sums: O(n) whatever the window.

    Parameters
    ----------
    x : array_like, shape (n,)
    w : int
        Window length, samples, >= 1.

    Returns
    -------
    ndarray, shape (n,)
        Each window's sum divided by ``w`` (so the ends are pulled towards 0).
    """
    x = np.asarray(x, float)
    n = x.shape[0]
    c = np.zeros(n + 1)
    np.cumsum(x, out=c[1:])
    # Sample i sums c[hi_i] - c[lo_i] with lo_i = clip(i - b, 0, n), hi_i = clip(i + f, 0, n): taken
    # as slices of c (no index arrays), the same subtractions and the same division.
    b, f = w // 2, (w - 1) // 2 + 1
    lo = np.clip(np.arange(n) - b, 0, n) if n <= 2 * (b + f) else None
    if lo is not None:  # short input: the index form
        hi = np.clip(np.arange(n) + f, 0, n)
        return (c[hi] - c[lo]) / w
    out = np.empty(n)
    out[:b] = c[f:f + b]  # lo = 0 (c[0] = 0: x - 0 is x)
    np.subtract(c[b + f:n + 1], c[: n + 1 - b - f], out=out[b:n + 1 - f])
    out[n + 1 - f:] = c[n] - c[n + 1 - f - b:n - b]  # hi = n
    out /= w
    return out


def moving_mean_edge_padded(x: np.ndarray, w: int) -> np.ndarray:
    """Centred moving average of ``w`` samples, edges padded with the end values.  A window of one
    sample or less returns ``x`` itself.

    Parameters
    ----------
    x : ndarray, shape (n,)
        n >= 1 when ``w > 1``.
    w : int
        Window length, samples.

    Returns
    -------
    ndarray, shape (n,)
    """
    if w <= 1:
        return x
    pad = w // 2
    padded = np.concatenate([np.full(pad, x[0]), x, np.full(w - 1 - pad, x[-1])])
    c = np.concatenate([[0.0], np.cumsum(padded)])
    return (c[w:] - c[:-w]) / w


def interp_columns(t_out, t, values, *, left=None, right=None, subtract=None, transform=None) -> np.ndarray:
    """Each column of ``values`` (shape (m, k), sampled at ``t``, shape (m,)) linearly interpolated
    at ``t_out`` (shape (n,)): shape (n, k).  ``left``/``right`` as in :func:`numpy.interp`
    (default: hold the end values).  ``transform`` (a row-wise function of an (r, k) block, e.g. a
    calibration) and then ``subtract`` (k,) are applied to ``values`` first.

    A block of output rows at a time (:class:`InterpolatedColumns`): only the samples around those
    times are transformed and interpolated, so no (m, k) temporary is made, and the values are those
    of interpolating the whole transformed array (``t`` increasing, as :func:`numpy.interp` needs).

    Parameters
    ----------
    t_out : array_like, shape (n,)
        Output times.
    t : array_like, shape (m,)
        Sample times, increasing, same unit as ``t_out``.
    values : array_like, shape (m, k)
        Samples, one column per component.
    left, right : float, optional
        Values before ``t[0]`` and after ``t[-1]``; default the end values.
    subtract : array_like, shape (k,), optional
        Subtracted from every row (after ``transform``), e.g. a bias.
    transform : callable, optional
        Row-wise function of an (r, k) block returning an (r, k) block.

    Returns
    -------
    ndarray, shape (n, k)

    Raises
    ------
    PdrkitError
        ``subtract`` does not have one value per column.
    """
    lazy = InterpolatedColumns(t_out, t, values, left=left, right=right, subtract=subtract, transform=transform)
    if lazy.fallback is not None:
        return lazy.fallback
    out = np.empty(lazy.shape)
    for rows in row_blocks(lazy.shape[0]):
        out[rows] = lazy[rows]
    return out


class InterpolatedColumns:
    """:func:`interp_columns` computed when its rows are asked for: ``x[a:b]`` is rows ``a:b`` of
    ``interp_columns(t_out, t, values, ...)`` (the same values), made from the samples around those
    times only; ``shape`` is (n, k).  For a long (n, k) array used a block of rows at a time
    (e.g. :func:`pdrkit.heading.field_consistency.field_consistency`), without holding all of it.
    """

    def __init__(self, t_out, t, values, *, left=None, right=None, subtract=None, transform=None):
        v = np.asarray(values)
        self.fallback = None
        sub = None if subtract is None else np.asarray(subtract, dtype=float)
        if sub is not None and (v.ndim != 2 or sub.shape != (v.shape[1],)):
            raise PdrkitError(f"'subtract' must have one value per column ({v.shape[-1]}); got shape {sub.shape}")
        t_out = np.asarray(t_out)
        if v.ndim != 2 or v.shape[1] == 0 or t_out.ndim != 1 or np.iscomplexobj(v):
            v = v if transform is None else transform(v)
            v = v if sub is None else v - sub
            self.fallback = np.column_stack([np.interp(t_out, t, v[:, i], left=left, right=right) for i in range(v.shape[1])])
            self.shape = self.fallback.shape
            return
        self.t_out, self.t, self.v = t_out, np.asarray(t), v
        self.left, self.right, self.sub, self.transform = left, right, sub, transform
        self.shape = (t_out.shape[0], v.shape[1])
        self.ndim = 2

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, rows: slice) -> np.ndarray:
        if self.fallback is not None:
            return self.fallback[rows]
        if not isinstance(rows, slice):
            raise PdrkitError("InterpolatedColumns: index with a slice of rows")
        x = self.t_out[rows]
        out = np.empty((x.shape[0], self.shape[1]))
        if x.shape[0] == 0:
            return out
        # the samples that bracket these times (plus one each side): np.interp finds the same
        # interval in them as in the whole array, and holds the same end values outside it
        fin = x[~np.isnan(x)]
        if fin.size:
            lo = max(int(np.searchsorted(self.t, fin.min(), side="right")) - 1, 0)
            hi = min(int(np.searchsorted(self.t, fin.max(), side="right")) + 1, self.t.shape[0])
        else:
            lo, hi = 0, min(2, self.t.shape[0])
        t, v = self.t[lo:hi], self.v[lo:hi]
        if self.transform is not None:
            v = self.transform(v)
        for i in range(self.shape[1]):
            col = np.ascontiguousarray(v[:, i], dtype=float) if self.sub is None else v[:, i] - self.sub[i]
            # (``left``/``right`` apply only where the slice starts or ends with the whole array)
            out[:, i] = np.interp(x, t, col, left=self.left, right=self.right)
        return out


def as_vector(name: str, value, *, allow_scalar_for: int | None = None) -> np.ndarray:
    """``value`` as a 1-D float array; a scalar becomes ``allow_scalar_for`` copies when that is
    given.  Raises PdrkitError naming ``name`` otherwise.

    Parameters
    ----------
    name : str
        The argument's name, for the message.
    value : array_like
    allow_scalar_for : int or None
        Length of the array a scalar becomes; None: a scalar is an error.

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    PdrkitError
        ``value`` is not 1-D (nor an allowed scalar).
    """
    a = np.asarray(value, dtype=float)
    if a.ndim == 0 and allow_scalar_for is not None:
        return np.full(allow_scalar_for, float(a))
    if a.ndim != 1:
        raise PdrkitError(f"'{name}' must be a 1-D array, got shape {a.shape}")
    return a


def as_en(name: str, value) -> np.ndarray:
    """``value`` as an (n, 2) float array of (east, north) metres; raises PdrkitError naming
    ``name`` otherwise.

    Parameters
    ----------
    name : str
        The argument's name, for the message.
    value : array_like, shape (n, 2)

    Returns
    -------
    ndarray, shape (n, 2)

    Raises
    ------
    PdrkitError
        ``value`` is not of shape (n, 2).
    """
    a = np.asarray(value, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2:
        raise PdrkitError(f"'{name}' must be an (n, 2) array of (east, north) metres, got shape {a.shape}")
    return a


#: Rows per block where a row-wise computation runs in blocks (the memory of long recordings: a
#: block's temporaries instead of the whole array's).
ROW_BLOCK = 65536


def row_blocks(n: int, block: int = ROW_BLOCK):
    """Slices ``[0, block), [block, 2 block), ...`` covering ``range(n)`` (none for n = 0).

    Parameters
    ----------
    n : int
        Rows to cover.
    block : int
        Rows per slice (the last may be shorter), > 0.

    Returns
    -------
    list of slice
    """
    return [slice(r, min(r + block, n)) for r in range(0, n, block)]


def solve_symmetric_banded(diagonals, rhs) -> np.ndarray:
    """``A x = rhs`` for a symmetric banded ``A`` (``scipy.linalg.solve_banded``, LU with pivoting).

    Parameters
    ----------
    diagonals : sequence of ndarray
        ``A``'s diagonal (n,) and its upper diagonals, the d-th of shape (n - d,).
    rhs : ndarray, shape (n,) or (n, r)

    Returns
    -------
    ndarray, shaped like ``rhs``

    Raises
    ------
    numpy.linalg.LinAlgError
        ``A`` is singular.
    """
    from scipy.linalg import solve_banded  # imported here: only long recordings come here (0.4 s)

    u = len(diagonals) - 1
    n = diagonals[0].shape[0]
    ab = np.zeros((2 * u + 1, n))  # LAPACK's band layout: ab[u + i - j, j] = A[i, j]
    for d, band in enumerate(diagonals):
        ab[u - d, d:] = band
        ab[u + d, :n - d] = band
    return solve_banded((u, u), ab, rhs, check_finite=False)
