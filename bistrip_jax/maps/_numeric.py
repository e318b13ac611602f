r"""Numeric threshold map: the circle's thresholds of both families, `n = 2..N`, on a
grid of `(Kr_bar, beta0)`, from the exact co-rotating Jacobian of the full ODE (no closed
form), vmapped over the grid.

For each point and `n`, the test function of :mod:`stability.circle_modes` is used:
$f(\beta_n) = \mathrm{Re}[\det(A - i n I) / \text{phase}]$ (the constant phase is the
nearest of $1, i, -1, -i$ to that of the largest sampled determinant), which changes sign
at each simple threshold.  All of it runs under `jax.vmap`:

1. **scan**: `f` on a fixed grid of natural angles around `beta0`, log-spaced in
   $|\beta_n - \beta_0|$ from `offset_min` to `offset_max` on each side, clipped to
   `beta_n_bounds` (the centerline threshold lies `O(1/Kr_bar)` above `beta0`, the ridge
   threshold `O(1)` below it: a log-spaced scan resolves both for any stiffness);
2. **bracket**: the first `max_brackets` sign changes;
3. **root find**: `optimistix.Bisection` in each bracket (`throw=False`; each member's
   `result` is read), on `f` divided by its secant slope over the bracket so that the
   residual tolerance and the interval tolerance both measure `beta_n`;
4. **family**: from the null vector of $A - i n I$ at the root (a ridge mode moves
   $\beta$, a centerline mode $\Omega_{III}$; appendix B); the ridge threshold is the
   largest ridge root, the centerline threshold the smallest centerline root (as
   :func:`stability.numeric_threshold`).

Each family and `n` gets a status (:mod:`maps.status`): `solved`, `no_bracket` (no root
of that family within the bounds), `not_converged`, `nonfinite`; a value is `NaN` unless
solved.  Compare with `analysis.threshold_map` (`eq:RidgeModeCriterion`,
`eq:centerlineModeCriterion`).
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._validation import check_beta0, check_Kr_bar, check_n
from ..base_state._params import RingParameters
from ..model import state as st
from ..stability._circle_modes import corotating_jacobian
from .status import RESULTS, to_code
from ._tiles import fingerprint, run_tiles


class NumericThresholds(eqx.Module):
    """Settings of the numeric threshold search (the algorithm object).

    **Arguments:**

    - `beta_n_bounds`: `(lo, hi)` searched for roots (default `(-pi/2, pi/2)`: outside,
      the flaps interpenetrate, sec. 7).
    - `scan_points`: scan points on each side of `beta0` (static).
    - `offset_min`, `offset_max`: smallest and largest `|beta_n - beta0|` scanned.
    - `max_brackets`: sign changes refined per `n` (static).
    - `atol`, `rtol`: bisection tolerances on `beta_n` (radians).
    - `max_steps`: bisection steps (static).

    **Raises:** `ValueError` for out-of-range settings.
    """

    beta_n_bounds: tuple = (-math.pi / 2, math.pi / 2)
    scan_points: int = eqx.field(static=True, default=64)
    offset_min: float = 1e-9
    offset_max: float = math.pi
    max_brackets: int = eqx.field(static=True, default=4)
    atol: float = 1e-12
    rtol: float = 0.0
    max_steps: int = eqx.field(static=True, default=200)

    def __check_init__(self):
        lo, hi = self.beta_n_bounds
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise ValueError(f"beta_n_bounds must be finite with lo < hi, got {self.beta_n_bounds!r}.")
        if not (0 < self.offset_min < self.offset_max):
            raise ValueError("need 0 < offset_min < offset_max, got "
                             f"{self.offset_min!r} and {self.offset_max!r}.")
        for name in ("scan_points", "max_brackets", "max_steps"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}.")
        if not (self.atol > 0 and self.rtol >= 0):
            raise ValueError(f"need atol > 0 and rtol >= 0, got {self.atol!r}, {self.rtol!r}.")

    def settings(self) -> dict:
        return {"beta_n_bounds": list(map(float, self.beta_n_bounds)),
                "scan_points": self.scan_points, "offset_min": self.offset_min,
                "offset_max": self.offset_max, "max_brackets": self.max_brackets,
                "atol": self.atol, "rtol": self.rtol, "max_steps": self.max_steps}


def _i_n(n):
    return jax.lax.complex(jnp.zeros_like(n), jnp.asarray(n, dtype=float))


def _raw_det(Kr_bar, beta0, n, beta_n):
    A = corotating_jacobian(RingParameters(Kr_bar, beta0, beta_n)).astype(jnp.complex128)
    return jnp.linalg.det(A - _i_n(n) * jnp.eye(17, dtype=jnp.complex128))


def _is_ridge_mode(Kr_bar, beta0, n, beta_n):
    """The family of the null vector of `A - i n I` at `beta_n` (as `mode_family`)."""
    A = corotating_jacobian(RingParameters(Kr_bar, beta0, beta_n)).astype(jnp.complex128)
    _, _, Vh = jnp.linalg.svd(A - _i_n(n) * jnp.eye(17, dtype=jnp.complex128))
    v = jnp.conj(Vh[-1])
    return jnp.abs(v[st.BETA]) > jnp.abs(v[st.OMEGA_III])


def scan_grid(beta0, alg: NumericThresholds):
    """The scan points `(2 scan_points + 2,)`, ascending: the bounds and `beta0 -+` the
    log-spaced offsets, clipped to the bounds."""
    lo, hi = alg.beta_n_bounds
    d = jnp.geomspace(alg.offset_min, alg.offset_max, alg.scan_points)
    pts = jnp.concatenate([jnp.array([lo]), beta0 - d[::-1], beta0 + d, jnp.array([hi])])
    return jnp.clip(pts, lo, hi)


def mode_thresholds(Kr_bar, beta0, n, alg: NumericThresholds):
    """Both thresholds of wavenumber `n` at one point (traced; vmappable).

    **Returns:** dict of scalars: `ridge`, `centerline` (`NaN` unless solved),
    `ridge_status`, `centerline_status`, `ridge_steps`, `centerline_steps`.
    """
    grid = scan_grid(beta0, alg)
    # lax.map, not vmap, inside a point: the batch axis is the grid (outer vmap); a
    # nested vmap of these LAPACK calls deadlocked XLA:CPU with 2 host devices (docs/maps.md)
    raw = jax.lax.map(lambda b: _raw_det(Kr_bar, beta0, n, b), grid)
    k = jnp.argmax(jnp.abs(raw))
    big = raw[k]
    quarter = jnp.round(jnp.angle(big) / (jnp.pi / 2)) * (jnp.pi / 2)
    phase = jax.lax.complex(jnp.cos(quarter), jnp.sin(quarter))
    scale = jnp.abs(big)
    f = jnp.real(raw / phase) / scale
    finite = jnp.all(jnp.isfinite(f)) & jnp.isfinite(scale) & (scale > 0)
    change = jnp.sign(f[1:]) * jnp.sign(f[:-1]) < 0
    nb = alg.max_brackets
    idx = jnp.nonzero(change, size=nb, fill_value=0)[0]
    has = (jnp.arange(nb) < jnp.sum(change)) & finite
    lo, hi, flo, fhi = grid[idx], grid[idx + 1], f[idx], f[idx + 1]
    solver = optx.Bisection(rtol=alg.rtol, atol=alg.atol, flip=False)

    def refine(lo, hi, flo, fhi, ok):
        slope = jnp.where(ok, (fhi - flo) / jnp.where(ok, hi - lo, 1.0), 1.0)

        def g(b, _):
            return jnp.real(_raw_det(Kr_bar, beta0, n, b) / phase) / scale / slope

        sol = optx.root_find(g, solver, 0.5 * (lo + hi), options=dict(lower=lo, upper=hi),
                             max_steps=alg.max_steps, throw=False)
        root = sol.value
        conv = sol.result == optx.RESULTS.successful
        return root, conv, _is_ridge_mode(Kr_bar, beta0, n, root), sol.stats["num_steps"]

    roots, conv, ridge, steps = jax.lax.map(lambda a: refine(*a), (lo, hi, flo, fhi, has))
    mid = 0.5 * (lo + hi)

    def pick(mask, largest):
        key = jnp.where(mask, mid if largest else -mid, -jnp.inf)
        j = jnp.argmax(key)
        any_ = jnp.any(mask)
        r, c, s = roots[j], conv[j], steps[j]
        code = RESULTS.where(jnp.isfinite(r), RESULTS.solved, RESULTS.nonfinite)
        code = RESULTS.where(c, code, RESULTS.not_converged)
        code = RESULTS.where(any_, code, RESULTS.no_bracket)
        code = RESULTS.where(finite, code, RESULTS.nonfinite)
        stored = jnp.asarray(to_code(code), dtype=int)
        return jnp.where(code == RESULTS.solved, r, jnp.nan), stored, jnp.where(any_, s, 0)

    r_val, r_code, r_steps = pick(has & ridge, largest=True)
    c_val, c_code, c_steps = pick(has & ~ridge, largest=False)
    return dict(ridge=r_val, centerline=c_val, ridge_status=r_code, centerline_status=c_code,
                ridge_steps=r_steps, centerline_steps=c_steps)


def point_thresholds(Kr_bar, beta0, extras):
    """All `n` at one grid point: the kernel of the map (`extras = (alg, n)`, `n` a
    float array `(N,)`). Values `(N,)` per key."""
    alg, ns = extras
    return jax.lax.map(lambda n: mode_thresholds(Kr_bar, beta0, n, alg), ns)


_point_jit = eqx.filter_jit(point_thresholds)


def point_thresholds_loop(Kr_bar, beta0, n, alg: NumericThresholds | None = None) -> dict:
    """The same solver, one jitted call per grid point in a Python loop (the reference
    for `vmap` and the benchmark's loop column).  Arguments and returns as
    :func:`numeric_threshold_map`."""
    alg = NumericThresholds() if alg is None else alg
    Kr, b0, ns = _checked(Kr_bar, beta0, n)
    rows = [
        {k: np.asarray(v) for k, v in _point_jit(jnp.asarray(K), jnp.asarray(b), (alg, ns)).items()}
        for K in Kr for b in b0
    ]
    out = {k: np.stack([r[k] for r in rows]).reshape(Kr.size, b0.size, -1) for k in rows[0]}
    return {"Kr_bar": Kr, "beta0": b0, "n": np.asarray(ns).astype(int), **out}


def _checked(Kr_bar, beta0, n):
    Kr = np.atleast_1d(np.asarray(Kr_bar, dtype=float))
    b0 = np.atleast_1d(np.asarray(beta0, dtype=float))
    ns = np.atleast_1d(np.asarray(n))
    if Kr.ndim != 1 or b0.ndim != 1 or ns.ndim != 1:
        raise ValueError("Kr_bar, beta0 and n must be 1-D arrays (the grid axes), got shapes "
                         f"{Kr.shape}, {b0.shape}, {ns.shape}.")
    check_Kr_bar(Kr)
    check_beta0(b0)
    check_n(ns)
    return Kr, b0, jnp.asarray(ns, dtype=float)


def map_settings(alg: NumericThresholds, tile_size: int) -> dict:
    return {"map": "numeric_thresholds", "algorithm": alg.settings(), "tile_size": int(tile_size)}


def numeric_threshold_map(Kr_bar, beta0, n, alg: NumericThresholds | None = None, *,
                          tile_size: int = 256, devices=None, store=None, on_tile=None):
    """Thresholds of both families for every `n` on the grid `Kr_bar[K] x beta0[B]`,
    vmapped over the grid and sharded over `devices` (module docstring).

    **Arguments:** 1-D `Kr_bar[K] > 0`, `beta0[B]` in `(0, pi/2)`, integer `n[N] >= 2`;
    `alg`: :class:`NumericThresholds`; `tile_size`, `devices`, `store`, `on_tile`: as
    :func:`tiles.run_tiles` (the store key is the fingerprint of the grid and settings).

    **Returns:** dict of NumPy arrays: the grid, `ridge[K,B,N]`, `centerline[K,B,N]`
    (`NaN` unless solved), `ridge_status`, `centerline_status` (codes of
    :mod:`maps.status`), `ridge_steps`, `centerline_steps` (bisection steps), and
    `"info"` (tiles computed/loaded, devices).

    **Raises:** `ValueError` for bad grids.
    """
    alg = NumericThresholds() if alg is None else alg
    Kr, b0, ns = _checked(Kr_bar, beta0, n)
    KK, BB = np.meshgrid(Kr, b0, indexing="ij")
    settings = map_settings(alg, tile_size)
    key = fingerprint(settings, Kr, b0, np.asarray(ns))
    out, info = run_tiles(point_thresholds, (KK.ravel(), BB.ravel()), (alg, ns),
                          tile_size=tile_size, devices=devices, store=store, key=key,
                          on_tile=on_tile)
    shaped = {k: v.reshape(Kr.size, b0.size, -1) for k, v in out.items()}
    return {"Kr_bar": Kr, "beta0": b0, "n": np.asarray(ns).astype(int), **shaped,
            "info": {**info, "key": key, "settings": settings}}
