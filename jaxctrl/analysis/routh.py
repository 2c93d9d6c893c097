"""Routh-Hurwitz, written once for two uses.

:func:`routh_hurwitz` builds the array of one polynomial with its special cases (zero pivot,
zero row, roots at the origin) for the analysis report; :func:`routh_stable` is the strict test
of a batch of polynomials at once (the analytic boundaries of :mod:`jaxctrl.sweeps` stability
maps). Both start from :func:`_first_rows` and build each row with :func:`_next_row`, which
work on one polynomial or on a batch alike.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxctrl.analysis.polynomials import _trim


def _first_rows(c: np.ndarray, width: int):
    """The first two rows of the array of ``(..., n+1)`` coefficients: the even- and odd-indexed
    coefficients, each zero-padded to ``(..., width)``."""
    r0 = np.zeros(c.shape[:-1] + (width,))
    r1 = np.zeros(c.shape[:-1] + (width,))
    r0[..., : c[..., 0::2].shape[-1]] = c[..., 0::2]
    r1[..., : c[..., 1::2].shape[-1]] = c[..., 1::2]
    return r0, r1


def _next_row(above2: np.ndarray, above1: np.ndarray) -> np.ndarray:
    """The row below ``above1`` and ``above2`` (``(..., width)`` each), last entry 0:
    ``new[j] = (above1[0] above2[j+1] - above2[0] above1[j+1]) / above1[0]``."""
    piv = above1[..., :1]
    new = np.zeros_like(above1)
    new[..., :-1] = (piv * above2[..., 1:] - above2[..., :1] * above1[..., 1:]) / piv
    return new


class Routh(NamedTuple):
    """A Routh-Hurwitz array and its verdict.

    Attributes:
      rows: one list per power ``s^n .. s^0`` (the array as built, epsilon / auxiliary rows in).
      first_column: the first entry of each row.
      sign_changes: sign changes down the first column (= roots in the open right half plane).
      special: notes on special cases (zero pivot replaced by epsilon, zero row replaced by the
        derivative of the auxiliary polynomial, roots at the origin).
      verdict: ``"stable"`` (all roots in the open left half plane), ``"marginally_stable"``
        (none on the right, some on the imaginary axis) or ``"unstable"``.
    """

    rows: list
    first_column: list
    sign_changes: int
    special: list
    verdict: str


def routh_hurwitz(coeffs, *, eps: float = 1e-9) -> Routh:
    """Routh-Hurwitz array of a real polynomial (highest power first) and its stability verdict.

    A zero first entry in a non-zero row is replaced by ``eps`` times the row scale (the limit
    ``eps -> 0+``); an all-zero row is replaced by the derivative of the auxiliary polynomial
    above it (its roots, symmetric about the origin, are then roots of the polynomial too).
    Factors of ``s`` (roots at the origin) are split off first.
    """
    a = _trim(coeffs)
    if a[0] < 0:
        a = -a
    special = []
    scale = np.max(np.abs(a))
    k0 = 0
    while a.size > 1 and abs(a[-1]) <= 1e-14 * scale:
        a = a[:-1]
        k0 += 1
    if k0:
        special.append(f"{k0} root(s) at the origin (factor s^{k0} split off)")
    n = a.size - 1
    width = n // 2 + 1
    r0, r1 = _first_rows(a, width)
    rows = [r0, r1] if n >= 1 else [r0]
    axis = False
    for i in range(2, n + 1):
        prev2, prev1 = rows[-2], rows[-1]
        row_scale = max(np.max(np.abs(prev1)), 1e-300)
        if np.all(np.abs(prev1) <= 1e-10 * max(np.max(np.abs(prev2)), 1e-300)):
            # Zero row: replace by the derivative of the auxiliary polynomial from prev2.
            deg = n - i + 2  # power of the row above
            powers = np.arange(deg, -1, -2)
            new = np.zeros(width)
            new[: powers.size] = prev2[: powers.size] * powers
            rows[-1] = new
            prev1 = new
            axis = True
            special.append(
                f"zero row at s^{n - i + 1}: replaced by the derivative of the auxiliary polynomial (symmetric roots)"
            )
            row_scale = max(np.max(np.abs(prev1)), 1e-300)
        if abs(prev1[0]) <= 1e-12 * row_scale or prev1[0] == 0.0:
            prev1 = prev1.copy()
            prev1[0] = eps * row_scale
            rows[-1] = prev1
            special.append(f"zero pivot at s^{n - i + 1}: replaced by epsilon")
        rows.append(_next_row(prev2, prev1))
    first = [float(r[0]) for r in rows]
    signs = np.sign([f if f != 0.0 else eps for f in first])
    changes = int(np.sum(signs[1:] != signs[:-1]))
    if changes:
        verdict = "unstable"
    elif axis or k0:
        verdict = "marginally_stable"
    else:
        verdict = "stable"
    return Routh([[float(v) for v in r] for r in rows], first, changes, special, verdict)


def _routh_fixed(c: np.ndarray) -> np.ndarray:
    """Strict Hurwitz test for rows ``(B, m+1)`` with non-zero leading coefficient."""
    c = c * np.sign(c[:, :1])
    m = c.shape[1] - 1
    if m == 0:
        return np.ones(c.shape[0], bool)
    r0, r1 = _first_rows(c, m // 2 + 2)  # the m // 2 + 1 entries of a row and a zero column
    ok = (r0[:, 0] > 0) & (r1[:, 0] > 0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for _ in range(m - 1):
            r0, r1 = r1, _next_row(r0, r1)
            ok &= np.isfinite(r1[:, 0]) & (r1[:, 0] > 0)
    return ok


def routh_stable(coeffs, tol: float = 1e-12) -> np.ndarray:
    """Routh-Hurwitz of a batch: every root of each polynomial strictly in the left half-plane.

    No special cases: a zero in the first column counts as not stable (a root on the boundary).

    Args:
      coeffs: ``(..., n+1)`` real coefficients, highest power first. Leading coefficients
        below ``tol`` times the row's largest magnitude are dropped (a lower degree).

    Returns:
      ``(...)`` bool.
    """
    c = np.asarray(coeffs, np.float64)
    shape = c.shape[:-1]
    c = c.reshape(-1, c.shape[-1])
    scale = np.max(np.abs(c), axis=1, keepdims=True)
    scale = np.where(scale > 0, scale, 1.0)
    c = c / scale
    nz = np.abs(c) > tol
    lead = np.where(nz.any(axis=1), np.argmax(nz, axis=1), c.shape[1])
    out = np.zeros(c.shape[0], bool)
    for start in np.unique(lead):
        if start >= c.shape[1]:
            continue  # the zero polynomial: not a stable loop
        rows = lead == start
        out[rows] = _routh_fixed(c[rows, start:])
    out &= np.all(np.isfinite(c), axis=1)
    return out.reshape(shape)
