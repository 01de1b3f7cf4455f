"""Routh–Hurwitz stability test for a real polynomial.

For a(s) = a_0 s^n + a_1 s^(n-1) + ... + a_n the Routh table has one row per power
s^n, s^(n-1), ..., s^0.  The first two rows are the even- and odd-indexed
coefficients; every further entry is

    r[i, j] = (r[i-1, 0] r[i-2, j+1] - r[i-2, 0] r[i-1, j+1]) / r[i-1, 0].

The number of sign changes in the first column equals the number of roots with
positive real part; all roots lie in the open left half plane iff there are no
sign changes (and no special case of the second kind below).  This is the test the
seeds use for the PID joint loop (lee-meen408 lecture 10, "PID stability
conditions"; taghirad ch. 6, "Apply Routh-Hurwitz criterion").

Special cases (standard textbook treatment):

* a zero first element in a row that is not entirely zero: replaced by a small
  positive epsilon (the epsilon method; the signs are those of the limit eps -> 0+);
* an entire row of zeros (at power s^(d-1)): the polynomial has roots symmetric
  about the origin.  The row is replaced by the coefficients of dA/ds, where
  A(s) = r[i-1, 0] s^d + r[i-1, 1] s^(d-2) + ... is the auxiliary polynomial made
  from the row above.  A(s) divides a(s); its roots are those symmetric ones, and
  the sign changes from that row downward count the roots of A in the right half
  plane, so the roots on the imaginary axis number d - 2 * (those sign changes).
  The polynomial is then at best marginally stable.

Works under ``jit``/``vmap`` (the degree is static; special cases are selected with
``jnp.where``) and is differentiable with respect to the coefficients away from the
special cases.  Limitation: when an epsilon substitution happens *above* the row
where a zero row would appear, the perturbation can make that row only nearly zero,
and roots on the imaginary axis are then counted as left or right half plane.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from robjax._checks import as_float_array, is_concrete, require_finite


class RouthResult(NamedTuple):
    """Outcome of :func:`routh`.

    first_column: (n+1,) first column of the table, after special-case substitutions.
    stable: all roots in the open left half plane (asymptotic stability).
    n_rhp: number of roots with positive real part (= sign changes of first_column).
    n_imag: number of roots on the imaginary axis (from the auxiliary polynomial).
    table: (n+1, n//2 + 1) the full table, rows s^n ... s^0.
    """

    first_column: jax.Array
    stable: jax.Array
    n_rhp: jax.Array
    n_imag: jax.Array
    table: jax.Array

    @property
    def sign_changes(self):
        """Alias of ``n_rhp``: the number of sign changes in the first column."""
        return self.n_rhp

    @property
    def marginal(self):
        """No right-half-plane roots but some on the imaginary axis."""
        return (self.n_rhp == 0) & (self.n_imag > 0)


def routh(coeffs, *, rtol=None, eps=None) -> RouthResult:
    """Routh table of a real polynomial, coefficients highest power first.

    Args:
      coeffs: (n+1,) real coefficients a_0 ... a_n of a_0 s^n + ... + a_n, a_0 != 0.
      rtol: an entry is taken as zero when it is below ``rtol`` times the magnitude of
        the terms it was computed from (input coefficients: below ``rtol * max|a|``).
        Default ``1000 * finfo(dtype).eps``.
      eps: the value substituted for a zero pivot, relative to ``max|a|``.
        Default ``sqrt(finfo(dtype).eps)``.

    Returns:
      :class:`RouthResult` (first_column, stable, n_rhp, n_imag, table).

    Example: s^3 + 2 s^2 + s + 2 = (s + 2)(s^2 + 1) has a zero row at s^1 (auxiliary
    polynomial 2 s^2 + 2): ``n_rhp = 0``, ``n_imag = 2``, not stable.
    """
    c = as_float_array("coeffs", coeffs)
    if c.ndim != 1 or c.shape[0] < 1:
        raise ValueError(f"coeffs must be a non-empty 1-D array, got shape {tuple(c.shape)}")
    require_finite("coeffs", c)
    if is_concrete(c) and float(np.asarray(c)[0]) == 0.0:
        raise ValueError(f"coeffs[0] (the leading coefficient) must be non-zero, got {np.asarray(c)}")
    finfo = jnp.finfo(c.dtype)
    rtol = 1000.0 * finfo.eps if rtol is None else rtol
    eps = float(np.sqrt(finfo.eps)) if eps is None else eps
    return _routh(c, jnp.asarray(rtol, c.dtype), jnp.asarray(eps, c.dtype))


@jax.jit
def _routh(c, rtol, eps):
    n = c.shape[0] - 1
    w = n // 2 + 1
    scale = jnp.max(jnp.abs(c))
    eps_value = eps * scale

    def pad(v):
        return jnp.concatenate([v, jnp.zeros(w - v.shape[0], c.dtype)])

    rows = [pad(c[0::2])]
    zero_rows = []  # per row i >= 1: was it an entire row of zeros
    if n >= 1:
        row = pad(c[1::2])
        is_zero = jnp.abs(row) <= rtol * scale
        rows.append(row)
        zero_rows.append(jnp.all(is_zero))
        rows[1] = _special(rows[0], row, is_zero, n, w, eps_value)
    for i in range(2, n + 1):
        p, q = rows[i - 1], rows[i - 2]  # p: pivot row, q: the row above it
        p_next = jnp.concatenate([p[1:], jnp.zeros(1, c.dtype)])
        q_next = jnp.concatenate([q[1:], jnp.zeros(1, c.dtype)])
        cross = q[0] * p_next / p[0]
        row = q_next - cross
        is_zero = jnp.abs(row) <= rtol * jnp.maximum(jnp.abs(q_next), jnp.abs(cross))
        zero_rows.append(jnp.all(is_zero))
        rows.append(_special(p, row, is_zero, n - (i - 1), w, eps_value))

    table = jnp.stack(rows)
    first = table[:, 0]
    sgn = first > 0
    changes = sgn[1:] != sgn[:-1]  # changes[k]: between rows k and k+1
    n_rhp = jnp.sum(changes)
    if n >= 1:
        zr = jnp.stack(zero_rows)  # zr[k] refers to row k + 1
        any_zero = jnp.any(zr)
        k = jnp.argmax(zr)  # first zero row is row k + 1; auxiliary row is row k
        degree = n - k  # power of the auxiliary row
        below = jnp.sum(jnp.where(jnp.arange(n) >= k, changes, False))
        n_imag = jnp.where(any_zero, degree - 2 * below, 0)
    else:
        any_zero = jnp.asarray(False)
        n_imag = jnp.asarray(0)
    stable = (n_rhp == 0) & ~any_zero
    return RouthResult(first, stable, n_rhp, n_imag, table)


def _special(prev, row, is_zero, degree, w, eps_value):
    """Apply the two special cases to a freshly computed ``row`` (pivot row ``prev`` of power ``degree``)."""
    zero_row = jnp.all(is_zero)
    # entire zero row -> derivative of the auxiliary polynomial prev[0] s^d + prev[1] s^(d-2) + ...
    powers = degree - 2 * jnp.arange(w)
    aux_derivative = jnp.where(powers > 0, prev * powers, 0.0).astype(row.dtype)
    row = jnp.where(zero_row, aux_derivative, jnp.where(is_zero, 0.0, row))
    # zero pivot (row not entirely zero) -> epsilon method
    return row.at[0].set(jnp.where(is_zero[0] & ~zero_row, eps_value, row[0]))
