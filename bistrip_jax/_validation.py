"""Checks of user input at the API boundary.

Each check acts on concrete values only (Python numbers or NumPy/JAX arrays that are not
being traced) and raises ``ValueError`` naming the parameter, what was given and the valid
range.  Inside ``jit``/``vmap`` the values are tracers and these checks are skipped: jitted
inner functions compute with whatever they are given (``beta0`` outside ``(0, pi/2)`` gives
a meaningless but finite circle, ``Kr_bar <= 0`` an unphysical one); the public entry points
check before tracing, and the ODE right-hand side guards its own singularities with
``eqx.error_if``.
"""

import math

import jax
import numpy as np


def _concrete(x):
    """Return ``x`` as a NumPy array, or ``None`` when it is a tracer."""
    if isinstance(x, jax.core.Tracer):
        return None
    return np.asarray(x)


def check_finite(name: str, x) -> None:
    a = _concrete(x)
    if a is None:
        return
    if a.dtype.kind not in "biuf":
        raise ValueError(f"{name} must be a real number, got {x!r}.")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {x!r}.")


def _check_open_interval(name: str, x, hi: float, hi_text: str, note: str = "") -> None:
    """``x`` finite and inside ``(0, hi)``; the message spells the interval as ``hi_text``."""
    check_finite(name, x)
    a = _concrete(x)
    if a is not None and (np.any(a <= 0) or np.any(a >= hi)):
        raise ValueError(f"{name} must lie in (0, {hi_text}) = (0, {hi:.6f}){note}, got {x_repr(x)}.")


def check_beta0(beta0) -> None:
    """``beta0`` in the open interval ``(0, pi/2)`` (eq:beta0range, eq:beta0-cannot-cancel)."""
    _check_open_interval("beta0", beta0, math.pi / 2, "pi/2",
                         " (sec. 4, beta0 = 0 is the edge of the model's domain)")


def check_Kr_bar(Kr_bar) -> None:
    """``Kr_bar`` finite and strictly positive (eq:dimensionlessRidgeStiffness)."""
    check_finite("Kr_bar", Kr_bar)
    a = _concrete(Kr_bar)
    if a is not None and np.any(a <= 0):
        raise ValueError(f"Kr_bar must be finite and > 0, got {x_repr(Kr_bar)}.")


def check_beta_n(beta_n) -> None:
    """``beta_n`` finite (any real natural angle; admissibility is reported, not enforced)."""
    check_finite("beta_n", beta_n)


def check_n(n) -> None:
    """Wavenumber ``n``: an integer ``>= 2`` (eq:n-larger-than-2; n = 0, 1 are rigid motions)."""
    a = _concrete(n)
    if a is None:
        return
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            raise ValueError(f"n must be an integer >= 2, got {x_repr(n)}.")
    elif a.dtype.kind not in "iu":
        raise ValueError(f"n must be an integer >= 2, got {n!r}.")
    if np.any(a < 2):
        raise ValueError(
            f"n must be an integer >= 2 (n = 0 and 1 are rigid-body motions, sec. 5.3), "
            f"got {x_repr(n)}."
        )


def check_gamma(gamma) -> None:
    """Removed sector ``gamma`` in ``(0, 2*pi)`` (eq:planar-beta0)."""
    _check_open_interval("gamma", gamma, 2 * math.pi, "2*pi")


def check_positive(name: str, x) -> None:
    check_finite(name, x)
    a = _concrete(x)
    if a is not None and np.any(a <= 0):
        raise ValueError(f"{name} must be > 0, got {x_repr(x)}.")


def x_repr(x) -> str:
    a = np.asarray(x)
    if a.ndim == 0:
        return repr(a.item())
    bad = a.ravel()[:5]
    return f"an array of shape {a.shape} (first values {bad.tolist()})"
