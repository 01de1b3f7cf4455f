"""The one family of joint-gain pytrees, shared by :mod:`robjax.control` (which consumes
them) and :mod:`robjax.design` (whose pole-placement functions return them).

Every field is a scalar (the same gain on every joint), a per-joint vector (a diagonal gain)
or an (n, n) matrix (see :func:`robjax.control.protocol.apply_gain`), and laws read fields
by name, never by position.  A gains type carries exactly the fields its law uses: a law
handed a gains pytree of another type raises (``check_gains``), so a ``PIDGains`` given to a
PD law cannot silently drop its ``ki``.
"""
from __future__ import annotations

from typing import Any, NamedTuple


class PGains(NamedTuple):
    """tau = K_P e."""

    kp: Any


class PDGains(NamedTuple):
    """tau = K_P e + K_D ė (lee-meen408 lecture 10; taghirad 6.4)."""

    kp: Any
    kd: Any


class PIGains(NamedTuple):
    """u = K_P e + K_I ∫e, with back-calculation gain K_b (anti-windup only)."""

    kp: Any
    ki: Any
    kb: Any = 0.0


class PIDGains(NamedTuple):
    """u = K_P e + K_I ∫e + K_D ė, with back-calculation gain K_b (anti-windup only)."""

    kp: Any
    ki: Any
    kd: Any
    kb: Any = 0.0


class EquilibriumGains(NamedTuple):
    """Position and velocity gains of V = K1 φ + K2 φ̇ about an equilibrium (rx60 paper,
    eq. 16–17; :func:`robjax.design.equilibrium_gains`)."""

    k1: Any
    k2: Any


__all__ = ["PGains", "PDGains", "PIGains", "PIDGains", "EquilibriumGains"]
