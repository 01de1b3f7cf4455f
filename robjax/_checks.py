"""Argument validation that names the offending argument.

Shape checks are static and work under ``jit``; value checks (finiteness, sign,
positive definiteness) run only when the value is concrete, i.e. outside of a
trace, so that constructing or calling eagerly with bad input raises a clear
``ValueError`` instead of a deep JAX traceback or a silent NaN.
"""
from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np


def is_concrete(x) -> bool:
    """True when ``x`` holds values (not a tracer inside jit/vmap/grad)."""
    return not isinstance(x, jax.core.Tracer)


def first_if_same_in_every_sample(x, max_elements: int | None = None):
    """The first sample of ``x`` (leading axis = samples) as NumPy when ``x`` is concrete and
    every sample equals it (NaNs equal), else None; also None past ``max_elements`` per sample."""
    if np.ndim(x) < 1 or not is_concrete(x) or np.shape(x)[0] == 0:
        return None
    if max_elements is not None and np.size(x) > max_elements * np.shape(x)[0]:
        return None
    h = np.asarray(x)
    same = np.array_equal(h, np.broadcast_to(h[:1], h.shape), equal_nan=h.dtype.kind in "fc")
    return h[0] if same else None


def as_float_array(name: str, x, shape: tuple | None = None):
    """``x`` as a float JAX array of the default float dtype, with an optional exact shape."""
    if isinstance(x, (list, tuple)) or np.isscalar(x) or isinstance(x, np.ndarray):
        arr = np.asarray(x)
        if arr.dtype == object or not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"{name} must be numeric, got {x!r}")
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    if shape is not None and tuple(x.shape) != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {tuple(x.shape)}")
    return x


def require_finite(name: str, x) -> None:
    if is_concrete(x) and not bool(np.all(np.isfinite(np.asarray(x)))):
        raise ValueError(f"{name} must be finite, got {np.asarray(x)}")


def require_positive(name: str, x, *, strict: bool = True) -> None:
    if not is_concrete(x):
        return
    a = np.asarray(x)
    bad = (a <= 0) if strict else (a < 0)
    if np.any(bad):
        kind = "positive" if strict else "non-negative"
        raise ValueError(f"{name} must be {kind}, got {a}")


def require_inertia(name: str, inertia, triangle=True, *, mass=None) -> None:
    """A rigid-body inertia about its centre of mass: finite, symmetric, positive
    semi-definite, and with principal moments satisfying the triangle inequality
    I1 + I2 >= I3 that every mass distribution satisfies.

    ``triangle`` (a bool, or one per matrix): True raises ``ValueError`` on a violation;
    False accepts it with a ``UserWarning`` naming the matrix ("inertia[2] (link 2,
    0-based) violates the triangle inequality ...") - published data carry such values
    (the Puma 560's link 3, Armstrong 1986) - instead of accepting it silently.  ``mass``
    (optional, one per matrix): a massless body's inertia is a lumped rotor inertia, exempt
    from the triangle inequality.  A zero matrix (point mass) is always allowed.
    """
    if not is_concrete(inertia) or (mass is not None and not is_concrete(mass)):
        return
    a = np.asarray(inertia, dtype=float)
    if a.shape[-2:] != (3, 3):
        raise ValueError(f"{name} must be a 3x3 inertia, got shape {a.shape}")
    mats = a.reshape(-1, 3, 3)
    triangle = np.broadcast_to(np.asarray(triangle, dtype=bool), (len(mats),))
    massive = (np.ones(len(mats), dtype=bool) if mass is None
               else np.broadcast_to(np.asarray(mass, dtype=float) > 0, (len(mats),)))
    for k, m in enumerate(mats):
        where = f"{name}[{k}]" if a.ndim > 2 else name
        if not np.all(np.isfinite(m)):
            raise ValueError(f"{where} must be finite, got {m}")
        if not np.allclose(m, m.T, atol=1e-12 * max(1.0, np.abs(m).max())):
            raise ValueError(f"{where} must be symmetric, got {m}")
        if np.allclose(m, 0.0):
            continue  # a point mass is allowed
        ev = np.linalg.eigvalsh(m)
        if ev[0] < -1e-12 * ev[-1]:
            raise ValueError(f"{where} must be positive semi-definite, eigenvalues {ev}")
        tol = 1e-9 * ev.sum()
        if massive[k] and ev[0] + ev[1] < ev[2] - tol:
            msg = (f"{where}{f' (link {k}, 0-based)' if a.ndim > 2 else ''} violates the "
                   f"triangle inequality I1 + I2 >= I3: principal moments {ev}")
            if triangle[k]:
                raise ValueError(msg)
            warnings.warn(msg + "; no rigid body has these moments (accepted: published data "
                          "carry such values, e.g. the Puma 560's link 3)", UserWarning,
                          stacklevel=3)


def check_vector(name: str, x, n: int):
    """A joint-space vector of length ``n`` (trailing axis), finite when concrete."""
    x = jnp.asarray(x)
    if x.ndim != 1 or x.shape[0] != n:
        raise ValueError(f"{name} must have shape ({n},), got {tuple(x.shape)}")
    require_finite(name, x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def square_matrix(name, A):
    """A finite, non-empty square float matrix, or ValueError naming ``name``."""
    A = as_float_array(name, A)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise ValueError(f"{name} must be a non-empty square matrix, got shape {tuple(A.shape)}")
    require_finite(name, A)
    return A


def n_by_n_matrix(name, X, n):
    """A finite (n, n) float matrix, or ValueError naming ``name``."""
    X = as_float_array(name, X)
    if X.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}), got shape {tuple(X.shape)}")
    require_finite(name, X)
    return X
