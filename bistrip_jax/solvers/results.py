"""One enumeration of solver outcomes, one message per failure."""

import equinox as eqx


class RESULTS(eqx.Enumeration):
    successful = ""
    max_steps_reached = "Newton did not converge within max_steps iterations."
    not_converged = "Newton stopped, but the residual is above the tolerance: no solution found."
    singular_jacobian = "The shooting Jacobian is singular (a bifurcation point, or a degenerate guess)."
    beta_reached_zero = "beta reached 0 somewhere along the ring: the edge of the model's domain (sec. 4.2)."
    nonfinite = "Non-finite values (inf/NaN) in the solution."
    unfolding_nonzero = (
        "Newton converged, but the unfolding unknown |mu| is above mu_tol: a solution of the "
        "relaxed problem, not of the ring's BVP (refine the shooting, or change the family).")
