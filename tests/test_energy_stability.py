"""Stability of equilibria from the second variation of the discrete energy
(`stability.energy`, `stability.equilibrium`; docs/stability.md)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from bistrip_jax import analysis
from bistrip_jax.base_state import RingParameters
from bistrip_jax.solvers._postprocess import solution_states
from bistrip_jax.stability import _energy as en
from bistrip_jax.stability import _equilibrium as eq
from bistrip_jax.stability import _kkt as kkt

from .helpers import DEFAULT_SCENE

K, B0 = DEFAULT_SCENE["Kr_bar"], DEFAULT_SCENE["beta0"]
RIDGE = float(analysis.ridge_threshold(K, B0, 2))
CTL = float(analysis.centerline_threshold(K, B0, 2))


def test_discrete_circle_is_a_closed_equilibrium_and_energy_matches_postprocess():
    """The circle sampled on the grid closes (6 constraints ~1e-15) and is a KKT point
    (the grid's symmetry; residual at round-off); its discrete energy equals the
    solvers' energy of the same state (one density, eq:bendingEnergy3 + U_r)."""
    from bistrip_jax.base_state import circular_state
    from bistrip_jax.solvers import _postprocess as postprocess

    p = RingParameters(K, B0, 0.3)
    g = en.EnergyGrid(32)
    x = en.circle_unknowns(p, g)
    assert float(jnp.max(jnp.abs(en.closure(x, p, g)))) < 1e-13
    stat, clo = eqx.filter_jit(kkt.kkt_residual)(x, p, g)
    assert float(stat) < 1e-10 and float(clo) < 1e-13
    X = circular_state(jnp.asarray(g.nodes), K, B0, 0.3)
    e_ref = float(postprocess.total_energy(X, p))
    assert abs(float(en.discrete_energy(x, p, g)) - e_ref) < 1e-10 * abs(e_ref)


@pytest.mark.slow  # jax.hessian of the discrete Lagrangian at N = 17: ~40 s on 2 cores
@pytest.mark.parametrize("num_cells", [17])  # odd: the roll by one cell has no symmetric twin
def test_chain_derivatives_equal_autodiff(num_cells):
    """The Lagrangian's gradient, Hessian and closure Jacobian from the chain structure
    (`stability.lagrangian_derivatives`) equal jax.grad / jax.hessian / jax.jacfwd through
    the chain of cell maps, at a random state far from equilibrium (an odd grid too): both
    routes are exact, so they agree to round-off (1e-12 relative: the matrices' entries
    are O(1/h), sums of O(N) terms)."""
    from bistrip_jax.stability import _lagrangian_derivatives as ld

    p = RingParameters(K, B0, 0.3)
    g = en.EnergyGrid(num_cells)
    rng = np.random.default_rng(num_cells)
    x = en.circle_unknowns(p, g) + 0.1 * jnp.asarray(rng.normal(size=2 * num_cells))
    lam = jnp.asarray(rng.normal(size=6))
    jit = eqx.filter_jit  # op by op, these take minutes
    grad, H, J = jit(ld.lagrangian_derivatives)(x, lam, p, g)
    rel = lambda a, b: float(jnp.max(jnp.abs(a - b)) / jnp.max(jnp.abs(b)))
    assert rel(grad, jit(jax.grad(en.lagrangian))(x, lam, p, g)) < 1e-12
    assert rel(H, jit(jax.hessian(en.lagrangian))(x, lam, p, g)) < 1e-12
    assert rel(J, jit(jax.jacfwd(en.closure))(x, p, g)) < 1e-12
    # the custom JVP (what Newton's Jacobian in the polish uses), in x, lam and all
    # three parameters, against autodiff of the plain functions
    def pack(f):
        def F(y):
            q = RingParameters(y[-3], y[-2], y[-1])
            a, b = f(y[:2 * num_cells], y[2 * num_cells:2 * num_cells + 6], q, g)
            return jnp.concatenate([a, b])
        return F

    y = jnp.concatenate([x, lam, jnp.array([K, B0, 0.3])])
    A = jit(jax.jacfwd(pack(ld.lagrangian_gradient_and_closure)))(y)
    A0 = jit(jax.jacfwd(pack(ld._plain)))(y)
    assert rel(A, A0) < 1e-12
    # as in the polish: Kr_bar and beta0 fixed (their tangents are symbolic zeros, which
    # the rule skips), beta_n moving
    def polish_like(f):
        return lambda y: jnp.concatenate(f(y[:2 * num_cells], y[2 * num_cells:-1], p.replace(beta_n=y[-1]), g))

    y = jnp.concatenate([x, lam, jnp.array([0.3])])
    B = jit(jax.jacfwd(polish_like(ld.lagrangian_gradient_and_closure)))(y)
    assert rel(B, jit(jax.jacfwd(polish_like(ld._plain)))(y)) < 1e-12


def test_closure_detects_an_open_ring():
    """A uniform beta other than beta0 gives Omega_II != 1: the frame turns by
    2 pi Omega_II != 2 pi and the ring does not close (constraints of order the gap)."""
    p = RingParameters(K, B0, 0.3)
    g = en.EnergyGrid(32)
    x = en.circle_unknowns(p, g).at[:32].add(0.05)
    assert float(jnp.max(jnp.abs(en.closure(x, p, g)))) > 1e-2


def test_circle_spectrum_through_the_points_program_equals_the_chain_hessian_route():
    """`circle_spectrum` runs the points' polish program without a step (`frozen`), the
    Hessian from the KKT system's `jax.jacfwd`; the other route is `second_variation` of
    the circle with its own Hessian from the chain structure (`lagrangian_derivatives`,
    an independent derivative).  The same counts, and the lowest eigenvalues equal to
    1e-11 of the largest (round-off of two Hessians of a 64 x 64 system; measured 3e-13
    at N = 32 and 128), on both sides of both thresholds and on the triply covered circle."""
    g = en.EnergyGrid(32)
    chain = jax.jit(lambda p, c: (lambda sv: (sv.num_unstable, sv.eigenvalues[:6]))(
        kkt.second_variation(en.circle_unknowns(p, g, c), p, g)))
    for covering, betas in ((1, (0.1, RIDGE, 0.3, B0, CTL, 0.7)), (3, (1.25, 1.3))):
        for b in betas:
            p = RingParameters(K, B0, b)
            n_ref, ev_ref = chain(p, jnp.asarray(float(covering)))
            n, ev = eq.circle_spectrum(p, g, 6, covering)
            assert n == int(n_ref), (covering, b)
            np.testing.assert_allclose(ev, np.asarray(ev_ref), rtol=0, atol=1e-11 * np.max(np.abs(ev_ref)))
    with pytest.raises(ValueError, match="covering"):
        eq.circle_spectrum(RingParameters(K, B0, 0.3), g, 6, covering=0)


def test_circle_stability_changes_at_the_closed_form_thresholds_with_rate_h2(capsys):
    """The discrete circle is stable on an interval of beta_n found from its lowest
    eigenvalue alone; its ends converge to the closed forms (eq:RidgeModeCriterion,
    eq:centerlineModeCriterion, n = 2) like h^2: the error ratio between N = 32 and 64
    must be 4 within 10% (measured 4.07 and 4.02; docs/stability.md), and the errors
    below 3e-4 at N = 32 (measured 2.4e-4, 1.5e-4).  Just inside the interval there are
    0 unstable directions, just outside 2 (the O(2) pair cos 2s, sin 2s)."""
    errs = []
    for N in (32, 64):
        g = en.EnergyGrid(N)
        lo, hi = eq.circle_stable_interval(K, B0, g)
        errs.append((lo - RIDGE, hi - CTL))
        for b, want in ((lo + 2e-4, 0), (lo - 2e-4, 2), (hi - 2e-4, 0), (hi + 2e-4, 2)):
            assert eq.circle_spectrum(RingParameters(K, B0, b), g, 1)[0] == want, (N, b)
    errs = np.abs(np.asarray(errs))
    with capsys.disabled():
        print(f"\ncircle threshold errors (ridge, centerline) N=32: {errs[0]}, N=64: {errs[1]}")
    assert np.all(errs[0] < 3e-4)
    ratio = errs[0] / errs[1]
    assert np.all(np.abs(ratio - 4.0) < 0.4), ratio


def test_circle_stable_interval_evaluates_each_beta_n_once(monkeypatch):
    """The interval's search asks for the lowest eigenvalue at the start, the scan's
    points and Brent's iterates; Brent's method asks again for its bracket's ends, which
    the scan has evaluated: each `beta_n` is evaluated once, and the interval is the one
    found with every evaluation made (the same floats: the same Brent iterates)."""
    g = en.EnergyGrid(32)
    calls = []
    spectrum = eq.circle_spectrum

    def counted(params, grid, k=6, covering=1):
        calls.append(float(params.beta_n))
        return spectrum(params, grid, k, covering)

    monkeypatch.setattr(eq, "circle_spectrum", counted)
    lo, hi = eq.circle_stable_interval(K, B0, g)
    assert len(calls) == len(set(calls)) and len(calls) > 10, calls
    # the same search without the memo: Brent on the scan's brackets from scratch
    low = lambda b: spectrum(RingParameters(K, B0, b), g, 6)[1][0]

    def bracket(sign):  # the function's scan: steps of 0.05 added one after the other
        a = B0
        while low(a + sign * 0.05) >= 0:
            a = a + sign * 0.05
        return min(a, a + sign * 0.05), max(a, a + sign * 0.05)

    assert lo == brentq(low, *bracket(-1.0), xtol=1e-12) and hi == brentq(low, *bracket(1.0), xtol=1e-12)


def test_triply_covered_circle_changes_stability_at_its_closed_form_threshold():
    """The triply covered circle (beta = arccos(kappa_g / 3), Omega_II = 3) is an
    equilibrium for every beta_n.  It is the circle of sec. 5 with radius 1/3: Kr_bar / 9,
    beta0' = arccos(kappa_g / 3), and wavenumbers m / 3 (m waves over the three turns).
    Its discrete stability threshold below beta0' must converge to
    eq:centerlineModeCriterion at n = 2/3 (1.2691803336: where the centerline branch
    n = 2 of the default scene reaches its largest beta_n, docs/stability.md) like h^2:
    errors below 2e-3 at N = 32 (measured 1.40e-3, 3.47e-4 at N = 64, 8.66e-5 at 128),
    ratio 4 within 10%; 2 unstable directions just below it, 0 just above."""
    from scipy.optimize import brentq

    b3 = float(np.arccos(np.cos(B0) / 3.0))
    _, c23, _ = jax.jit(analysis.threshold_map)(K / 9.0, b3, 2.0 / 3.0)  # n = 2/3: traced, not checked
    errs = []
    for N in (32, 64):
        g = en.EnergyGrid(N)
        low = lambda b: eq.circle_spectrum(RingParameters(K, B0, b), g, 1, covering=3)[1][0]
        root = brentq(low, 1.25, 1.3, xtol=1e-12)
        errs.append(abs(root - float(c23)))
        assert eq.circle_spectrum(RingParameters(K, B0, root - 1e-3), g, 1, covering=3)[0] == 2
        assert eq.circle_spectrum(RingParameters(K, B0, root + 1e-3), g, 1, covering=3)[0] == 0
    assert errs[0] < 2e-3
    assert abs(errs[0] / errs[1] - 4.0) < 0.4, errs


@pytest.mark.slow  # ~20 s on 2 cores
def test_discrete_ridge_branch_index_changes_at_its_branch_point_and_its_fold():
    """The ridge branch n = 2 of the discrete problem alone (beta_n free, amplitude
    fixed), N = 64.  (1) Branch point: extrapolated to zero amplitude (quadratic fit of
    beta_n in a, a <= 1.5e-3, extrapolation error ~a^3 terms ~1e-7), beta_n equals the
    discrete circle's stability threshold found from the circle's eigenvalue alone (an
    independent route on the same grid) to 1e-5.  (2) Fold: on every point, 1 unstable
    direction exactly where beta_n still grows with the amplitude (dbeta_n/da > 0, between
    the subcritical bifurcation and the fold), 0 where it decreases (after the fold): the
    index changes where the discrete branch turns, and nowhere else."""
    g = en.EnergyGrid(64)
    lo, _ = eq.circle_stable_interval(K, B0, g)
    amps = [5e-4, 1e-3, 1.5e-3, 0.01, 0.03, 0.05, 0.07, 0.09, 0.12, 0.2]
    bn, rows = eq.discrete_ridge_branch(RingParameters(K, B0, lo), g, amps)
    assert len(rows) == len(amps)
    a = np.array([float(r.amplitude) for r in rows])
    assert np.allclose(a, amps, rtol=1e-8)
    beta_c = np.polyfit(a[:3], bn[:3], 2)[-1]
    assert abs(beta_c - lo) < 1e-5, (beta_c, lo)
    nu = np.array([int(r.num_unstable) for r in rows])
    slope = np.array([float(r.dbeta_n_da) for r in rows])
    assert np.all(np.array([bool(r.polished) for r in rows]))
    assert np.all((nu == 1) == (slope > 0)) and np.all((nu == 0) == (slope < 0)), (nu, slope)
    assert nu[0] == 1 and nu[-1] == 0  # both sides of the fold are sampled


def test_bad_input_raises():
    with pytest.raises(ValueError, match="num_cells"):
        en.EnergyGrid(4)
    g = en.EnergyGrid(16)
    p = RingParameters(K, B0, 0.3)
    with pytest.raises(ValueError, match="x0"):
        eq.point_stability(np.zeros(10), p, g)
    with pytest.raises(ValueError, match="mode"):
        eq.point_stability(np.zeros(32), p, g, mode="nope")
    with pytest.raises(ValueError, match="s must be"):
        eq.sample_state(np.linspace(0, 1, 8), np.zeros((8, 17)), g)


def test_plot_diagram_draws_unstable_parts_dashed():
    """A toy branch unstable on its first 3 points and stable on the last 3: in each
    panel one dashed run (points 0..3, up to the first stable point) and one solid run
    (points 3..5); the circle dashed outside its stable interval, solid inside.  Without
    `stability` the old call draws the branch in one solid line."""
    from bistrip_jax.plotting import close_figure
    from bistrip_jax.plotting._diagram import plot_diagram

    bn = np.array([0.18, 0.185, 0.19, 0.195, 0.19, 0.185])
    b = dict(beta_n=bn, I_r=np.linspace(0.05, 0.5, 6), I_c=np.zeros(6), family="ridge", n=2,
             folds=[0.1956], bifurcation=0.1775)
    stable = np.array([False, False, False, True, True, True])
    fig = plot_diagram({"ridge_n2": b}, [(0.1775, "ridge", 2)], (0.1, 0.6),
                       stability={"ridge_n2": stable, "circle": (0.1775, 0.5484)})
    lines = [ln for ln in fig.axes[0].lines if len(ln.get_xdata()) > 1]
    orange = [ln for ln in lines if ln.get_color() == "tab:orange"]
    dashed = [ln for ln in orange if ln.get_linestyle() == "--"]
    solid = [ln for ln in orange if ln.get_linestyle() == "-"]
    assert len(dashed) == 1 and np.allclose(dashed[0].get_xdata(), bn[:4])
    assert len(solid) == 1 and np.allclose(solid[0].get_xdata(), bn[3:])
    grey = [ln for ln in lines if ln.get_color() == "0.6"]
    assert sorted(ln.get_linestyle() for ln in grey) == ["-", "--", "--"]
    close_figure(fig)
    fig = plot_diagram({"ridge_n2": b}, [], (0.1, 0.6))
    orange = [ln for ln in fig.axes[0].lines if ln.get_color() == "tab:orange" and len(ln.get_xdata()) > 1]
    assert len(orange) == 1 and orange[0].get_linestyle() == "-"
    close_figure(fig)
    with pytest.raises(ValueError, match="stability"):
        plot_diagram({"ridge_n2": b}, [], (0.1, 0.6), stability={"ridge_n2": stable[:2]})


@pytest.mark.slow
def test_ridge_branch_of_the_shooting_solver_changes_stability_at_its_fold(capsys):
    """Ridge branch n = 2 of the default scene from the shooting solver (32 x 8, as the
    diagram job), each point sampled on the energy grid (N = 256) and polished.

    * Consistency of the two discretisations: the KKT residual of the sampled shooting
      states falls like h^2 (N = 128 -> 256: ratio 4 within 25% on the points near the
      circle, where the shooting error is negligible).
    * Index: 1 unstable direction on the points before the fold (the subcritical part,
      from the bifurcation), 0 after it.  Points polished at their own beta_n count as
      measured.  A point so close to the fold that the grid's fold (shifted by O(h^2):
      measured 1.5e-4 at N = 256) lies on the other side of it is polished at fixed
      amplitude instead; there the index must agree with the side of the discrete fold it
      lies on (1 iff dbeta_n/da > 0), and its distance to the shooting fold must be within
      twice the grid's own shift of beta_n.
    """
    from bistrip_jax.scenes import _ring as ring
    from bistrip_jax.solvers import Shooting

    sh = Shooting(num_segments=32, steps_per_segment=8)
    p = RingParameters(K, B0, B0)
    bp = next(b for b in ring.circle_bifurcations(p, sh, (0.0, 0.4), ns=(2,)) if b.family == "ridge")
    br = ring.follow_branch(bp, p, sh, ring.default_algorithm(sh, detection=dict(branch_points=False), max_points=12))
    assert br.folds, br.end_reason
    fold = br.folds[0]
    i_fold = int(np.argmax(br.beta_n))  # last point before the turn
    bs = eq.branch_stability(br.u, br.beta_n, p, sh, en.EnergyGrid(256), k=3)
    coarse = eq.branch_stability(br.u[:3], br.beta_n[:3], p, sh, en.EnergyGrid(128), k=1)
    with capsys.disabled():
        print(f"\nfold {fold}; beta_n {bs.beta_n}\nunstable {bs.num_unstable}\nlowest {bs.eigenvalues[:, 0]}"
              f"\nkkt sampled {bs.kkt_sampled}\nfixed amplitude {bs.fixed_amplitude} shift {bs.beta_n_shift}")
    assert np.all(bs.polished)
    ratio = coarse.kkt_sampled / bs.kkt_sampled[:3]
    assert np.all(np.abs(ratio - 4.0) < 1.0), ratio
    idx = np.arange(len(bs.beta_n))
    plain = ~bs.fixed_amplitude
    assert np.all(bs.num_unstable[plain & (idx <= i_fold)] == 1)
    assert np.all(bs.num_unstable[plain & (idx > i_fold)] == 0)
    amp = bs.fixed_amplitude
    assert np.all((bs.num_unstable[amp] == 1) == (bs.dbeta_n_da[amp] > 0))
    assert np.all(np.abs(bs.beta_n[amp] - fold) <= 2.0 * np.abs(bs.beta_n_shift[amp]))
    assert np.sum(plain & (idx <= i_fold)) >= 3 and np.sum(plain & (idx > i_fold)) >= 1
    # the batched path (chunks of 4 under vmap, auto fallback as a second batched pass)
    # against point_stability one point at a time, on the points around the fold
    near = [i for i in (i_fold - 1, i_fold, i_fold + 1) if 0 <= i < len(bs.beta_n)]
    g = en.EnergyGrid(256)
    x0s = np.stack([eq.sample_state(*solution_states(br.u[i], br.beta_n[i], p, sh), g) for i in near])
    batched = eq.branch_points_stability(x0s, p, br.beta_n[near], g, 3, chunk_size=4)
    loop = _stack([eq.point_stability(x, p.replace(beta_n=float(br.beta_n[i])), g, 3) for x, i in zip(x0s, near)])
    _assert_same_as_loop(batched, loop)
    np.testing.assert_array_equal(batched.num_unstable, bs.num_unstable[near])


def _stack(rows):
    return eq.PointStability(*(np.stack(c) for c in zip(*rows)))


def _assert_same_as_loop(batched, loop):
    """Batched (vmap) and one-point results: the same floating-point program up to the
    batching of its dots and solves, so round-off only.  Counts and flags identical; the
    polished states to 1e-10 (measured ~1e-14); the eigenvalues to 1e-12 of the largest
    |eigenvalue| `scale = |threshold| / UNSTABLE_RTOL` (Weyl: a change of the matrix by
    round-off, ~1e-15 of its norm, moves each eigenvalue by at most as much; a relative
    bound per eigenvalue would not hold for the small ones nor inside near-degenerate
    pairs: measured 1e-10 relative on a pair split by 1e-6, 4e-15 of the scale)."""
    for f in ("num_unstable", "polished", "fixed_amplitude", "shift_removed"):
        np.testing.assert_array_equal(getattr(batched, f), getattr(loop, f), err_msg=f)
    scale = np.abs(loop.threshold) / kkt.UNSTABLE_RTOL
    # a failed polish (e.g. the exact circle at fixed amplitude: a = 0 is degenerate) gives
    # NaN in both routes alike
    np.testing.assert_array_equal(np.isnan(batched.eigenvalues), np.isnan(loop.eigenvalues))
    ok = np.isfinite(loop.eigenvalues)
    diff = np.abs(batched.eigenvalues - loop.eigenvalues)
    assert np.all(diff[ok] <= 1e-12 * np.broadcast_to(scale[:, None], diff.shape)[ok]), diff
    np.testing.assert_allclose(batched.threshold, loop.threshold, rtol=1e-10, atol=0)
    np.testing.assert_allclose(batched.x, loop.x, rtol=0, atol=1e-10)


@pytest.mark.slow  # four compilations: 45-100 s on the shared 2-core CPU
def test_batched_points_equal_one_at_a_time_in_every_mode():
    """`branch_points_stability` (chunks of 3, the last one padded: `lax.map` on CPU, where
    batched LAPACK kernels deadlocked, `vmap` elsewhere) gives
    the results of `point_stability` point by point, in each mode.  States: the circle
    plus a cos 2s perturbation (amplitudes 0, 1e-3, 3e-2, 0.1) at beta_n on both sides of
    the discrete threshold, N = 16 (cheap to compile)."""
    g = en.EnergyGrid(16)
    lo, _ = eq.circle_stable_interval(K, B0, g)
    bns = np.array([lo - 0.02, lo - 1e-3, lo + 1e-3, lo + 0.02])
    circle = np.asarray(en.circle_unknowns(RingParameters(K, B0, lo), g))
    x0s = np.stack([circle + np.concatenate([e * np.cos(2 * g.nodes), np.zeros(16)])
                    for e in (0.0, 1e-3, 3e-2, 0.1)])
    p = RingParameters(K, B0, B0)
    for mode in ("beta_n", "amplitude"):
        loop = _stack([eq.point_stability(x, p.replace(beta_n=float(b)), g, 3, mode) for x, b in zip(x0s, bns)])
        batched = eq.branch_points_stability(x0s, p, bns, g, 3, mode, chunk_size=3)
        assert batched.eigenvalues.shape == (4, 3)
        _assert_same_as_loop(batched, loop)
        assert np.any(loop.polished)
    with pytest.raises(ValueError, match="chunk_size"):
        eq.branch_points_stability(x0s, p, bns, g, 3, chunk_size=0)
    with pytest.raises(ValueError, match="x0s"):
        eq.branch_points_stability(x0s[:, :5], p, bns, g, 3)


@pytest.mark.parametrize("K", [512, 64, 63])
def test_interpolation_matrix_is_the_sum_over_the_frequencies(K):
    """The closed-form periodic sinc equals the sum over the `K` frequencies (Nyquist as a
    cosine) to round-off of that sum (~K * 1e-16), is exact at the samples, and reproduces
    a trigonometric polynomial of degree < K/2 at arbitrary points."""
    L = 2 * np.pi
    t = np.concatenate([en.EnergyGrid(128).nodes, en.EnergyGrid(128).midpoints, [0.0, L * 3 / K]])
    d = t[:, None] - np.arange(K)[None, :] * (L / K)
    W = np.zeros_like(d)
    for k in np.fft.fftfreq(K, d=1.0 / K):
        W += np.cos(k * d)
    W /= K
    A = eq.interpolation_matrix(K, t)
    assert np.max(np.abs(A - W)) < 50 * K * 2.2e-16
    np.testing.assert_allclose(eq.interpolation_matrix(K, np.arange(K) * (L / K)), np.eye(K), atol=1e-13)
    f = lambda s: 0.3 + np.cos(3 * s) - 0.2 * np.sin((K // 2 - 1) * s)
    np.testing.assert_allclose(A @ f(np.arange(K) * (L / K)), f(t), atol=1e-12)
