"""Fast CSV text for float tables: ``'%.<d>f'`` cells, empty cells for NaN, formatted by numpy.

The bytes are exactly those of ``pandas.DataFrame.to_csv(float_format='%.6f', index=False)`` on an
all-float frame (and of Python's ``'%.6f' % value`` cell by cell), 10-20 times faster: each
cell is rounded to an integer number of 10^-d units, its digits come from a lookup table of
three-digit groups, and the cells are packed into fixed-width slots whose unused bytes are dropped
in one pass.  A cell whose exact decimal rounding cannot be decided from the float product (it lies
within rounding error of a half unit: about one cell in ten million), that is infinite, or whose
magnitude is 1e9 or more (or whose scaled value exceeds 2^51), puts its row through Python's
formatting instead.
"""

from __future__ import annotations

import os
import re

import numpy as np

__all__ = ["format_rows", "write_csv", "frame_to_csv"]

_LUT3 = np.frombuffer("".join(f"{i:03d}" for i in range(1000)).encode(), dtype=np.uint8).reshape(1000, 3)
_LUT3_U64 = (_LUT3[:, 0].astype(np.uint64) | (_LUT3[:, 1].astype(np.uint64) << np.uint64(8))
             | (_LUT3[:, 2].astype(np.uint64) << np.uint64(16)))
_POS16 = np.arange(16, dtype=np.int8)
_MAX_ABS = 1e9
#: Relative bound on the rounding error of ``|x| * 10**d`` (2^-52, with a margin over the 2^-53 needed).
_REL_ERR = 2.3e-16


def _python_row(row: np.ndarray, fmt: str, eol: str) -> bytes:
    return (",".join("" if v != v else fmt % v for v in row.tolist()) + eol).encode()


def _divmod1000(v):
    """``(v // 1000, v % 1000)`` for non-negative integer-valued floats below 2^52 (exact: the true
    quotient is an integer or at least 0.001 away from one, far above its rounding error)."""
    q = np.floor(v / 1000.0)
    return q, v - q * 1000.0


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
        fast = (a < _MAX_ABS) & (y < 2.0**51) & (np.abs(frac - 0.5) > _REL_ERR * y)
    slow = ~(fast | nan)
    slow_rows = np.flatnonzero(slow.any(axis=1)) if slow.any() else np.empty(0, np.intp)
    r = np.rint(np.where(fast, y, 0.0))  # integer-valued, < 2^51: float arithmetic below is exact
    ipart = np.floor(r / unit)
    fpart = r - ipart * unit
    imax = float(ipart.max())
    neg = np.signbit(x) & fast
    if d <= 6 and imax < 1e7 and eolb.size == 1:
        buf, mask = _slots16(ipart, fpart, fast, neg, d, int(eolb[0]), imax)
    else:
        buf, mask = _slots_general(ipart, fpart, fast, neg, d, eolb, imax)
    if slow_rows.size == 0:
        return buf[mask].tobytes()
    parts, r0 = [], 0
    for k in slow_rows.tolist():
        parts.append(buf[r0:k][mask[r0:k]].tobytes())
        parts.append(_python_row(x[k], fmt, eol))
        r0 = k + 1
    parts.append(buf[r0:][mask[r0:]].tobytes())
    return b"".join(parts)


def _ndigits(ipart, imax):
    nd = np.ones(ipart.shape, np.int8)
    p = 10.0
    while p <= imax:
        nd += ipart >= p
        p *= 10.0
    return nd


_SIGN_SET = np.array([0] + [0x2D << (8 * (7 - k)) for k in range(1, 8)], dtype=np.uint64)
_SIGN_CLEAR = np.array([~np.uint64(0)] + [~np.uint64(0xFF << (8 * (7 - k))) for k in range(1, 8)], dtype=np.uint64)
_MASKS: dict = {}


def _mask_table(d: int) -> np.ndarray:
    """Row ``code`` = kept bytes of a 16-byte slot: code 0 an empty cell, code ``1 + s`` a number
    starting at byte ``s``."""
    t = _MASKS.get(d)
    if t is None:
        pos = np.arange(16)
        end = 10 + d if d else 9
        t = np.stack([(pos >= 8) & (pos < 9)] + [(pos >= s) & (pos < end) for s in range(9)])
        _MASKS[d] = t
    return t


def _slots16(ipart, fpart, fast, neg, d, eol, imax):
    """Cells in 16-byte slots built as two little-endian 64-bit words (integer part < 10^7, at most
    6 decimals, one-byte line end): bytes 0-7 the sign and digits right-aligned, bytes 8-15 the
    point, the decimals and the separator.  ``imax`` bounds the integer parts (their digit count is
    only tested up to it).  Returns the (m, c, 16) bytes and the mask to keep."""
    m, c = ipart.shape
    u64 = np.uint64
    all_fast = bool(fast.all())
    q, g0 = _divmod1000(ipart)
    g2, g1 = _divmod1000(q)
    words = np.empty((m, c, 2), np.uint64)
    w = _LUT3_U64[g0.astype(np.intp)] << u64(40)
    w |= _LUT3_U64[g1.astype(np.intp)] << u64(16)
    w |= (g2.astype(np.uint64) + u64(48)) << u64(8)
    nd = _ndigits(ipart, imax).astype(np.intp)
    # The sign's byte replaces the leading '0' just before the first digit (byte 7 - nd).
    if neg.any():
        words[:, :, 0] = np.where(neg, (w & _SIGN_CLEAR[nd]) | _SIGN_SET[nd], w)
        start = 9 - nd - neg
    else:
        words[:, :, 0] = w
        start = 9 - nd
    sep = np.full(c, ord(","), np.uint64)
    sep[-1] = eol
    if d:
        hi, lo = _divmod1000(fpart * float(10 ** (6 - d)))
        w = u64(0x2E) | (_LUT3_U64[hi.astype(np.intp)] << u64(8)) | (_LUT3_U64[lo.astype(np.intp)] << u64(32))
        if d < 6:
            w &= u64((1 << (8 * (1 + d))) - 1)
        w |= sep << u64(8 * (1 + d))
        words[:, :, 1] = w if all_fast else np.where(fast, w, sep)
    else:
        words[:, :, 1] = sep
    # Kept bytes: [8 - nd - neg, 10 + d) for a number (no point when d = 0), [8, 9) for an empty cell.
    code = start if all_fast else np.where(fast, start, 0)
    mask = _mask_table(d)[code].reshape(m, c, 16)
    return words.view(np.uint8).reshape(m, c, 16), mask


def _slots_general(ipart, fpart, fast, neg, d, eolb, imax):
    """Cells in byte slots: a sign position and the digits right-aligned, the point, ``d`` decimals,
    the separator (or the line end).  Returns the (m, c, width) bytes and the mask to keep."""
    m, c = ipart.shape
    groups = 1 + int(imax >= 1e3) + int(imax >= 1e6) + int(imax >= 1e9)
    wi = 3 * groups + 1
    width = wi + (1 + d if d else 0) + max(1, eolb.size)
    buf = np.empty((m, c, width), np.uint8)
    mask = np.zeros((m, c, width), bool)
    if d:
        # Fraction groups from the right; up to two spare leading digits land on positions that the
        # integer digits and the point overwrite below.
        fend = wi + 1 + d
        rest = fpart
        for g in range(-(-d // 3)):
            rest, grp = _divmod1000(rest)
            start = fend - 3 * (g + 1)
            buf[:, :, start : start + 3] = _LUT3[grp.astype(np.intp)]
    rest = ipart
    for g in range(groups):
        rest, grp = _divmod1000(rest)
        start = wi - 3 * (g + 1)
        buf[:, :, start : start + 3] = _LUT3[grp.astype(np.intp)]
    sign_at = (wi - 1 - _ndigits(ipart, imax)).astype(np.int8)
    mask[:, :, :wi] = np.arange(wi, dtype=np.int8) > sign_at[:, :, None]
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
    return buf, mask


#: Cells formatted at once by :func:`write_csv`: :func:`format_rows` keeps about 130 bytes of
#: temporaries per cell, and blocks of up to about 10^5 cells stay in the cache (blocks of 160 000
#: cells took twice as long per cell as blocks of 32 768 on the dev machine).
CHUNK_CELLS = 1 << 15


def write_csv(path, names, n_rows: int, block, *, decimals: int = 6, eol: str = os.linesep,
              chunk_rows: int | None = None) -> None:
    """Write a header and ``n_rows`` float rows produced block by block.

    ``block(r0, r1)`` returns the rows ``r0:r1`` as an array of shape ``(r1 - r0, len(names))``; memory
    stays at one block whatever the table's length.  ``chunk_rows`` rows per block (default:
    :data:`CHUNK_CELLS` cells); the bytes do not depend on it.
    """
    if chunk_rows is None:
        chunk_rows = max(64, CHUNK_CELLS // max(1, len(names)))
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
