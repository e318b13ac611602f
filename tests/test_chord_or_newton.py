"""`solvers.ChordOrNewton` and `chord_then_newton`: the chord method and Newton's in one
solver, told apart by a traced flag, ending with the residual and Jacobian at the root.

Each mode is checked against optimistix's own solver of that name on the same system (an
independent implementation: `optimistix.Chord`, `optimistix.Newton`, the same Cauchy
termination), iterate by iterate; the residual and Jacobian at the root against the
closed-form derivative; the fallback by a root the caller refuses; and the point of the
solver, the program's size, by counting the residual's operations in it.
"""

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

from bistrip_jax.solvers._chord_or_newton import ChordOrNewton, chord_then_newton

A = np.array([[4.0, 1.0, 0.0, 0.5], [1.0, 3.0, 1.0, 0.0], [0.0, 1.0, 2.0, 0.3], [0.2, 0.0, 0.4, 3.5]])
B = np.array([1.0, 2.0, 3.0, -1.0])


def system(y, args):
    """A mildly nonlinear 4 x 4 system (regular root near `A^{-1} b`); `args` scales the
    nonlinearity."""
    return jnp.asarray(A) @ y + args * jnp.sin(y) ** 3 + 0.2 * y**2 - jnp.asarray(B)


def jacobian(y, args):
    """The closed-form `d system / dy`."""
    y = np.asarray(y)
    return A + np.diag(3 * args * np.sin(y) ** 2 * np.cos(y) + 0.4 * y)


@pytest.mark.parametrize("newton, reference", [(False, optx.Chord), (True, optx.Newton)])
def test_each_mode_iterates_as_optimistix_does(newton, reference):
    # Same method, same first matrix (the Jacobian at y0, materialised and LU-factorised),
    # same termination: the iterates agree to round-off step by step (condition ~5: 1e-13
    # is a wide margin over ~1e-16 a step) and the converged solves take the same steps.
    y0, ours = jnp.zeros(4), ChordOrNewton(rtol=1e-30, atol=1e-30)
    theirs = reference(rtol=1e-30, atol=1e-30)
    for k in range(1, 6):
        a = optx.root_find(system, ours, y0, 0.3, options=dict(newton=jnp.asarray(newton)), max_steps=k, throw=False)
        b = optx.root_find(system, theirs, y0, 0.3, max_steps=k, throw=False)
        np.testing.assert_allclose(np.asarray(a.value), np.asarray(b.value), rtol=0, atol=1e-13)
    a = optx.root_find(system, ChordOrNewton(rtol=1e-11, atol=1e-11), y0, 0.3,
                       options=dict(newton=jnp.asarray(newton)), max_steps=60)
    b = optx.root_find(system, reference(rtol=1e-11, atol=1e-11), y0, 0.3, max_steps=60)
    # the same steps, then the one evaluation at the root (which does not move it)
    assert int(a.state.step) == int(b.stats["num_steps"]) == int(a.stats["num_steps"]) - 1
    np.testing.assert_array_equal(np.asarray(a.value), np.asarray(b.value))
    assert np.max(np.abs(np.asarray(system(a.value, 0.3)))) < 1e-11
    # the residual and Jacobian at the root: those of the closed form (round-off of a 4 x 4)
    np.testing.assert_allclose(np.asarray(a.state.f), np.asarray(system(a.value, 0.3)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(a.state.matrix), jacobian(a.value, 0.3), rtol=0, atol=1e-14)
    if newton:  # quadratic convergence: fewer steps than the chord's linear rate needs
        c = optx.root_find(system, optx.Chord(rtol=1e-11, atol=1e-11), y0, 0.3, max_steps=60)
        assert int(a.state.step) < int(c.stats["num_steps"])


def test_the_flag_is_traced_one_compilation_serves_both_modes():
    traces = []

    @jax.jit
    def solve(newton):
        traces.append(1)
        return optx.root_find(system, ChordOrNewton(rtol=1e-11, atol=1e-11), jnp.zeros(4), 0.3,
                              options=dict(newton=newton), max_steps=60).state.step

    chord, newton = int(solve(jnp.asarray(False))), int(solve(jnp.asarray(True)))
    assert len(traces) == 1 and newton < chord


def test_chord_then_newton_falls_back_where_the_chord_root_is_refused():
    y0 = jnp.zeros(4)
    accept_all = lambda y, F: jnp.all(jnp.abs(F) < 1e-9)
    y, F, J, steps, newton = chord_then_newton(system, y0, 0.3, 1e-11, 1e-11, 60, accept_all)
    chord = optx.root_find(system, optx.Chord(rtol=1e-11, atol=1e-11), y0, 0.3, max_steps=60)
    assert not bool(newton) and int(steps) == int(chord.stats["num_steps"])
    np.testing.assert_allclose(np.asarray(y), np.asarray(chord.value), rtol=0, atol=1e-14)
    # the residual and Jacobian returned are those at the root (closed-form derivative)
    np.testing.assert_allclose(np.asarray(F), np.asarray(system(y, 0.3)), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(J), jacobian(y, 0.3), rtol=0, atol=1e-14)
    # refuse every root: the chord's is refused, Newton's is the answer (and is its solve's)
    refuse = lambda y, F: jnp.array(False)
    y, F, J, steps, newton = chord_then_newton(system, y0, 0.3, 1e-11, 1e-11, 60, refuse)
    ref = optx.root_find(system, optx.Newton(rtol=1e-11, atol=1e-11), y0, 0.3, max_steps=60)
    assert bool(newton) and int(steps) == int(ref.stats["num_steps"])
    np.testing.assert_allclose(np.asarray(y), np.asarray(ref.value), rtol=0, atol=1e-14)
    # a chord that cannot converge in its steps (2 steps) is refused by the residual check,
    # which sees the residual at its last iterate; Newton's two steps are the answer
    y, F, J, steps, newton = chord_then_newton(system, y0, 0.3, 1e-11, 1e-11, 2, accept_all)
    assert bool(newton) and int(steps) == 2
    two = optx.root_find(system, optx.Newton(rtol=1e-11, atol=1e-11), y0, 0.3, max_steps=2, throw=False)
    np.testing.assert_allclose(np.asarray(y), np.asarray(two.value), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(F), np.asarray(system(y, 0.3)), rtol=0, atol=1e-15)


def test_the_program_holds_the_residual_once_and_its_jacobian_once():
    # The point of the solver: counted in the lowered program by the residual's only sine.
    # `chord_then_newton`: the residual in the chord's iterates, the residual with its
    # Jacobian in Newton's, the chord's first and the evaluation at the root: 2 sines, 1
    # cosine. optimistix's Chord, then Newton, then the Jacobian at the root: 6 and 3 (each
    # root find, its Jacobian and the check at its root).
    accept = lambda y, F: jnp.all(jnp.abs(F) < 1e-9)
    ours = jax.jit(lambda y0: chord_then_newton(system, y0, 0.3, 1e-11, 1e-11, 60, accept)).lower(jnp.zeros(4))

    def two_solvers(y0):
        a = optx.root_find(system, optx.Chord(rtol=1e-11, atol=1e-11), y0, 0.3, max_steps=60, throw=False)
        b = optx.root_find(system, optx.Newton(rtol=1e-11, atol=1e-11), y0, 0.3, max_steps=60, throw=False)
        ok = accept(a.value, system(a.value, 0.3))
        y = jnp.where(ok, a.value, b.value)
        return y, system(y, 0.3), jax.jacfwd(system)(y, 0.3)

    theirs = jax.jit(two_solvers).lower(jnp.zeros(4))
    count = lambda low, op: low.as_text().count(f"stablehlo.{op}")
    assert (count(ours, "sine"), count(ours, "cosine")) == (2, 1)
    assert count(theirs, "sine") > count(ours, "sine") and count(theirs, "cosine") > count(ours, "cosine")


def test_broyden_mode_iterates_as_the_broyden_root_finder():
    # `secant`: the chord's matrix with Broyden's updates, from a matrix the caller gives
    # (`options["matrix"]`, here the Jacobian at y0): iterate for iterate the package's
    # `continuation.Broyden` from the same y0 (its first matrix the same Jacobian), then the
    # evaluation at the root.
    from bistrip_jax.continuation import Broyden

    y0 = jnp.zeros(4)
    ours = ChordOrNewton(rtol=1e-11, atol=1e-11, max_steps=30, secant=True)
    matrix = jnp.asarray(jacobian(y0, 0.3))
    a = optx.root_find(system, ours, y0, 0.3, options=dict(newton=jnp.array(False), matrix=matrix), max_steps=31)
    b = optx.root_find(system, Broyden(rtol=1e-11, atol=1e-11, history=30), y0, 0.3, max_steps=30)
    assert int(a.state.step) == int(b.stats["num_steps"])
    np.testing.assert_allclose(np.asarray(a.value), np.asarray(b.value), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.asarray(a.state.matrix), jacobian(a.value, 0.3), rtol=0, atol=1e-14)
    # a limit of 2 steps: not converged, reported as such, and no evaluation at the root
    c = optx.root_find(system, ChordOrNewton(rtol=1e-11, atol=1e-11, max_steps=2, secant=True), y0, 0.3,
                       options=dict(newton=jnp.array(False), matrix=matrix), max_steps=3, throw=False)
    assert c.result == optx.RESULTS.nonlinear_max_steps_reached and int(c.state.step) == 2
    assert not bool(c.state.final)
    with pytest.raises(ValueError, match="max_steps"):
        ChordOrNewton(rtol=1e-11, atol=1e-11, secant=True)


def test_frozen_takes_no_step_in_the_same_program():
    # `frozen` (traced, the same compiled program as the solves above): the root is `y0`
    # itself, with no step counted, and the residual and Jacobian returned are those at
    # `y0` (closed-form derivative); `accept` is asked as for a root found: the true root
    # passed as `y0` is accepted, a point that is not a root is refused by both attempts
    # (the caller sees the fallback flag).
    accept = lambda y, F: jnp.all(jnp.abs(F) < 1e-9)
    traces = []

    @jax.jit
    def run(y0, frozen):
        traces.append(1)
        return chord_then_newton(system, y0, 0.3, 1e-11, 1e-11, 60, accept, frozen)

    root = run(jnp.zeros(4), jnp.asarray(False))[0]
    for y0, accepted in ((root, True), (jnp.asarray(np.full(4, 0.1)), False)):
        y, F, J, steps, newton = run(y0, jnp.asarray(True))
        np.testing.assert_array_equal(np.asarray(y), np.asarray(y0))
        assert int(steps) == 0 and bool(newton) is not accepted
        np.testing.assert_allclose(np.asarray(F), np.asarray(system(y0, 0.3)), rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.asarray(J), jacobian(y0, 0.3), rtol=0, atol=1e-14)
    assert len(traces) == 1
