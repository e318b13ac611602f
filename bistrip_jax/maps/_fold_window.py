r"""The ridge bistability window over `(Kr_bar, beta0)` from fold curves: the fold of the
ridge `n = 2` branch (`scenes.fold_system`, the minimally augmented fold system of the
shooting BVP `eq:auto-BVP`) continued along the grid, instead of one branch continuation
per grid point (:mod:`maps._window`).

1. **seed**: one fold at `(Kr_bar[0], max beta0)` from a branch continuation
   (`scenes.start_fold`, the diagram's route), or the caller's `start`;
2. **seed column**: the fold continued in `Kr_bar` along the column `beta0 = max beta0`
   (:func:`fold_sweep`);
3. **rows**: from each row's seed-column fold, the fold continued in `beta0` towards the
   smaller values (:func:`fold_sweep`, one compiled kernel per row, rows tiled, batched
   and sharded as the other maps: :func:`maps.run_tiles`).

A sweep is natural-parameter continuation on the grid's own values: the predictor is the
Lagrange extrapolation of the last `order + 1` solved folds in the swept parameter
(quadratic by default), the corrector `optimistix.Newton` on the fold system with exact
derivatives (:func:`scenes.newton_fold`).  Each grid point's fold is the converged
solution of the fold system at that point, so it is the fold of the branch continuation
with the same discretisation (the per-point route) to the tolerances of the two solves.

**Where the window closes.**  Along a row towards small `beta0` the fold's amplitude `A`
(:func:`scenes.fold_amplitude`) goes to zero at the degenerate point, where the fold meets
the branch point and the bifurcation turns supercritical (``docs/criticality.md``): there
`A^2` is linear in the distance (`A^2 = -a2 / (2 a4)`, `a2` linear).  A grid point past it
has the status `supercritical` (no window: a normal outcome).  A point is past it when the
zero of `A^2`, extrapolated in `beta0` from the last solved folds of the row (the line
through two, refined by one Newton step on the parabola through three), lies before it
and Newton finds no fold there, or when Newton converged to a shape of amplitude below
`min_amplitude` (the circle at its threshold also solves the fold system).  That zero is
the row's degenerate point (`degenerate_beta0`); its `beta_n` is the closed-form threshold
there.  With the fixed-amplitude solves of `scenes.fold_curve` it is exact; the
extrapolation's error is measured in ``docs/maps.md``.

Each point gets a status (:mod:`maps.status`): `solved`, `supercritical`,
`fold_not_converged` (Newton failed from the predictor; the sweep goes on from the last
solved folds), `stop_condition` (`|mu| > MU_STOP` or `beta` at the model's edge at the
converged fold: the discretisation does not resolve it).  `fold` and `width` are `NaN`
except where `solved`.
"""

from concurrent.futures import ThreadPoolExecutor

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..base_state._params import RingParameters
from ..model import state as st
from ..scenes._criticality import _threshold as family_threshold
from ..scenes._ring import BETA_STOP, MU_STOP
from ..scenes._ring_folds import FoldArgs, fold_amplitude, fold_system, newton_fold, start_fold
from ..solvers.shooting import Shooting, ShootingUnknowns
from ._numeric import _checked
from ._tiles import fingerprint
from .status import RESULTS, to_code


class FoldWindowSettings(eqx.Module):
    """Settings of the window map from fold curves.

    **Arguments:**

    - `shooting`: the discretisation (default: the per-point window map's, 32 segments x 8
      Tsit5 steps, so that both routes solve the same discrete problem).
    - `tol`: Newton tolerance on the fold system (`rtol = atol`, Cauchy termination:
      the last step and the residual before it below `tol`; that step is applied and
      Newton's convergence is quadratic, so the fold's error is far below `tol`: a 16 x 16
      map with `tol = 1e-6` equals the one with `1e-8` to 1.7e-14 in `beta_n`, with 719
      Newton steps instead of 903, measured).
    - `max_steps`: Newton steps per attempt (static; converging solves take 2 to 4 from
      the predictors, measured in ``docs/maps.md``).
    - `order`: degree of the predictor's extrapolation along a sweep (0, 1 or 2; static).
    - `min_amplitude`: a converged fold of smaller amplitude is the circle (the window has
      closed).
    """

    shooting: Shooting = eqx.field(default_factory=Shooting)
    tol: float = 1e-6
    max_steps: int = eqx.field(static=True, default=8)
    order: int = eqx.field(static=True, default=2)
    min_amplitude: float = 5e-3

    def __check_init__(self):
        if self.order not in (0, 1, 2):
            raise ValueError(f"order must be 0, 1 or 2, got {self.order!r}.")
        if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise ValueError(f"max_steps must be an integer >= 1, got {self.max_steps!r}.")
        if not (0 < self.tol < 1e-3 and self.min_amplitude > 0):
            raise ValueError(f"tol must lie in (0, 1e-3) and min_amplitude be > 0, got {self.tol!r}, "
                             f"{self.min_amplitude!r}.")

    def settings(self) -> dict:
        sh = self.shooting
        return {"shooting": {"num_segments": sh.num_segments, "steps_per_segment": sh.steps_per_segment,
                             "solver": type(sh.solver).__name__, "rtol": sh.rtol, "atol": sh.atol},
                "tol": self.tol, "max_steps": self.max_steps, "order": self.order,
                "min_amplitude": self.min_amplitude}


def _extrapolation_weights(S, n, s, order):
    """Weights of the last `min(n, order + 1)` points `S` (most recent first) that
    extrapolate a smooth function of `s` to `s` (Lagrange)."""
    safe = lambda d: jnp.where(d == 0, 1.0, d)  # noqa: E731 (unused slots have S equal)
    s0, s1, s2 = S[0], S[1], S[2]
    w1 = jnp.array([1.0, 0.0, 0.0])
    w2 = jnp.array([(s - s1) / safe(s0 - s1), (s - s0) / safe(s1 - s0), 0.0])
    w3 = jnp.array([(s - s1) * (s - s2) / safe((s0 - s1) * (s0 - s2)),
                    (s - s0) * (s - s2) / safe((s1 - s0) * (s1 - s2)),
                    (s - s0) * (s - s1) / safe((s2 - s0) * (s2 - s1))])
    k = jnp.minimum(n, order + 1)
    return jnp.where(k >= 3, w3, jnp.where(k == 2, w2, w1))


def fold_sweep(y_start, thetas, s, args: FoldArgs, settings: FoldWindowSettings, ref=None, ref_ok=None,
               active=None):
    """Folds along a line of the parameter plane (module docstring), traced (one
    `lax.scan`).

    **Arguments:** `y_start` `(N + 1,)`: the fold (or a guess of it) at `thetas[0]`;
    `thetas` `(B, 2)`: the `(Kr_bar, beta0)` of the points in sweep order; `s` `(B,)`: the
    swept coordinate (monotone; the predictor extrapolates in it); `args`: the fold
    system's :class:`scenes.FoldArgs`; `settings`; `ref` `(B, N + 1)`, `ref_ok` `(B,)`:
    the folds of a neighbouring parallel line at the same `s` (the previous row) and where
    they were solved, or `None`.  With a reference, the predictor at `s_j` is the
    extrapolation `E(s_j)` of this line's last folds plus the reference's own
    extrapolation error there, `ref_j - E_ref(s_j)` (the same weights on the reference's
    folds at the same columns): the two errors differ by the change between the lines
    times a derivative, so the guess is as much closer as the lines are near.  `active`
    `(B,)`: the points to solve (default all; the others are padding, so that lines of
    different lengths share one compiled sweep).

    **Returns:** dict: `fold` `(B,)` (`beta_n`, `NaN` unless solved), `status` `(B,)`
    (stored codes), `mu`, `amplitude`, `newton_steps` `(B,)`, `u` `(B, N + 1)` (the
    solutions, `NaN` unless solved) and `degenerate_s` (scalar: the swept coordinate of
    the degenerate point, `NaN` where the sweep did not reach it).
    """
    y_start = jnp.asarray(y_start, float)
    nan = jnp.asarray(jnp.nan)
    sup, solved = to_code(RESULTS.supercritical), to_code(RESULTS.solved)
    unresolved, failed = to_code(RESULTS.stop_condition), to_code(RESULTS.fold_not_converged)

    B, N = s.shape[0], y_start.shape[0]
    ref = jnp.zeros((B, N)) if ref is None else jnp.asarray(ref, float)
    ref_ok = jnp.zeros(B, bool) if ref_ok is None else jnp.asarray(ref_ok, bool)
    active = jnp.ones(B, bool) if active is None else jnp.asarray(active, bool)

    def solve(Y, S, C, n, theta, sj, j):
        w = _extrapolation_weights(S, n, sj, settings.order)
        used = jnp.arange(3) < jnp.minimum(n, settings.order + 1)
        # the reference's correction, where it has the point and every extrapolated column
        corr_ok = (j >= 0) & ref_ok[jnp.maximum(j, 0)] & jnp.all(~used | ((C >= 0) & ref_ok[jnp.maximum(C, 0)]))
        corr = jnp.where(corr_ok, ref[jnp.maximum(j, 0)] - w @ ref[jnp.maximum(C, 0)], 0.0)
        guess = jnp.where(n > 0, w @ Y + corr, y_start)
        y, ok, steps = newton_fold(theta, guess, args, settings.tol, settings.max_steps)
        amp = fold_amplitude(y, theta, args)
        x = args.shooting.unpack(y[:-1], RingParameters(theta[0], theta[1], y[-1]))
        resolved = (jnp.abs(ShootingUnknowns.mu_of(y[:-1])) <= MU_STOP) & (jnp.min(x.nodes[:, st.BETA]) > BETA_STOP)
        return y, ok, steps, amp, resolved

    def push(hist, y, theta, sj, amp, j, good):
        Y, T, S, C, A2, n = hist
        shift = lambda H, h: jnp.where(good, jnp.concatenate([jnp.asarray(h)[None], H[:2]]), H)  # noqa: E731
        return shift(Y, y), shift(T, theta), shift(S, sj), shift(C, j), shift(A2, amp**2), jnp.where(good, n + 1, n)

    def step(carry, inp):
        hist, closed, s_star = carry
        theta, sj, j, act = inp

        def crossing(hist):
            # the zero of A^2 extrapolated from the last solved folds (the line through two,
            # then one Newton step on the parabola through three): the degenerate point,
            # when it lies between the last fold and this point
            Y, T, S, C, A2, n = hist
            slope = (A2[0] - A2[1]) / jnp.where(S[0] == S[1], 1.0, S[0] - S[1])
            line = S[0] - A2[0] / jnp.where(slope == 0, jnp.inf, slope)
            w = _extrapolation_weights(S, n, line, 2)
            dw = jax.jacfwd(lambda r: _extrapolation_weights(S, n, r, 2))(line)
            q, dq = w @ A2, dw @ A2
            root = jnp.where((n >= 3) & (dq != 0), line - q / jnp.where(dq == 0, 1.0, dq), line)
            before = lambda r: ((r - S[0]) * (sj - S[0]) > 0) & (jnp.abs(r - S[0]) <= jnp.abs(sj - S[0]))  # noqa: E731
            # expected when either estimate lies before this point (the line's errs early,
            # the parabola's either way: a failure there is what the closing window predicts)
            # the reported point lies between the last fold and this point, as the statuses say
            root = jnp.where(before(root), root, jnp.where(before(line), line, sj))
            return root, (n >= 2) & (before(root) | before(line))

        _, expected = crossing(hist)

        # attempts: 0, this point; after a failure 1, half-way from the last fold (kept in
        # the history when it converged) and 2, this point again; 3, done.  No second
        # attempt where the degenerate point is expected before this point (a failure is
        # then what the closing window predicts).  One solve in the loop's body: one trace
        # of the fold Newton.  Past the degenerate point, none.
        def attempt(state):
            hist, phase, _, total = state
            Y, T, S, C, A2, n = hist
            half = phase == 1
            s_t, th_t = jnp.where(half, 0.5 * (S[0] + sj), sj), jnp.where(half, 0.5 * (T[0] + theta), theta)
            y, ok, steps, amp, resolved = solve(Y, S, C, n, th_t, s_t, jnp.where(half, -1, j))
            hist = push(hist, y, th_t, s_t, amp, -1, half & ok & (jnp.abs(amp) >= settings.min_amplitude))
            retry = (phase == 0) & ~ok & (n > 0) & ~expected
            return hist, jnp.where(retry, 1, jnp.where(half, 2, 3)), (y, ok, amp, resolved), total + steps

        Y0 = hist[0]
        none = (Y0[0] * nan, jnp.asarray(False), nan, jnp.asarray(False))
        hist, _, (y, ok, amp, resolved), steps = jax.lax.while_loop(
            lambda state: state[1] < 3, attempt, (hist, jnp.where(closed | ~act, 3, 0), none, jnp.asarray(0)))
        mu = ShootingUnknowns.mu_of(y[:-1])
        small = jnp.abs(amp) < settings.min_amplitude
        root, crossed = crossing(hist)  # with the half-way fold, when one was solved
        good = ok & resolved & ~small & ~closed
        # a converged fold that the mesh does not resolve (|mu| or beta at the edge) is still
        # a solution of the discrete fold system: the predictor may use it, the map may not
        usable = ok & ~small & ~closed
        newly = act & ~closed & ~usable & (crossed | (ok & small))
        # the degenerate point: the extrapolated zero (or, when Newton fell onto the circle
        # without a crossing predicted, this point)
        s_star = jnp.where(newly, jnp.where(crossed, root, sj), s_star)
        closed = closed | newly
        code = jnp.where(closed, sup, jnp.where(good, solved, jnp.where(ok & ~resolved, unresolved, failed)))
        code = jnp.where(act, code, to_code(RESULTS.padding))
        hist = push(hist, y, theta, sj, amp, j, usable)
        hist = jax.lax.cond((j == 0) & usable & use_tangent, lambda h: behind(h, y, theta, sj), lambda h: h, hist)
        out = dict(fold=jnp.where(good, y[-1], nan), status=code, mu=mu, amplitude=amp, newton_steps=steps,
                   u=jnp.where(usable, y, nan))
        return (hist, closed, s_star), out

    s, thetas = jnp.asarray(s, float), jnp.asarray(thetas, float)
    ds = (s[1] - s[0]) if B > 1 else jnp.asarray(0.0)
    use_tangent = ~jnp.any(ref_ok) & (ds != 0) & (active[min(1, B - 1)] if B > 1 else False)
    dtheta = (thetas[min(1, B - 1)] - thetas[0]) / jnp.where(ds == 0, 1.0, ds)

    def behind(hist, y, theta, sj):
        # no reference line: a point one step behind the start on the fold curve's tangent
        # (dy/ds = -G_y^-1 G_theta dtheta/ds), so that the first predictor is linear, not
        # constant (no column of the reference: C = -1)
        Jy, Jt = jax.jacfwd(fold_system, argnums=(0, 1))(y, theta, args)
        t = -jnp.linalg.solve(Jy, Jt @ dtheta)
        Y, T, S, C, A2, n = hist
        yb, thb = y - ds * t, theta - ds * dtheta
        return (Y.at[1].set(yb), T.at[1].set(thb), S.at[1].set(sj - ds), C.at[1].set(-1),
                A2.at[1].set(fold_amplitude(yb, thb, args) ** 2), n + 1)

    init = ((jnp.zeros((3, N)), jnp.zeros((3, 2)), jnp.zeros(3), jnp.zeros(3, int), jnp.zeros(3), jnp.asarray(0)),
            jnp.asarray(False), nan)
    (_, _, s_star), out = jax.lax.scan(step, init, (jnp.asarray(thetas, float), jnp.asarray(s, float),
                                                    jnp.arange(B), active))
    return {**out, "degenerate_s": s_star}


@eqx.filter_jit
def _sweep(y_start, thetas, s, args, settings, ref, ref_ok, active):
    return fold_sweep(y_start, thetas, s, args, settings, ref, ref_ok, active)


def _padded_sweep(y_start, thetas, s, args, settings, ref, ref_ok, length):
    """:func:`_sweep` on a line padded to `length` points (repeats of its last point,
    inactive): the seed column and the rows share one compiled program."""
    B = len(s)
    idx = np.minimum(np.arange(length), B - 1)
    pad = lambda a: jnp.asarray(np.asarray(a)[idx])  # noqa: E731
    out = _sweep(jnp.asarray(y_start), pad(thetas), pad(s), args, settings, pad(ref), pad(ref_ok) & (np.arange(length) < B),
                 jnp.asarray(np.arange(length) < B))
    return {k: (np.asarray(v)[:B] if k != "degenerate_s" else np.asarray(v)) for k, v in out.items()}


#: the arrays of one row, as saved to the store
ROW_KEYS = ("fold", "status", "mu", "amplitude", "newton_steps", "u", "degenerate_s")


def fold_window_map(Kr_bar, beta0, settings: FoldWindowSettings | None = None, *, start=None, store=None,
                    on_row=None, workers: int = 2):
    """The ridge bistability window `[threshold, fold]` (`n = 2`) on the grid
    `Kr_bar[K] x beta0[B]` from fold curves (module docstring).

    The seed column runs first, then the rows in `workers` chunks of consecutive `Kr_bar`
    on as many threads at once, each row predicted from the previous one of its chunk
    (:func:`fold_sweep`'s `ref`): one compiled program serves every row.  A `store` (the
    protocol of :func:`maps.run_tiles`, one "tile" per row) gets each finished row, so an
    interrupted map resumes.

    **Arguments:** the grid (1-D, `K, B >= 1`); `settings`: :class:`FoldWindowSettings`;
    `start`: `(y, args)` of `scenes.start_fold` at `(Kr_bar[0], max beta0)` (default:
    computed); `store`; `on_row(index, num_rows, loaded)`: called after each row (from the
    chunk's thread); `workers`: the number of chunks and threads (a chunk's first row starts
    from its seed-column fold without a reference row, so the predictors, hence the
    Newton iterates, depend on it: part of the store's key; the folds agree to the
    tolerance).

    **Returns:** dict of NumPy arrays: the grid, `threshold[K,B]` (the closed-form ridge
    threshold `n = 2`), `fold[K,B]`, `width[K,B]` (`NaN` unless solved), `status[K,B]`,
    `mu`, `amplitude`, `newton_steps[K,B]`; `degenerate_beta0[K]`, `degenerate_beta_n[K]`
    (where each row's window closes, `NaN` where the row does not reach it); the seed
    column's `seed_status[K]` and `seed_newton_steps[K]`; and `"info"`.

    **Raises:** `ValueError` for a bad grid or `workers`, or when the seed point has no
    resolved fold (`scenes.start_fold`'s message).
    """
    settings = FoldWindowSettings() if settings is None else settings
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}.")
    Kr, b0, _ = _checked(Kr_bar, beta0, [2])
    if np.any(np.diff(Kr) <= 0) or np.any(np.diff(b0) == 0):
        raise ValueError("Kr_bar must increase and beta0 have distinct values (the rows are swept in order).")
    sh = settings.shooting
    order = np.argsort(-b0, kind="stable")  # sweep from the widest window (largest beta0) down
    b_sweep = b0[order]
    if start is None:
        start = start_fold(RingParameters(float(Kr[0]), float(b_sweep[0]), 0.0), sh, "ridge", 2)
    y0, args = start
    seed_theta = np.array([float(args.params.Kr_bar), float(args.params.beta0)])
    if not np.allclose(seed_theta, [Kr[0], b_sweep[0]], rtol=1e-12, atol=0):
        raise ValueError(f"start must be the fold at (Kr_bar[0], max beta0) = ({Kr[0]:g}, {b_sweep[0]:g}), got one "
                         f"at ({seed_theta[0]:g}, {seed_theta[1]:g}).")
    K, B, N = Kr.size, b0.size, np.asarray(y0).shape[0]
    L = max(K, B)
    col = _padded_sweep(y0, np.stack([Kr, np.full(K, b_sweep[0])], axis=1), Kr, args, settings, np.zeros((K, N)),
                        np.zeros(K, bool), L)
    chunks = int(min(workers, K))
    key = fingerprint({"map": "ridge_window_fold_curves", "window": settings.settings(), "row_chunks": chunks},
                      Kr, b0, np.asarray(y0))

    def sweep_rows(indices):
        # one chunk of consecutive rows, each predicted from the previous one
        done, ref, ref_ok = {}, np.zeros((B, N)), np.zeros(B, bool)
        for r in indices:
            row = store.load(key, r) if store is not None else None
            loaded = row is not None and set(row) == set(ROW_KEYS)
            if not loaded:
                y_start = col["u"][r] if np.isfinite(col["u"][r]).all() else np.asarray(y0)
                TH = np.stack([np.full(B, Kr[r]), b_sweep], axis=1)
                row = _padded_sweep(y_start, TH, b_sweep, args, settings, ref, ref_ok, L)
                if store is not None:
                    store.save(key, r, row, {"index": r, "Kr_bar": float(Kr[r]), "num_rows": K})
            row = {k: np.asarray(row[k]) for k in ROW_KEYS}
            done[r] = (row, bool(loaded))
            ref_ok = np.isfinite(row["u"]).all(axis=1)  # converged folds, resolved or not
            ref = np.where(ref_ok[:, None], row["u"], 0.0)
            if on_row is not None:
                on_row(r, K, loaded)
        return done

    bounds = np.linspace(0, K, chunks + 1).round().astype(int)
    with ThreadPoolExecutor(max_workers=chunks, thread_name_prefix="fold-rows") as pool:
        parts = pool.map(sweep_rows, [range(a, b) for a, b in zip(bounds[:-1], bounds[1:])])
        done = {r: v for part in parts for r, v in part.items()}
    rows, loaded_rows = [done[r][0] for r in range(K)], [done[r][1] for r in range(K)]
    back = np.argsort(order)  # sweep order -> grid order
    grid = {k: np.stack([row[k] for row in rows])[:, back] for k in ("fold", "status", "mu", "amplitude",
                                                                      "newton_steps")}
    KK, BB = np.meshgrid(Kr, b0, indexing="ij")
    thr = np.asarray(family_threshold(KK, BB, "ridge", 2))
    deg_b = np.array([float(row["degenerate_s"]) for row in rows])
    deg_bn = np.where(np.isfinite(deg_b), np.asarray(family_threshold(Kr, np.nan_to_num(deg_b, nan=0.5), "ridge", 2)),
                      np.nan)
    return {"Kr_bar": Kr, "beta0": b0, "threshold": thr, "width": grid["fold"] - thr, **grid,
            "degenerate_beta0": deg_b, "degenerate_beta_n": deg_bn, "seed_status": col["status"],
            "seed_newton_steps": col["newton_steps"],
            "info": {"key": key, "store_key": key, "settings": settings.settings(), "num_tiles": K,
                     "computed": [r for r in range(K) if not loaded_rows[r]],
                     "loaded": [r for r in range(K) if loaded_rows[r]], "tile_size": B, "num_devices": 1,
                     "workers": chunks, "devices": [str(jax.devices()[0])]}}
