"""The base of the package's one result family: the outcomes of the solvers.

Each layer extends it with its own members, as diffrax's `RESULTS` extends optimistix's:
`solvers.RESULTS` <- `continuation.RESULTS` (why a branch stopped) <- `maps.RESULTS`
(the status of a map point).  An item of a parent layer becomes one of a child layer by
`Child.promote(item)`; items of two layers do not compare without it.
"""

import equinox as eqx


class RESULTS(eqx.Enumeration):
    """Solver outcomes, one message per failure (`successful` has none)."""

    successful = ""
    max_steps_reached = "Newton did not converge within max_steps iterations."
    not_converged = (
        "No solution found: the solver did not converge (Newton stopped with its residual above "
        "the tolerance, or a map's root finder ran out of max_steps).")
    singular_jacobian = "The shooting Jacobian is singular (a bifurcation point, or a degenerate guess)."
    beta_reached_zero = "beta reached 0 somewhere along the ring: the edge of the model's domain (sec. 4.2)."
    nonfinite = (
        "Non-finite values (inf/NaN) in the solution (for a branch: in the residual or the "
        "tangent at its start point).")
    unfolding_nonzero = (
        "Newton converged, but the unfolding unknown |mu| is above mu_tol: a solution of the "
        "relaxed problem, not of the ring's BVP (refine the shooting, or change the family).")
