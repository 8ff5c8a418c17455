"""Fast CSV text for float tables: ``'%.<d>f'`` cells, empty cells for NaN, formatted by numpy.

The bytes are exactly those of ``pandas.DataFrame.to_csv(float_format='%.6f', index=False)`` on an
all-float frame (and of Python's ``'%.6f' % value`` cell by cell), at about ten times the speed:
each cell is rounded as an integer number of 10^-d units and its digits come from a lookup table.
A cell whose exact decimal rounding cannot be decided from the float product (within rounding error
of a half unit, about one cell in ten million), or that is infinite or of magnitude 1e9 or more,
puts its row through Python's formatting instead.
"""

from __future__ import annotations

import os
import re

import numpy as np

__all__ = ["format_rows", "write_csv", "frame_to_csv"]

_LUT3 = np.frombuffer("".join(f"{i:03d}" for i in range(1000)).encode(), dtype=np.uint8).reshape(1000, 3)
_MAX_ABS = 1e9
#: Relative bound on the rounding error of ``|x| * 10**d`` (2^-52, with a margin over the 2^-53 needed).
_REL_ERR = 2.3e-16


def _python_row(row: np.ndarray, fmt: str, eol: str) -> bytes:
    return (",".join("" if v != v else fmt % v for v in row.tolist()) + eol).encode()


def format_rows(x, decimals: int = 6, *, eol: str = os.linesep) -> bytes:
    """CSV text of the rows of ``x``.

    Parameters
    ----------
    x : array_like, shape (m, c)
        Floats; NaN gives an empty cell.
    decimals : int
        Digits after the point, 0-9 (``'%.<decimals>f'``).
    eol : str
        Line terminator after every row.

    Returns
    -------
    bytes
        ``''.join(','.join('' if isnan(v) else '%.<d>f' % v for v in row) + eol for row in x)``
        encoded as ASCII.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"'x' must be a 2-D array; got shape {x.shape}")
    if not (isinstance(decimals, (int, np.integer)) and 0 <= decimals <= 9):
        raise ValueError(f"'decimals' must be an integer in 0-9; got {decimals!r}")
    m, c = x.shape
    if m == 0:
        return b""
    if c == 0:
        return eol.encode() * m
    d = int(decimals)
    fmt = f"%.{d}f"
    eolb = np.frombuffer(eol.encode(), np.uint8)
    nan = np.isnan(x)
    a = np.abs(x)
    unit = float(10**d)
    y = a * unit
    with np.errstate(invalid="ignore"):
        frac = y - np.floor(y)
        fast = (a < _MAX_ABS) & (np.abs(frac - 0.5) > _REL_ERR * y)
    slow_rows = np.flatnonzero(np.any(~fast & ~nan, axis=1))
    r = np.rint(np.where(fast, y, 0.0)).astype(np.int64)
    ipart = r // (10**d)
    fpart = r - ipart * (10**d)
    imax = int(ipart.max())
    groups = 1 + int(imax >= 10**3) + int(imax >= 10**6) + int(imax >= 10**9)
    ndig = np.ones((m, c), np.int8)
    p = 10
    while p <= imax:
        ndig += ipart >= p
        p *= 10
    wi = 3 * groups + 1  # a sign position, then 3*groups digit positions, right-aligned
    fg = -(-d // 3)  # 3-digit groups of the fraction
    ws = max(1, eolb.size)
    width = wi + (1 + d if d else 0) + ws
    buf = np.empty((m, c, width), np.uint8)
    mask = np.zeros((m, c, width), bool)
    if d:
        # Fraction groups from the right; up to two spare leading digits land on positions that the
        # integer digits and the point overwrite below.
        fend = wi + 1 + d
        rest = fpart
        for g in range(fg):
            q = rest // 1000
            start = fend - 3 * (g + 1)
            buf[:, :, start : start + 3] = _LUT3[rest - q * 1000]
            rest = q
    rest = ipart
    for g in range(groups):
        q = rest // 1000
        start = wi - 3 * (g + 1)
        buf[:, :, start : start + 3] = _LUT3[rest - q * 1000]
        rest = q
    sign_at = (wi - 1 - ndig).astype(np.intp)
    mask[:, :, :wi] = np.arange(wi, dtype=np.int8) > sign_at[:, :, None].astype(np.int8)
    neg = np.signbit(x) & fast
    ri, ci = np.nonzero(neg)
    buf[ri, ci, sign_at[neg]] = ord("-")
    mask[ri, ci, sign_at[neg]] = True
    num_end = wi
    if d:
        buf[:, :, wi] = ord(".")
        mask[:, :, wi : wi + 1 + d] = True
        num_end = wi + 1 + d
    mask[:, :, :num_end] &= fast[:, :, None]
    buf[:, :-1, num_end] = ord(",")
    mask[:, :-1, num_end] = True
    buf[:, -1, num_end : num_end + eolb.size] = eolb
    mask[:, -1, num_end : num_end + eolb.size] = True
    if slow_rows.size == 0:
        return buf[mask].tobytes()
    parts, r0 = [], 0
    for k in slow_rows.tolist():
        parts.append(buf[r0:k][mask[r0:k]].tobytes())
        parts.append(_python_row(x[k], fmt, eol))
        r0 = k + 1
    parts.append(buf[r0:][mask[r0:]].tobytes())
    return b"".join(parts)


def write_csv(path, names, n_rows: int, block, *, decimals: int = 6, eol: str = os.linesep,
              chunk_rows: int = 1 << 15) -> None:
    """Write a header and ``n_rows`` float rows produced block by block.

    ``block(r0, r1)`` returns the rows ``r0:r1`` as an array of shape ``(r1 - r0, len(names))``; memory
    stays at one block whatever the table's length.
    """
    with open(path, "wb") as fh:
        fh.write((",".join(names) + eol).encode())
        for r0 in range(0, n_rows, chunk_rows):
            r1 = min(r0 + chunk_rows, n_rows)
            fh.write(format_rows(block(r0, r1), decimals, eol=eol))


def frame_to_csv(frame, path, *, float_format: str = "%.6f") -> None:
    """``frame.to_csv(path, index=False, float_format=float_format)``, the same bytes, fast.

    The fast path takes frames whose columns are all float64 with plain string names and a
    ``'%.<d>f'`` format; anything else goes to pandas unchanged.
    """
    m = re.fullmatch(r"%\.(\d)f", float_format)
    names = [c for c in frame.columns]
    plain = all(isinstance(c, str) and not any(ch in c for ch in ',"\r\n') for c in names)
    if m is None or not plain or len(names) == 0 or not all(dt == np.float64 for dt in frame.dtypes):
        frame.to_csv(path, index=False, float_format=float_format)
        return
    values = frame.to_numpy(dtype=np.float64)
    write_csv(path, names, values.shape[0], lambda r0, r1: values[r0:r1], decimals=int(m.group(1)))
