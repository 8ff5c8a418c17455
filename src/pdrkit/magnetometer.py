"""Magnetometer hard- and soft-iron calibration with MATLAB ``magcal`` semantics.

``calibrate_magnetometer(mag_uT)`` returns a :class:`MagneticCalibration` with a soft-iron matrix
``A`` (3, 3), a hard-iron offset ``b`` (3,) in uT and the field strength ``field_strength_uT``, such
that the corrected samples ``(mag_uT - b) @ A`` lie on a sphere of radius ``field_strength_uT``.  As in
``magcal``, ``A`` is symmetric with determinant 1, so ``field_strength_uT`` is the geometric mean of
the fitted ellipsoid's semi-axes.

Fits (``fit=``):

``"eye"``
    ``A`` is the identity; only the offset ``b`` is fitted (a sphere).
``"diag"``
    ``A`` is diagonal (an axis-aligned ellipsoid).
``"sym"``
    ``A`` is a full symmetric matrix (a general ellipsoid).
``"auto"``
    The most general of those that the coverage of the samples supports and that improves the
    residual by at least 10 % over the next simpler fit.

The samples people actually have rarely cover a sphere: a phone held nearly level while walking or
turning on a table sweeps a *ring* (a circle in one plane).  A sphere or ellipsoid fit is then
undetermined along the ring's normal.  :func:`calibrate_magnetometer` measures the coverage and falls
back to what the data supports, saying so in ``notes``:

``"plane"``
    Samples on a ring: a circle fit gives the offset in the ring's plane (the horizontal plane when the
    gravity direction ``up`` is given); the offset along its normal is set from ``expected_field_uT``
    (e.g. the World Magnetic Model's total intensity) when given, else 0.
``"none"``
    Too little rotation to fit anything: ``A = I``, ``b = 0``.

Coverage is measured as the spread of the unit directions of ``mag - b`` about their mean: the square
root of the smallest eigenvalue of their covariance, 0.577 for a full sphere, about 0.29 for a
hemisphere and 0 for a ring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .arrays import row_blocks
from .errors import PdrkitError

__all__ = ["MagneticCalibration", "calibrate_magnetometer", "calibrate_with_gyroscope", "FITS"]

#: Fit kinds accepted by :func:`calibrate_magnetometer`.
FITS = ("auto", "eye", "diag", "sym")

#: Minimum number of samples for any fit.
MIN_SAMPLES = 20

#: Direction spread (see module docstring) needed for each 3-D fit.  A hemisphere gives 0.29, a
#: full sphere 0.577; walks with a nearly level phone give 0.10-0.15 and turns on a table about 0.01.
_MIN_SPREAD_3D = {"eye": 0.20, "diag": 0.25, "sym": 0.30}
#: In-plane direction spread needed for the ring (plane) fit: 0.31 for a half circle, 0.71 for a full one.
_MIN_SPREAD_RING = 0.25
#: The ring (or sphere) must be large against the field: a phone that did not rotate gives a "ring" of noise.
_MIN_RADIUS_FRACTION = 0.15
#: Outliers for the robust refit: beyond this many robust standard deviations of the relative radius
#: deviation, and beyond this fraction of the field.
_OUTLIER_SIGMAS = 3.0
_OUTLIER_FLOOR = 0.05
#: A more general fit must reduce the relative residual by this factor to be chosen by ``"auto"``.
_AUTO_IMPROVEMENT = 0.9
#: A 3-D fit must explain the samples this well (RMS of |corrected| - R over R); calibration rotations
#: give 0.01-0.05, indoor walks whose field is distorted by the building 0.15 and more.
_MAX_RESIDUAL_3D = 0.08
#: Largest plausible ratio of the fitted ellipsoid's longest to shortest semi-axis (soft iron in phones
#: distorts by a few percent, MATLAB's own magcal example by 2.5; an algebraic fit on poor coverage returns wilder shapes).
_MAX_AXIS_RATIO = 3.0


@dataclass(frozen=True, eq=False)
class MagneticCalibration:
    """Hard- and soft-iron correction: ``corrected = (mag_uT - b) @ A``.

    Attributes
    ----------
    A : ndarray, shape (3, 3)
        Soft-iron correction, symmetric, determinant 1 (identity for ``"eye"``, ``"plane"``, ``"none"``).
    b : ndarray, shape (3,)
        Hard-iron offset, uT.
    field_strength_uT : float
        Radius of the sphere the corrected samples lie on, uT.
    fit : str
        Fit used: ``"eye"``, ``"diag"``, ``"sym"``, ``"plane"``, ``"gyro"`` (:func:`calibrate_with_gyroscope`)
        or ``"none"``.
    notes : tuple of str
        What was detected and decided (coverage, fallbacks).
    residual : float
        RMS of ``|corrected| - field_strength_uT`` over the fitted samples, divided by
        ``field_strength_uT``; for ``"plane"`` the same for the in-plane circle; nan when not fitted.
    coverage : float
        Direction spread of the fitted samples (module docstring); nan when not measured.
    """

    A: np.ndarray
    b: np.ndarray
    field_strength_uT: float
    fit: str
    notes: tuple = field(default_factory=tuple)
    residual: float = float("nan")
    coverage: float = float("nan")

    def __post_init__(self) -> None:
        A = np.array(self.A, dtype=float).reshape(3, 3)
        b = np.array(self.b, dtype=float).reshape(3)
        A.setflags(write=False)
        b.setflags(write=False)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "field_strength_uT", float(self.field_strength_uT))
        object.__setattr__(self, "notes", tuple(self.notes))

    def apply(self, mag_uT) -> np.ndarray:
        """Corrected field ``(mag_uT - b) @ A``, uT, same shape as ``mag_uT`` ((n, 3) or (3,)).

        The product is three multiply-adds per row in elementwise arithmetic, not a BLAS matrix
        product, so a row's result does not depend on how many rows are given at once nor on the
        CPU's BLAS kernel (on an AMD machine, OpenBLAS gave a few rows of a small block values one
        unit in the last place away from the same rows in a large one).

        Parameters
        ----------
        mag_uT : array_like, shape (n, 3) or (3,)
            Raw magnetic field samples, device frame, uT.

        Returns
        -------
        ndarray, the shape of ``mag_uT``
            Corrected field, uT.

        Raises
        ------
        PdrkitError
            The last axis of ``mag_uT`` is not of length 3.
        """
        m = np.asarray(mag_uT, dtype=float)
        if m.shape[-1:] != (3,):
            raise PdrkitError(f"'mag_uT' must have shape (n, 3) or (3,); got {m.shape}")
        if m.ndim != 2:
            return self._product(m[None, :])[0]
        out = np.empty(m.shape, dtype=np.result_type(m, self.A))
        for rows in row_blocks(m.shape[0]):  # a block at a time: no (n, 3) temporary for m - b
            out[rows] = self._product(m[rows])
        return out

    def _product(self, m: np.ndarray) -> np.ndarray:
        d = m - self.b
        A = np.asarray(self.A, dtype=float)
        return d[:, 0:1] * A[0] + d[:, 1:2] * A[1] + d[:, 2:3] * A[2]

    @property
    def is_identity(self) -> bool:
        return self.fit == "none"

    @classmethod
    def identity(cls, field_strength_uT: float = float("nan"), notes=()) -> "MagneticCalibration":
        """No correction (``A = I``, ``b = 0``).

        Parameters
        ----------
        field_strength_uT : float
            Field strength to record, uT; default nan (unknown).
        notes : iterable of str
            Why there is no correction.

        Returns
        -------
        MagneticCalibration
            With ``fit == "none"`` (so :attr:`is_identity`), residual and coverage nan.
        """
        return cls(np.eye(3), np.zeros(3), field_strength_uT, "none", tuple(notes))

    def to_dict(self) -> dict:
        """JSON-ready description (``A`` as nested lists, ``b_uT``, ``field_strength_uT``...)."""

        def num(x):
            return None if not np.isfinite(x) else round(float(x), 6)

        return {
            "fit": self.fit,
            "A": [[round(float(v), 9) for v in row] for row in self.A],
            "b_uT": [round(float(v), 6) for v in self.b],
            "field_strength_uT": num(self.field_strength_uT),
            "residual": num(self.residual),
            "coverage": num(self.coverage),
            "notes": list(self.notes),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "MagneticCalibration":
        """Inverse of :meth:`to_dict`.

        Parameters
        ----------
        d : dict
            ``"A"`` (3 x 3 nested lists) and ``"b_uT"`` (3 numbers, uT) are required;
            ``"field_strength_uT"`` (uT), ``"residual"`` and ``"coverage"`` may be missing or None
            (nan), ``"fit"`` defaults to ``"sym"`` and ``"notes"`` to none.

        Returns
        -------
        MagneticCalibration

        Raises
        ------
        PdrkitError
            A required key is missing or a value has the wrong type or shape.
        """
        try:
            return cls(
                A=np.asarray(d["A"], dtype=float),
                b=np.asarray(d["b_uT"], dtype=float),
                field_strength_uT=float("nan") if d.get("field_strength_uT") is None else d["field_strength_uT"],
                fit=str(d.get("fit", "sym")),
                notes=tuple(d.get("notes", ())),
                residual=float("nan") if d.get("residual") is None else d["residual"],
                coverage=float("nan") if d.get("coverage") is None else d["coverage"],
            )
        except (KeyError, TypeError, ValueError) as e:
            raise PdrkitError(f"not a magnetometer calibration ({type(e).__name__}: {e})") from e


def calibrate_magnetometer(mag_uT, *, fit: str = "auto", expected_field_uT: float | None = None, up=None,
                           expected_up_uT: float | None = None) -> MagneticCalibration:
    """Fit hard- and soft-iron corrections to raw magnetometer samples (MATLAB ``magcal``).

    Parameters
    ----------
    mag_uT : array_like, shape (n, 3)
        Raw magnetic field samples in the device frame, uT; n >= 20.  They should come from the phone
        being turned through many orientations (a figure-8 calibration) for the 3-D fits.
    fit : {"auto", "eye", "diag", "sym"}
        Kind of correction (module docstring).  An explicit fit that the coverage does not support
        falls back to the most general supported one, with a note.
    expected_field_uT : float, optional
        Magnitude of the Earth's field where the samples were taken (e.g.
        :func:`pdrkit.geomag.magnetic_field`'s ``total_intensity_uT``).  Used only for a ring, to set
        the offset along the vertical so the field has this magnitude.
    up : array_like, shape (n, 3), optional
        Upward unit vector per sample in the device frame (the low-passed accelerometer).  Used only for
        a ring: the circle is fitted to each sample's horizontal component, so a tilted phone's vertical
        field does not leak into it.
    expected_up_uT : float, optional
        The Earth's field's upward component there, uT (negative where it points down, as in the
        northern hemisphere: ``-total * sin(inclination)``).  Used only for a ring, with
        ``expected_field_uT``: its sign picks which of the two offsets along the vertical that give
        the expected magnitude is the one (without it, the smaller; an offset along the vertical
        larger than the vertical field itself then came out on the wrong side and flipped the dip).

    Returns
    -------
    MagneticCalibration

    Raises
    ------
    PdrkitError
        ``mag_uT`` is not (n, 3), has non-finite values or fewer than 20 samples; ``fit`` unknown.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> u = rng.normal(size=(500, 3)); u /= np.linalg.norm(u, axis=1, keepdims=True)
    >>> raw = 50 * u @ np.diag([1.1, 0.95, 1.0]) + [10.0, -5.0, 3.0]
    >>> cal = calibrate_magnetometer(raw)
    >>> cal.fit, np.round(cal.b, 3).tolist()
    ('diag', [10.0, -5.0, 3.0])
    """
    m = _validate(mag_uT)
    if up is not None:
        up = np.asarray(up, dtype=float)
        if up.shape != m.shape or not np.all(np.isfinite(up)):
            raise PdrkitError(f"'up' must be a finite array of shape {m.shape} like 'mag_uT'; got {up.shape}")
        norms = np.linalg.norm(up, axis=1, keepdims=True)
        if np.any(norms == 0):
            raise PdrkitError("'up' has zero vectors")
        up = up / norms
    if fit not in FITS:
        raise PdrkitError(f"'fit' must be one of {', '.join(FITS)}; got {fit!r}")
    if expected_field_uT is not None and not (np.isfinite(expected_field_uT) and expected_field_uT > 0):
        raise PdrkitError(f"'expected_field_uT' must be a positive number of uT; got {expected_field_uT!r}")
    if expected_up_uT is not None and not np.isfinite(expected_up_uT):
        raise PdrkitError(f"'expected_up_uT' must be a number of uT; got {expected_up_uT!r}")
    expected = None if expected_field_uT is None else (expected_field_uT, expected_up_uT)
    cal = _calibrate(m, fit, expected, up, [])
    if cal.fit == "none":
        return cal
    # One robust pass: leave out samples far off the fitted sphere (magnetic disturbances) and refit.
    dev = np.abs(np.linalg.norm(cal.apply(m), axis=1) / cal.field_strength_uT - 1.0)
    limit = max(_OUTLIER_SIGMAS * 1.4826 * float(np.median(dev)), _OUTLIER_FLOOR)
    keep = dev <= limit
    n_out = int(np.sum(~keep))
    if n_out == 0 or keep.sum() < max(MIN_SAMPLES, 0.5 * m.shape[0]):
        return cal
    refit = _calibrate(m[keep], fit, expected, None if up is None else up[keep], [])
    if refit.fit == "none":
        return cal
    note = (
        f"{n_out} samples ({100 * n_out / m.shape[0]:.1f} %) whose field was more than {100 * limit:.0f} % off "
        "the fitted sphere were left out (magnetic disturbances) and the fit repeated"
    )
    return MagneticCalibration(refit.A, refit.b, refit.field_strength_uT, refit.fit, refit.notes + (note,), refit.residual, refit.coverage)


def _calibrate(m, fit, expected, up, notes) -> MagneticCalibration:
    median_norm = float(np.median(np.linalg.norm(m, axis=1)))

    sphere = _fit_sphere(m)
    spread3 = _direction_spread(m - sphere[0]) if sphere is not None else 0.0
    spread_ok = sphere is not None and sphere[1] >= _MIN_RADIUS_FRACTION * max(median_norm, 1e-9)
    supported = [k for k in ("eye", "diag", "sym") if spread_ok and spread3 >= _MIN_SPREAD_3D[k]]

    candidates = {}
    if supported:
        candidates["eye"] = _calibration_from_sphere(m, sphere, spread3)
        for kind in ("diag", "sym"):
            if kind in supported:
                c = _fit_ellipsoid(m, kind)
                if c is None:
                    notes.append(f"{kind} fit failed (not an ellipsoid or axis ratio above {_MAX_AXIS_RATIO})")
                    supported.remove(kind)
                else:
                    candidates[kind] = c
        best = min(c.residual for c in candidates.values())
        if best > _MAX_RESIDUAL_3D:
            notes.append(
                f"best 3-D fit residual {best:.3f} exceeds {_MAX_RESIDUAL_3D}: the field is distorted, "
                "3-D fits not trusted"
            )
            supported, candidates = [], {}

    if not supported:
        if fit != "auto":
            notes.append(f"requested fit {fit!r} is not supported by the samples' coverage")
        return _fit_plane(m, expected, median_norm, notes, spread3, up)

    if fit == "auto":
        chosen = "eye"
        for kind in ("diag", "sym"):
            if kind in candidates and candidates[kind].residual < _AUTO_IMPROVEMENT * candidates[chosen].residual:
                chosen = kind
        notes.append(
            f"auto: coverage {spread3:.2f} supports {', '.join(supported)}; chose {chosen} "
            f"(relative residual {candidates[chosen].residual:.4f})"
        )
    elif fit in candidates:
        chosen = fit
    else:
        chosen = supported[-1]
        notes.append(
            f"requested fit {fit!r} needs coverage {_MIN_SPREAD_3D[fit]:.2f} (got {spread3:.2f}) "
            f"or failed; used {chosen}"
        )
    c = candidates[chosen]
    return MagneticCalibration(c.A, c.b, c.field_strength_uT, chosen, tuple(notes), c.residual, spread3)


def _validate(mag_uT) -> np.ndarray:
    try:
        m = np.asarray(mag_uT, dtype=float)
    except (TypeError, ValueError) as e:
        raise PdrkitError(f"'mag_uT' must be a numeric (n, 3) array ({e})") from e
    if m.ndim != 2 or m.shape[1] != 3:
        raise PdrkitError(f"'mag_uT' must have shape (n, 3); got {m.shape}")
    if not np.all(np.isfinite(m)):
        bad = int(np.sum(~np.all(np.isfinite(m), axis=1)))
        raise PdrkitError(f"'mag_uT' has {bad} rows with non-finite values")
    if m.shape[0] < MIN_SAMPLES:
        raise PdrkitError(f"'mag_uT' needs at least {MIN_SAMPLES} samples to calibrate; got {m.shape[0]}")
    return m


def _direction_spread(v: np.ndarray) -> float:
    """sqrt of the smallest eigenvalue of the covariance of the unit vectors along the rows of v."""
    n = np.linalg.norm(v, axis=1)
    u = v[n > 0] / n[n > 0, None]
    if len(u) < 3:
        return 0.0
    ev = np.linalg.eigvalsh(np.cov(u.T))
    return float(np.sqrt(max(ev[0], 0.0)))


def _fit_sphere(m: np.ndarray):
    """Linear least-squares sphere |m - b| = R; returns (b, R) or None."""
    mu = m.mean(axis=0)
    c = m - mu
    X = np.column_stack([2 * c, np.ones(len(c))])
    p, *_ = np.linalg.lstsq(X, np.einsum("ij,ij->i", c, c), rcond=None)
    r2 = p[3] + p[:3] @ p[:3]
    if not np.isfinite(r2) or r2 <= 0:
        return None
    return mu + p[:3], float(np.sqrt(r2))


def _relative_residual(corrected: np.ndarray, radius: float) -> float:
    return float(np.sqrt(np.mean((np.linalg.norm(corrected, axis=1) - radius) ** 2)) / radius)


def _calibration_from_sphere(m, sphere, spread) -> MagneticCalibration:
    b, R = sphere
    return MagneticCalibration(np.eye(3), b, R, "eye", (), _relative_residual(m - b, R), spread)


def _fit_ellipsoid(m: np.ndarray, kind: str):
    """Algebraic ellipsoid fit (diag: axis-aligned; sym: general), normalised data, SVD null vector."""
    mu = m.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((m - mu) ** 2, axis=1))))
    x, y, z = ((m - mu) / scale).T
    one = np.ones_like(x)
    if kind == "diag":
        D = np.column_stack([x * x, y * y, z * z, x, y, z, one])
    else:
        D = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, x, y, z, one])
    _, _, vt = np.linalg.svd(D, full_matrices=False)
    p = vt[-1]
    if kind == "diag":
        M = np.diag(p[:3])
        lin, c0 = p[3:6], p[6]
    else:
        M = np.array([[p[0], p[3], p[4]], [p[3], p[1], p[5]], [p[4], p[5], p[2]]])
        lin, c0 = p[6:9], p[9]
    if np.trace(M) < 0:
        M, lin, c0 = -M, -lin, -c0
    try:
        center = -0.5 * np.linalg.solve(M, lin)
    except np.linalg.LinAlgError:
        return None
    s = center @ M @ center - c0
    if not np.isfinite(s) or s <= 0:
        return None
    E = M / s  # (m' - center)^T E (m' - center) = 1 in normalised units
    w, V = np.linalg.eigh(E)
    if w[0] <= 0:
        return None
    semi_axes = 1.0 / np.sqrt(w)
    if semi_axes.max() / semi_axes.min() > _MAX_AXIS_RATIO:
        return None
    S = (V * np.sqrt(w)) @ V.T  # sqrtm(E)
    d = float(np.prod(np.sqrt(w)) ** (1.0 / 3.0))
    A = S / d
    A = 0.5 * (A + A.T)
    radius = scale / d
    b = mu + scale * center
    corrected = (m - b) @ A
    spread = _direction_spread(m - b)
    return MagneticCalibration(A, b, radius, kind, (), _relative_residual(corrected, radius), spread)


def _plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors ``e1``, ``e2`` spanning the plane normal to the unit vector ``n``, with
    ``(e1, e2, n)`` right-handed (a rotation by +a about ``n`` turns ``e1`` towards ``e2``)."""
    e1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def _fit_plane(m, expected, median_norm, notes, spread3, up=None) -> MagneticCalibration:
    """Ring coverage: circle fit of the horizontal field; offset along the vertical from the expected field.

    The vertical is ``up`` per sample when given (gravity direction, so a tilted phone's vertical field
    does not leak into the circle), else the normal of the samples' best-fit plane (whose sign is
    arbitrary: the model's upward component is then not used).  ``expected``: the model's total field
    and upward component, uT (:func:`_normal_offset`), or None.
    """
    if up is None:
        _, vecs = np.linalg.eigh(np.cov((m - m.mean(axis=0)).T))
        n = vecs[:, 0]
        upk = np.broadcast_to(n, m.shape)
        iterations = 1
    else:
        n = up.mean(axis=0)
        n = n / np.linalg.norm(n)
        upk = up
        iterations = 3
    e1, e2 = _plane_basis(n)
    b_n = 0.0
    b_perp = np.zeros(3)
    for _ in range(iterations):
        mm = m - b_n * n
        h = mm - np.einsum("ij,ij->i", mm, upk)[:, None] * upk
        x, y = h @ e1, h @ e2
        mx, my = x.mean(), y.mean()
        X = np.column_stack([2 * (x - mx), 2 * (y - my), np.ones_like(x)])
        p, *_ = np.linalg.lstsq(X, (x - mx) ** 2 + (y - my) ** 2, rcond=None)
        cx, cy = p[0] + mx, p[1] + my
        r2 = p[2] + p[0] ** 2 + p[1] ** 2
        r = float(np.sqrt(r2)) if r2 > 0 else 0.0
        b_perp = cx * e1 + cy * e2
        v = float(np.mean(np.einsum("ij,ij->i", m - b_perp, upk)))  # = b_n + vertical field
        b_n, b_note = _normal_offset(v, r, expected if up is not None or expected is None else (expected[0], None))
    ang = np.arctan2(y - cy, x - cx)
    spread2 = _direction_spread(np.column_stack([np.cos(ang), np.sin(ang)]))
    in_plane_res = float(np.sqrt(np.mean((np.hypot(x - cx, y - cy) - r) ** 2)) / r) if r > 0 else np.inf
    # The ring's radius against the field it implies (the horizontal and the vertical after the
    # offsets), not the raw magnitude: a large hard-iron offset (100-300 uT on uncalibrated phone
    # magnetometers) is in the raw magnitude, and a well-covered ring was refused for it.
    field = float(np.hypot(r, v - b_n))
    if r < _MIN_RADIUS_FRACTION * field or spread2 < _MIN_SPREAD_RING:
        why = (f"in-plane coverage {spread2:.2f} (at least {_MIN_SPREAD_RING} needed)" if spread2 < _MIN_SPREAD_RING
               else f"rotation radius {r:.1f} uT, under {100 * _MIN_RADIUS_FRACTION:.0f} % of the {field:.1f} uT field "
                    "(a phone that hardly turned, or a weak horizontal field)")
        notes.append(f"samples do not cover enough directions to calibrate (3-D coverage {spread3:.2f}, {why}); "
                     "no correction applied")
        return MagneticCalibration.identity(median_norm, notes)
    axis = "vertical (gravity)" if up is not None else "ring's normal"
    where = f"({axis} {np.round(n, 2).tolist()}, in-plane coverage {spread2:.2f})"
    if spread3 < _MIN_SPREAD_3D["eye"]:
        notes.append(
            f"samples cover a ring (level phone): 3-D coverage {spread3:.2f} is too little for a "
            f"sphere fit; fitted the offset in the horizontal plane {where}"
        )
    else:
        notes.append(f"fitted the offset in the samples' main plane instead {where}")
    notes.append(b_note.replace("the normal", f"the {axis}"))
    b = b_perp + b_n * n
    return MagneticCalibration(np.eye(3), b, field, "plane", notes, in_plane_res, spread2)


def _normal_offset(v: float, r: float, expected):
    """Offset along the vertical given the mean vertical reading v and horizontal radius r, and
    ``expected`` (the model's total field and upward component, uT; either may be None)."""
    expected_field_uT, expected_up_uT = expected if expected is not None else (None, None)
    if expected_field_uT is None:
        return 0.0, "offset along the normal is undetermined; left at 0"
    if expected_field_uT <= r:
        return 0.0, (
            f"ring radius {r:.1f} uT exceeds the expected field {expected_field_uT:.1f} uT; "
            "offset along the normal left at 0"
        )
    vert = float(np.sqrt(expected_field_uT**2 - r * r))
    if expected_up_uT:  # v = b_n + the field's upward component, whose sign the model gives
        b_n = v - math.copysign(vert, expected_up_uT)
    else:
        b_n = min((v - vert, v + vert), key=abs)
    return b_n, f"offset along the normal set to {b_n:.1f} uT so the field is the expected {expected_field_uT:.1f} uT"


#: :func:`calibrate_with_gyroscope`: the headings the phone took must not all lie near one (mean
#: resultant length of their unit vectors at most this: 0.9 is a spread of about +-50 deg; two
#: legs 180 deg apart give 0), the fitted offset's standard error at most this fraction of the
#: horizontal field (5 %: about 3 deg of heading), the fit's residual at most this fraction of it
#: (a field that changes as the phone moves, a building's, is not a constant offset), and the
#: fitted horizontal field within this factor of the model's.
GYRO_FIT_MAX_RESULTANT = 0.9
GYRO_FIT_MAX_OFFSET_SD = 0.05
GYRO_FIT_MAX_RESIDUAL = 0.15
GYRO_FIT_FIELD_RANGE = (0.5, 1.5)
#: ... and the phone's vertical must stay within this of its mean on 95 % of the samples, deg: the
#: model turns the field about one axis, which a phone swinging in a pocket, or pocketed half-way
#: through, does not (a live refit of the ipin2019 pocket walk, tilt 87 deg at the 95th percentile,
#: took an offset that turned its heading by 29 deg); hand-held walks of the corpus: 4-6 deg.
GYRO_FIT_MAX_TILT_DEG = 20.0


#: Samples of the field this far apart are taken as independent in the offset's standard error, s
#: (a walking phone's swing and a building's field make neighbouring samples' residuals alike).
GYRO_FIT_CORRELATION_S = 1.0


#: The gyroscope's scale error assumed in the offset's standard error (phone gyroscopes: 1-3 %): with
#: the field in two clusters (out and back) the fit rests on the turn the gyroscope measured, and a
#: turn misread by this fraction moves the offset (:func:`_turn_sensitivity`).
GYRO_FIT_SCALE_ERROR = 0.02


def _gyro_design(psi: np.ndarray) -> np.ndarray:
    """The linear model of :func:`calibrate_with_gyroscope`: rows ``[cos, -sin, 1, 0]`` (x) then
    ``[sin, cos, 0, 1]`` (y) for the unknowns ``p, q, c_x, c_y``."""
    c, s = np.cos(psi), np.sin(psi)
    one, zero = np.ones_like(c), np.zeros_like(c)
    return np.vstack([np.column_stack([c, -s, one, zero]), np.column_stack([s, c, zero, one])])


def _turn_sensitivity(psi, y, rows, p) -> float:
    """How far the fitted offset ``p[2:]`` moves, uT, when the gyroscope's turns are read
    :data:`GYRO_FIT_SCALE_ERROR` larger or smaller (headings scaled about their mean), refitting the
    same rows ``rows`` of the same observations ``y`` (:func:`_gyro_design`'s order): the larger."""
    moves = []
    for k in (1 + GYRO_FIT_SCALE_ERROR, 1 - GYRO_FIT_SCALE_ERROR):
        q, *_ = np.linalg.lstsq(_gyro_design(psi.mean() + k * (psi - psi.mean()))[rows], y[rows], rcond=None)
        moves.append(float(np.hypot(q[2] - p[2], q[3] - p[3])))
    return max(moves)


def calibrate_with_gyroscope(mag_uT, up, heading_rad, *, t_s=None, expected_field_uT: float | None = None,
                             expected_up_uT: float | None = None) -> MagneticCalibration:
    """Hard-iron offset from the field and the gyroscope's relative heading, where the field alone
    does not cover enough directions for a ring (:func:`calibrate_magnetometer`).

    A walk that goes out and back, or turns a few times, leaves its field samples in a few clusters
    on the ring: no circle is fitted through them, but the gyroscope says how far apart the phone's
    headings were, and that is enough.  The horizontal field in a device-fixed horizontal frame is
    ``Rot(psi_k) [p, q] + [c_x, c_y]``, with ``psi_k`` the gyroscope heading (clockwise, any start)
    at sample ``k``, ``[p, q]`` the Earth's horizontal field at ``psi = 0`` and ``c`` the offset: four
    unknowns, linear least squares, refitted once without the samples beyond three robust
    standard deviations (magnetic disturbances).  The phone must keep its tilt (within
    :data:`GYRO_FIT_MAX_TILT_DEG`): the model turns the field about one vertical.  With the field in
    two clusters (out and back) any turn fits them exactly, so the fit rests on the turn the
    gyroscope measured: the offset's standard error includes how far a turn misread by
    :data:`GYRO_FIT_SCALE_ERROR` moves it.  The offset along the vertical is then set from
    the expected field, as for a ring.

    Parameters
    ----------
    mag_uT : array_like, shape (n, 3)
        Raw field, device frame, uT; n >= 20.
    up : array_like, shape (n, 3)
        Upward unit vectors at the same samples, device frame.
    heading_rad : array_like, shape (n,)
        The gyroscope's integrated heading at the same samples, rad, clockwise, unwrapped (any
        start; bias removed).
    t_s : array_like, shape (n,), optional
        The samples' times, s: the offset's standard error counts one independent sample per
        :data:`GYRO_FIT_CORRELATION_S` (without times, every sample).
    expected_field_uT, expected_up_uT : float, optional
        The model's total field and its upward component there, uT (as for
        :func:`calibrate_magnetometer`); the total also bounds the fitted horizontal field.

    Returns
    -------
    MagneticCalibration
        ``fit == "gyro"`` with the offset, or ``fit == "none"`` (the identity) with a note saying
        which test failed: the headings too close together, the offset too uncertain, the residual
        too large, or the horizontal field unlike the model's.

    Raises
    ------
    PdrkitError
        Shapes that differ, non-finite values, or fewer than 20 samples.
    """
    m = _validate(mag_uT)
    u = np.asarray(up, dtype=float)
    psi = np.asarray(heading_rad, dtype=float).reshape(-1)
    if u.shape != m.shape or psi.shape != (m.shape[0],) or not (np.all(np.isfinite(u)) and np.all(np.isfinite(psi))):
        raise PdrkitError(f"'up' (n, 3) and 'heading_rad' (n,) must be finite and match 'mag_uT' {m.shape}")
    u = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
    median_norm = float(np.median(np.linalg.norm(m, axis=1)))

    def refuse(why):
        return MagneticCalibration.identity(median_norm, (f"gyroscope-aided offset not fitted: {why}",))

    resultant = float(np.hypot(np.mean(np.cos(psi)), np.mean(np.sin(psi))))
    if resultant > GYRO_FIT_MAX_RESULTANT:
        return refuse(f"the phone's headings stay within a narrow range (resultant {resultant:.2f}, at most "
                      f"{GYRO_FIT_MAX_RESULTANT} needed): a constant offset and the Earth's field cannot be told apart")
    n = u.mean(axis=0)
    n /= np.linalg.norm(n)
    tilt = float(np.degrees(np.arccos(np.clip(np.percentile(u @ n, 5), -1.0, 1.0))))
    if tilt > GYRO_FIT_MAX_TILT_DEG:
        return refuse(f"the phone's tilt changes too much ({tilt:.0f} deg from its mean vertical on 5 % of the samples, "
                      f"at most {GYRO_FIT_MAX_TILT_DEG:g} deg): its turns are not about one axis")
    e1, e2 = _plane_basis(n)
    h = m - np.einsum("ij,ij->i", m, u)[:, None] * u
    X = _gyro_design(psi)
    y = np.concatenate([h @ e1, h @ e2])  # the horizontal field's two coordinates, in X's row order
    rows = np.ones(y.size, bool)  # X's and y's rows: a sample's x, then (below them all) its y
    for _ in range(2):  # the fit, then once more without the samples far off it
        p, *_ = np.linalg.lstsq(X[rows], y[rows], rcond=None)
        res = np.hypot(*(y - X @ p).reshape(2, -1))
        ok = res <= 3.0 * (1.4826 * float(np.median(res)) + 1e-9)
        rows = np.tile(ok, 2)
    H = float(np.hypot(p[0], p[1]))
    rms = float(np.sqrt(np.mean(res[ok] ** 2)))
    cov = rms ** 2 / 2 * np.linalg.pinv(X[rows].T @ X[rows])
    if t_s is not None:
        t = np.asarray(t_s, dtype=float).reshape(-1)
        n_eff = max((t[-1] - t[0]) / GYRO_FIT_CORRELATION_S, 1.0) if t.size == m.shape[0] else float(m.shape[0])
        cov *= max(m.shape[0] / n_eff, 1.0)
    offset_sd = float(np.hypot(np.sqrt(cov[2, 2] + cov[3, 3]), _turn_sensitivity(psi, y, rows, p)))
    if H <= 0 or offset_sd > GYRO_FIT_MAX_OFFSET_SD * H:
        return refuse(f"the offset is uncertain ({offset_sd:.1f} uT against a {H:.1f} uT horizontal field)")
    if rms > GYRO_FIT_MAX_RESIDUAL * H:
        return refuse(f"the field does not follow the gyroscope's turns (residual {rms:.1f} uT against a "
                      f"{H:.1f} uT horizontal field: disturbed, not a constant offset)")
    if expected_field_uT is not None and expected_up_uT is not None:
        h_model = math.sqrt(max(expected_field_uT ** 2 - expected_up_uT ** 2, 0.0))
        lo, hi = GYRO_FIT_FIELD_RANGE
        if not lo * h_model <= H <= hi * h_model:
            return refuse(f"the fitted horizontal field {H:.1f} uT is not the model's {h_model:.1f} uT")
    b_perp = p[2] * e1 + p[3] * e2
    v = float(np.mean(np.einsum("ij,ij->i", m - b_perp, u)))
    expected = None if expected_field_uT is None else (expected_field_uT, expected_up_uT)
    b_n, b_note = _normal_offset(v, H, expected)
    b = b_perp + b_n * n
    notes = (f"gyroscope-aided offset: the field's samples cover too few directions for a ring, but the gyroscope "
             f"says how far apart the phone's headings were (resultant {resultant:.2f}); offset "
             f"{np.round(b, 1).tolist()} uT +- {offset_sd:.1f}, residual {rms:.1f} uT of a {H:.1f} uT horizontal field",
             b_note.replace("the normal", "the vertical (gravity)"))
    return MagneticCalibration(np.eye(3), b, float(np.hypot(H, v - b_n)), "gyro", notes, rms / H, 1.0 - resultant)
