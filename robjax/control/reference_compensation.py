"""Reference (feed-forward) signal compensation of a SISO loop, and a digital LTI controller.

Seed: C. Melchiorri, *Control of robot manipulators*, "Reference signal compensation"
(slides 46-53).  With feedback R(s), plant G(s), prefilter C_f(s) and feed-forward C_a(s),

    Y = [C_f R G + C_a G] / (1 + R G) Y_d,    Y ≡ Y_d  <=>  C_a = 1/G + R (1 - C_f),

so with C_f = 1, C_a = G^-1: U = G^-1(s) Y_d.  G^-1 is not proper, but the reference
derivatives are known, so for G(s) = g / (s² d_2 + s d_1 + d_0) (a constant numerator)

    u_a = k_a,p y_d + k_a,v ẏ_d + k_a,a ÿ_d,    (k_a,p, k_a,v, k_a,a) = (d_0, d_1, d_2) / g

(:class:`ReferenceCompensation`, gains from :func:`reference_compensation_gains`).  The
*partial* (static-gain) compensation keeps only C_a = 1/G(0) (``partial=True``): y = y_d for
constant references only.  The seed's example G = 1/(s + 10), R = 100(s + 10)/(s + 100):
full compensation k_a,p = 10, k_a,v = 1 tracks exactly; the static C_a = 10 leaves no
steady-state error but a ramp error E = s(s + 100)/((s + 10)(s + 200)) Y_d ≈ ẏ_d/20; with
no C_a the loop 100/(s + 200) halves a constant reference (error y_d/2).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import expm

from robjax.control.protocol import ControlLaw
from robjax._pytree import pytree_dataclass


class ReferenceCompensationGains(NamedTuple):
    """C_a(s) = k_a,p + k_a,v s + k_a,a s² applied to the reference (y_d, ẏ_d, ÿ_d)."""

    kap: Any
    kav: Any = 0.0
    kaa: Any = 0.0


@pytree_dataclass
class ReferenceCompensation(ControlLaw):
    """Feed-forward u_a = k_a,p y_d + k_a,v ẏ_d + k_a,a ÿ_d = C_a(s) Y_d realised from the known
    reference derivatives, no differentiation (Melchiorri slide 52's k_a,p, k_a,v).  Stateless;
    add it to a feedback law with :class:`~robjax.control.protocol.Sum`."""

    gains_type = ReferenceCompensationGains

    def step(self, gains: ReferenceCompensationGains, state, measurement, reference):
        u = gains.kap * reference.q
        u = u + gains.kav * reference.qd + gains.kaa * reference.qdd
        return u, state


def reference_compensation_gains(num, den, partial: bool = False) -> ReferenceCompensationGains:  # noqa: A002
    """Gains of C_a = G^-1 for G(s) = num(s)/den(s) (coefficients highest power first).

    Full inversion (``partial=False``) needs a constant numerator and deg den <= 2, so that
    G^-1 = den(s)/num is a polynomial in s realised from (y_d, ẏ_d, ÿ_d).  ``partial=True``
    gives the static-gain compensation C_a = 1/G(0) = den(0)/num(0) for any G with
    num(0) != 0.  Example (slide 50): G = 1/(s + 10) -> (10, 1, 0), partial -> (10, 0, 0).
    """
    num = jnp.atleast_1d(jnp.asarray(num, dtype=float))
    den = jnp.atleast_1d(jnp.asarray(den, dtype=float))
    if partial:
        return ReferenceCompensationGains(den[-1] / num[-1], 0.0 * den[-1], 0.0 * den[-1])
    if num.shape[0] != 1 or den.shape[0] > 3:
        raise ValueError(
            "full reference compensation needs G = const / (polynomial of degree <= 2); "
            f"got num of length {num.shape[0]}, den of length {den.shape[0]} (use partial=True)")
    d = jnp.concatenate([jnp.zeros(3 - den.shape[0]), den])[::-1] / num[0]
    return ReferenceCompensationGains(d[0], d[1], d[2])


class TransferFunctionGains(NamedTuple):
    """R(s) = num(s)/den(s), proper, coefficients highest power first (den[0] != 0)."""

    num: Any
    den: Any


def transfer_function_discrete(num, den, dt):
    """Exact ZOH discretisation (A_d, B_d, C, D) of the controllable canonical realisation of
    a proper R(s) = num/den: with den = [1, a_1, ..., a_n] (normalised), num padded to
    [b_0, ..., b_n]: A = companion(-a), B = e_1, C = b_i - b_0 a_i, D = b_0."""
    num = jnp.asarray(num, dtype=float)
    den = jnp.asarray(den, dtype=float)
    n = den.shape[0] - 1
    if num.shape[0] > n + 1:
        raise ValueError(f"R(s) must be proper: len(num) = {num.shape[0]} > len(den) = {n + 1}")
    num = jnp.concatenate([jnp.zeros(n + 1 - num.shape[0]), num]) / den[0]
    a = den[1:] / den[0]
    b0 = num[0]
    C = num[1:] - b0 * a
    A = jnp.zeros((n, n)).at[0, :].set(-a)
    if n > 1:
        A = A.at[1:, :-1].set(jnp.eye(n - 1))
    B = jnp.zeros(n).at[0].set(1.0)
    M = jnp.zeros((n + 1, n + 1)).at[:n, :n].set(A).at[:n, n].set(B)
    E = expm(M * dt)
    return E[:n, :n], E[:n, n], C, b0


@pytree_dataclass
class TransferFunctionController(ControlLaw):
    """Digital LTI feedback u = R(s) (y_d - y) (the R(s) of Melchiorri slide 46 with C_f = 1),
    on each joint independently, ZOH-discretised exactly with control period ``dt``:

        u_k = C x_k + D e_k,   x_{k+1} = A_d x_k + B_d e_k,   e = q_d - q.

    Gains :class:`TransferFunctionGains` (num, den) - their coefficients are differentiable;
    the *lengths* are static.  State x of shape q.shape + (deg den,)."""

    gains_type = TransferFunctionGains

    dt: Any

    def init(self, gains, measurement):
        q = jnp.asarray(measurement.q, dtype=float)
        n = np.shape(gains.den)[0] - 1
        return jnp.zeros(q.shape + (n,), q.dtype)

    def step(self, gains: TransferFunctionGains, state, measurement, reference):
        Ad, Bd, C, D = transfer_function_discrete(gains.num, gains.den, self.dt)
        e = reference.q - measurement.q
        u = state @ C + D * e
        x = state @ Ad.T + e[..., None] * Bd
        return u, x
