r"""Multiple shooting for the periodic BVP `eq:auto-BVP` (sec. 7).

The ring `[0, L]` is cut into `M` equal segments integrated in parallel (`vmap`) with
diffrax.  Single shooting cannot work: the linearised dynamics of the circle has exponents
of about $\pm\sqrt{\overline{K}_r}$ (12.4 for the default scene), so one segment must stay
a few $1/\sqrt{\overline{K}_r}$ long (``DESIGN.md``).

**Unknowns** `z`: the 8 free components of $\mathcal{X}(0)$ ($N$, $\beta$, $\beta'$,
$\Omega_{III}$, $\Lambda_\pm$; the other 9 are fixed by the normalisation
$R(0) = 0$, $D_{III}(0) = e_x$, $D_{II}(0) = e_y$ of `eq:auto-bcs`), the 17 components of
each interior node, and the unfolding unknown $\mu$: `8 + 17 (M - 1) + 1`.

**Residual**: continuity at the `M - 1` interior nodes; the 8 periodicity conditions of
`eq:auto-bcs` ($R$, $\beta$, $\beta'$, $(D_{III})_y$, $(D_{III})_z$, $(D_{II})_z$), one of
which is relaxed to `= mu` ($\beta(L) - \beta(0)$ for the ridge family,
$(D_{II})_z(L) - (D_{II})_z(0)$ for the centerline family); and the phase condition
$\beta'(0) + \Omega_{III}(0) = 0$, which removes the shift symmetry along $s$ of this
autonomous problem.  On a true solution $\mu = 0$: a built-in check.

**Jacobian**: the flow of the segments is a `jax.custom_jvp` whose rule computes the 17 x
(17 + p) transition matrix of each segment once (:meth:`Shooting.integrate_with_jacobian`:
the variational equations on the same explicit Runge-Kutta steps, or `jax.jacfwd` through
diffrax with `adjoint=ForwardMode()` for adaptive or implicit solvers), so the shooting
Jacobian costs `17 + p` tangent integrations per segment instead of one per unknown.
"""

from typing import Literal

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._arrays import to_device
from ..base_state._params import RING_LENGTH, RingParameters
from ..base_state._ring import circular_state
from ..model import state as st
from ._rhs import phi_unchecked

Family = Literal["ridge", "centerline", "none"]

#: free components of X(0): N, beta, beta', Omega_III, Lambda_+, Lambda_-
FREE0 = np.arange(st.N.start, st.STATE_SIZE)
_FIXED0 = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0])  # st.FRAME (R, D_III, D_II) at s=0


#: tolerance of the stage equations of implicit solvers (e.g. Kvaerno5) on fixed steps.
#: Measured on one segment (h = 2 pi / 32) of the default scene off the circle: with 64
#: Kvaerno5 steps, 1e-12 makes diffrax's VeryChord report divergence (NaN), 1e-10 and 1e-8
#: agree with Dopri8 (rtol 1e-13) to 9e-14; with 8 steps every tolerance tried diverges
#: (tests/test_solvers.py).
IMPLICIT_STAGE_TOL = 1e-8


def default_num_segments(Kr_bar: float) -> int:
    """Segment count for a stiffness: segments of at most ~2.5/sqrt(Kr_bar) (transition
    matrices grow by at most ~e^2.5 per segment), rounded up to a power of two >= 16 so
    that nearby `Kr_bar` values share one compiled solve."""
    need = RING_LENGTH * np.sqrt(max(float(Kr_bar), 1.0)) / 2.5
    return int(max(16, 2 ** int(np.ceil(np.log2(need)))))


#: the most shooting unknowns for which the dense Newton Jacobian is formed (float64:
#: 20000^2 x 8 bytes = 3.2 GB, and its LU ~3e12 flops)
MAX_DENSE_UNKNOWNS = 20_000


def check_dense_size(shooting: "Shooting") -> None:
    """Refuse, before any compilation, a discretisation whose dense Jacobian would not fit.

    **Raises:** `ValueError` naming the segment count, the unknowns, the memory, and the
    routes that need no BVP.
    """
    n = shooting.num_unknowns
    if n > MAX_DENSE_UNKNOWNS:
        raise ValueError(
            f"{shooting.num_segments} shooting segments give {n} unknowns: the dense Newton "
            f"Jacobian would take {n * n * 8 / 1e9:.1f} GB (limit: {MAX_DENSE_UNKNOWNS} unknowns, "
            f"about {(MAX_DENSE_UNKNOWNS - 9) // 17 + 1} segments). Stiff ridges need segments of "
            "at most ~2.5/sqrt(Kr_bar) (default_num_segments), so the dense route is out of reach above "
            "Kr_bar ~ 1e5; solve_ring with NewtonOptions(linear_solver='block' or 'auto') solves "
            "with the structured QR (solvers.block_linear) at any size; the thresholds at any Kr_bar "
            "come from analysis.ridge_threshold / centerline_threshold, stability.numeric_thresholds "
            "and solvers.circle_singular_point."
        )


class Shooting(eqx.Module):
    """Multiple-shooting discretisation: the accuracy knobs (all static but `pieces`:
    changing them recompiles, changing parameter values or `pieces` does not).

    **Arguments:**

    - `num_segments`: number of shooting segments `M` (see :func:`default_num_segments`).
    - `steps_per_segment`: fixed steps per segment when `rtol is None` (default): a fixed
      grid keeps the residual smooth in the unknowns and its Jacobian exact.
    - `solver`: a diffrax solver: `Tsit5()` (default), `Dopri8()`, `Kvaerno5()`, ...
    - `rtol`, `atol`: if given, adaptive steps with a PID controller instead.
    - `max_steps`: diffrax step limit per segment (adaptive mode).
    - `pieces`: each segment is integrated as this many equal pieces one after the other,
      each with `steps_per_segment` steps (so `pieces * steps_per_segment` steps a
      segment).  The one knob that is *traced*, not static: discretisations that differ
      only in `pieces` share every compiled program (the diagram's refined discretisation
      is its coarse one with more pieces, ``docs/numerics.md``).
    - `lengths`: `None` (default: `M` equal segments of length `L / M`) or the segment
      lengths `(M,)` in units of `L / M` (positive, summing to `M`): a non-uniform mesh
      (:mod:`solvers.mesh`).  Traced like `pieces`: meshes of one segment count share every
      compiled program.  Segment `k` runs from `s_k` (:func:`segment_starts`) over
      `lengths[k] L / M` on the same number of steps as a uniform one (time rescaled, as
      for `pieces`).
    """

    num_segments: int = eqx.field(static=True, default=32)
    steps_per_segment: int = eqx.field(static=True, default=8)
    solver: diffrax.AbstractSolver = eqx.field(static=True, default_factory=diffrax.Tsit5)
    rtol: float | None = eqx.field(static=True, default=None)
    atol: float | None = eqx.field(static=True, default=None)
    max_steps: int = eqx.field(static=True, default=4096)
    pieces: jax.Array = eqx.field(default=1, converter=to_device)
    lengths: jax.Array | None = eqx.field(default=None, converter=lambda x: None if x is None else to_device(x, float))

    def __check_init__(self):
        if not isinstance(self.pieces, jax.core.Tracer) and not (
                self.pieces.shape == () and jnp.issubdtype(self.pieces.dtype, jnp.integer) and int(self.pieces) >= 1):
            raise ValueError(f"pieces must be an integer >= 1, got {self.pieces!r}.")
        if not (isinstance(self.num_segments, int) and self.num_segments >= 2):
            raise ValueError(f"num_segments must be an integer >= 2, got {self.num_segments!r}.")
        if not (isinstance(self.steps_per_segment, int) and self.steps_per_segment >= 1):
            raise ValueError(f"steps_per_segment must be an integer >= 1, got {self.steps_per_segment!r}.")
        if (self.rtol is None) != (self.atol is None):
            raise ValueError("give both rtol and atol (adaptive steps) or neither (fixed steps).")
        for name in ("rtol", "atol"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}.")
        if self.lengths is not None and not isinstance(self.lengths, jax.core.Tracer):
            ell = np.asarray(self.lengths)
            if ell.shape != (self.num_segments,) or not np.all(np.isfinite(ell) & (ell > 0)) or not (
                    abs(float(ell.sum()) - self.num_segments) <= 1e-9 * self.num_segments):
                raise ValueError(f"lengths must be {self.num_segments} finite values > 0 summing to "
                                 f"num_segments = {self.num_segments} (units of L / M), got shape {ell.shape}, "
                                 f"min {ell.min() if ell.size else None}, sum {ell.sum()}.")

    def __hash__(self):  # `pieces` is an array: hash its value (functools caches key on this;
        # None in the static part of `equinox.partition`)
        pieces = None if self.pieces is None else int(self.pieces)
        lengths = None if self.lengths is None else np.asarray(self.lengths).tobytes()
        return hash((self.num_segments, self.steps_per_segment, self.solver, self.rtol, self.atol,
                     self.max_steps, pieces, lengths))

    @property
    def segment_length(self) -> float:
        return RING_LENGTH / self.num_segments

    @property
    def steps_total(self) -> int:
        """Steps per segment, all pieces together (host value)."""
        return self.steps_per_segment * int(self.pieces)

    def _piecewise(self, advance, Y0, length=None):
        """`advance(Y, rate)` applied `pieces` times from `Y0`: `advance` integrates
        `dY/dtau = rate f(Y)` over `tau` in `[0, h]`, and `rate = length / pieces` makes that
        one piece of length `length h / pieces` in `s` (a loop with a traced trip count: one
        program for every `pieces`; time rescaled rather than a traced end time, whose check
        diffrax makes with a host callback, which neither `jax.export` nor the persistent
        cache takes).  `length` `None`: 1 (the uniform segment, no product taken)."""
        rate = 1.0 / self.pieces.astype(float)
        if length is not None:
            rate = length * rate
        return jax.lax.fori_loop(0, self.pieces, lambda _, Y: advance(Y, rate), Y0)

    @property
    def num_unknowns(self) -> int:
        return ShootingUnknowns.size(self.num_segments)

    def unpack(self, z, params: RingParameters) -> "ShootingUnknowns":
        """The named unknowns of `z` at `params` (:class:`ShootingUnknowns`, in the units of
        :func:`state_scale`)."""
        return ShootingUnknowns.unpack(z, self.num_segments, state_scale(params))

    def pack(self, nodes, params: RingParameters, mu=0.0) -> jax.Array:
        """The unknown vector `z` of the segment starts `nodes` `(M, 17)` and `mu` at `params`."""
        return ShootingUnknowns(nodes, mu).pack(state_scale(params))

    def integrate_dense(self, X0, args, points: int, length=None):
        """The states at `s = j h / points`, `j = 0 .. points - 1`, of one segment from `X0`
        (`h` its length: `length L / M`, `length` `None` for 1),
        `(points, 17)`: the segment cut into `points` pieces integrated one after the other
        (`lax.scan`), each on `ceil(steps_per_segment / points)` fixed steps (the same steps
        as :meth:`integrate` when `points` divides `steps_per_segment`).  Not diffrax's
        `SaveAt(ts=...)`: its check of traced save times is a host callback, and JAX does not
        write a program with a callback to the persistent compilation cache."""
        piece = self._dense_piece(points)

        def step(X, _):
            return piece.integrate(X, args, length=length), X

        return jax.lax.scan(step, X0, None, length=points)[1]

    def _dense_piece(self, points: int):
        """The discretisation of one of a segment's `points` pieces (:meth:`integrate_dense`)."""
        return Shooting(num_segments=self.num_segments * points,
                        steps_per_segment=-(-self.steps_per_segment // points), solver=self.solver,
                        rtol=self.rtol, atol=self.atol, max_steps=self.max_steps, pieces=self.pieces)

    def integrate_dense_segments(self, nodes, args, points: int, lengths=None):
        """:meth:`integrate_dense` of every segment from `nodes` `(M, 17)`, `(M, points, 17)`,
        as one stacked ODE (:meth:`integrate_segments`; fixed explicit steps only)."""
        piece = self._dense_piece(points)

        def step(X, _):
            return piece.integrate_segments(X, args, lengths), X

        return jnp.swapaxes(jax.lax.scan(step, nodes, None, length=points)[1], 0, 1)

    def integrate(self, X0, args, ts=None, length=None):
        """Integrate one segment `[0, h]` from `X0` (its `pieces` one after the other);
        returns the end state, or, with one piece, the states at `ts` (within `[0, h]`:
        diffrax's interpolation, which a persistent-cache program cannot hold,
        :meth:`integrate_dense`).  `length`: the segment's length in units of `L / M`
        (traced scalar; `None` for 1, :attr:`lengths`); `0` returns `X0` itself.

        **Raises:** `ValueError` for `ts` with `pieces != 1` or with `length`.
        """
        h = self.segment_length
        if self.rtol is None:
            controller, max_steps = diffrax.ConstantStepSize(), self.steps_per_segment + 2
        else:
            controller, max_steps = diffrax.PIDController(rtol=self.rtol, atol=self.atol), self.max_steps
        solver = self.solver
        if self.rtol is None and isinstance(solver, diffrax.AbstractImplicitSolver):
            # fixed steps: the implicit stages' Newton needs tolerances of its own
            solver = eqx.tree_at(lambda s: s.root_finder, solver,
                                 diffrax.VeryChord(rtol=IMPLICIT_STAGE_TOL, atol=IMPLICIT_STAGE_TOL))

        def advance(X, rate, saveat=diffrax.SaveAt(t1=True)):
            term = diffrax.ODETerm(lambda s, X, a: rate * _phi(X, a))
            sol = diffrax.diffeqsolve(
                term, solver, 0.0, h, h / self.steps_per_segment, X, args=args,
                stepsize_controller=controller, saveat=saveat,
                adjoint=diffrax.ForwardMode(), max_steps=max_steps, throw=False,
            )
            ys = sol.ys if ts is not None else sol.ys[-1]
            # a failed integration (step limit, non-finite step) must not look like a result
            return jnp.where(sol.result == diffrax.RESULTS.successful, ys, jnp.nan)

        if ts is not None:
            if isinstance(self.pieces, jax.core.Tracer) or int(self.pieces) != 1 or length is not None:
                raise ValueError("integrate(ts=...) needs pieces = 1 (a concrete value) and no length.")
            return advance(X0, 1.0, diffrax.SaveAt(ts=ts))
        return self._piecewise(advance, X0, length)

    @property
    def variational(self) -> bool:
        """Whether :meth:`integrate_with_jacobian` integrates the variational equations
        (explicit Runge-Kutta on fixed steps) rather than differentiating the solve."""
        return self.rtol is None and not isinstance(self.solver, diffrax.AbstractImplicitSolver)

    def integrate_with_jacobian(self, X0, args, length=None):
        r"""End state of one segment and its Jacobian `17 x (17 + p)` with respect to `X0`
        and the flattened `args` (`jax.flatten_util.ravel_pytree` order); `length` as for
        :meth:`integrate` (not differentiated).

        Explicit Runge-Kutta on fixed steps: the solver integrates the state together with
        its variational equations $S' = \partial_X\Phi\,S + [0\ |\ \partial_\theta\Phi]$,
        $S(0) = [I\ |\ 0]$, the same steps and stages for both.  For a Runge-Kutta method this
        *is* the derivative of the discrete flow (linearising the stages commutes with the
        scheme), so it equals `jax.jacfwd` through the solve to round-off (tests), and it
        traces in a fraction of the time (one solve of a larger state instead of the
        forward-mode batching of the solver's internals).  Otherwise (adaptive steps, implicit
        stages): `jax.jacfwd` through the solve.
        """
        if not self.variational:
            theta, unravel = ravel_pytree(args)
            n = st.STATE_SIZE

            def f(v):
                out = self.integrate(v[:n], unravel(v[n:]), length=length)
                return out, out

            J, end = jax.jacfwd(f, has_aux=True)(jnp.concatenate([X0, theta]))
            return end, J

        ends, J = self.integrate_segments(X0[None], args, None if length is None else jnp.reshape(length, (1,)),
                                          jacobian=True)
        return ends[0], J[0]

    def integrate_segments(self, nodes, args, lengths=None, jacobian: bool = False):
        r"""End states `(M, 17)` of all segments from their starts `nodes` `(M, 17)`, and
        with `jacobian` their Jacobians `(M, 17, 17 + p)` (as :meth:`integrate_with_jacobian`);
        `lengths` `(M,)` or `None` as for :meth:`integrate`. Fixed explicit steps only
        (:attr:`variational`).

        The segments are one ODE of the stacked state (the right-hand side mapped over
        them), not `M` solves under `jax.vmap`: on fixed steps each segment takes the same
        steps and stages either way (equal to round-off, tests), and the one solve runs
        faster (one continuation step ~15 % on 8 steps a segment, ~35 % on 4 pieces of 8,
        ``docs/numerics.md``, *Trace time*).

        **Raises:** `ValueError` for adaptive steps or an implicit solver.
        """
        if not self.variational:
            raise ValueError("integrate_segments needs fixed steps of an explicit solver (Shooting.variational).")
        h, M, n = self.segment_length, nodes.shape[0], st.STATE_SIZE

        def rates(rate):  # one time scale per segment, (M,): the piece and its length
            return jnp.broadcast_to(rate, (M,))

        if jacobian:
            theta, _ = ravel_pytree(args)

            def rhs(s, Y, a, rate):
                F, dS = jax.vmap(_variational_rhs, in_axes=(None, 0, None))(s, Y, a)
                r = rates(rate)
                return r[:, None] * F, r[:, None, None] * dS

            Y0 = (nodes, jnp.broadcast_to(jnp.eye(n, n + theta.shape[0], dtype=nodes.dtype), (M, n, n + theta.shape[0])))
        else:
            def rhs(s, X, a, rate):
                return rates(rate)[:, None] * jax.vmap(_phi, in_axes=(0, None))(X, a)

            Y0 = nodes

        def advance(Y, rate):
            sol = diffrax.diffeqsolve(
                diffrax.ODETerm(lambda s, Y, a: rhs(s, Y, a, rate)), self.solver, 0.0, h, h / self.steps_per_segment,
                Y, args=args, stepsize_controller=diffrax.ConstantStepSize(), saveat=diffrax.SaveAt(t1=True),
                adjoint=diffrax.ForwardMode(),  # forward-mode second derivatives (scenes/_ring_folds.py)
                max_steps=self.steps_per_segment + 2, throw=False,
            )
            ok = sol.result == diffrax.RESULTS.successful
            return jax.tree.map(lambda y: jnp.where(ok, y[-1], jnp.nan), sol.ys)

        return self._piecewise(advance, Y0, lengths)


@eqx.filter_jit
def _phi(X, args):
    """`Phi` as one jitted function: each Runge-Kutta stage calls it with the same
    signature, so it is traced once per solve instead of once per stage."""
    return phi_unchecked(X, *args)


@eqx.filter_jit
def _variational_rhs(s, Y, args):
    """`(Phi(X), dS/ds)` of :meth:`Shooting.integrate_with_jacobian` (jitted like :func:`_phi`)."""
    X, S = Y
    theta, unravel = ravel_pytree(args)
    n = X.shape[0]

    def phi(v):  # Phi itself as the auxiliary output: one evaluation for value and Jacobian
        out = phi_unchecked(v[:n], *unravel(v[n:]))
        return out, out

    C, F = jax.jacfwd(phi, has_aux=True)(jnp.concatenate([X, theta]))
    return F, C[:, :n] @ S + jnp.pad(C[:, n:], ((0, 0), (n, 0)))


def ode_args(params: RingParameters):
    """The ODE's arguments `(kappa_g, ridge)` for a ring."""
    return (params.kappa_g, params.ridge)


@eqx.filter_jit
def _ends(shooting, nodes, args):
    """End states of all segments (jitted: one trace per signature, reused wherever a
    residual is traced, e.g. several times inside one continuation step)."""
    if shooting.variational:
        return shooting.integrate_segments(nodes, args, shooting.lengths)
    if shooting.lengths is None:
        return jax.vmap(lambda X: shooting.integrate(X, args))(nodes)
    return jax.vmap(lambda X, ell: shooting.integrate(X, args, length=ell))(nodes, shooting.lengths)


@eqx.filter_jit
def _ends_and_jacobians(shooting, nodes, args):
    """End states and the `17 x (17 + p)` Jacobians of all segments with respect to their
    start state and the flattened `args` (:meth:`Shooting.integrate_with_jacobian`; jitted
    like :func:`_ends`)."""
    if shooting.variational:
        return shooting.integrate_segments(nodes, args, shooting.lengths, jacobian=True)
    if shooting.lengths is None:
        return jax.vmap(lambda X: shooting.integrate_with_jacobian(X, args))(nodes)
    return jax.vmap(lambda X, ell: shooting.integrate_with_jacobian(X, args, length=ell))(nodes, shooting.lengths)


def _flow_primal(static, unravel, nodes, theta, dynamic):
    return _ends(eqx.combine(dynamic, static), nodes, unravel(theta))


# the discretisation's static part is a non-differentiable argument, its traced `pieces`
# an ordinary one (no tangent is used)
_flow = jax.custom_jvp(_flow_primal, nondiff_argnums=(0, 1))


@_flow.defjvp
def _flow_jvp(static, unravel, primals, tangents):
    nodes, theta, dynamic = primals
    d_nodes, d_theta, _ = tangents
    ends, J = _ends_and_jacobians(eqx.combine(dynamic, static), nodes, unravel(theta))
    n = st.STATE_SIZE  # J = [dX_end/dX_0 | dX_end/dtheta]
    d_ends = jnp.einsum("kij,kj->ki", J[:, :, :n], d_nodes) + jnp.einsum("kip,p->ki", J[:, :, n:], d_theta)
    return ends, d_ends


def flow(shooting: Shooting, nodes, args):
    """End states of all segments, `(M, 17)`, from their start states `nodes` `(M, 17)`."""
    theta, unravel = ravel_pytree(args)
    dynamic, static = eqx.partition(shooting, eqx.is_array)
    return _flow(static, unravel, nodes, theta, dynamic)


#: position of `mu` in the unknown vector `z` (the last one)
MU = -1


class ShootingUnknowns(eqx.Module):
    r"""The shooting unknowns with named fields, and their one packing into the vector `z`
    that Newton and the continuation see (module docstring):
    `z = (X_0[FREE0] / scale, X_1 / scale, ..., X_{M-1} / scale, mu)`, of size
    :attr:`Shooting.num_unknowns`.

    **Arguments:**

    - `nodes`: the states at the segment starts, `(M, 17)` (the normalised components
      $R$, $D_{III}$, $D_{II}$ of `nodes[0]`, `model.state.FRAME`, are not unknowns:
      :meth:`pack` drops them and :meth:`unpack` sets them to `R(0) = 0`,
      `D_III(0) = e_x`, `D_II(0) = e_y`).
    - `mu`: the unfolding unknown (scalar; 0 on a true solution; not scaled).

    A continuation point `x = (z, p)` appends the continued parameter:
    :func:`split_point` / :func:`join_point`.
    """

    nodes: jax.Array
    mu: jax.Array

    def pack(self, scale) -> jax.Array:
        """The vector `z` in units of `scale` (:func:`state_scale`)."""
        nodes = jnp.asarray(self.nodes) / scale[None, :]
        return jnp.concatenate([nodes[0, FREE0], nodes[1:].ravel(), jnp.asarray(self.mu, nodes.dtype)[None]])

    @classmethod
    def unpack(cls, z, num_segments: int, scale) -> "ShootingUnknowns":
        """The named unknowns of the vector `z` (in units of `scale`, :func:`state_scale`)."""
        n0 = FREE0.size
        X0 = jnp.zeros(st.STATE_SIZE, z.dtype).at[st.FRAME].set(_FIXED0).at[FREE0].set(z[:n0] * scale[FREE0])
        rest = z[n0:MU].reshape(num_segments - 1, st.STATE_SIZE) * scale[None, :]
        return cls(jnp.concatenate([X0[None], rest]), z[MU])

    @staticmethod
    def size(num_segments: int) -> int:
        """Length of `z` for `num_segments` segments."""
        return FREE0.size + st.STATE_SIZE * (num_segments - 1) + 1

    @staticmethod
    def mu_of(z):
        """`mu` of the vector `z` (or of each row of a stack of them); NumPy's for a NumPy
        `z` (host code: indexing a device array is a small program of its own)."""
        return z[..., MU] if isinstance(z, np.ndarray) else jnp.asarray(z)[..., MU]


def split_point(x):
    """`(z, p)` of a continuation point `x = (z, p)` (or of each row of a stack of them)."""
    return x[..., :-1], x[..., -1]


def join_point(z, p):
    """The continuation point `x = (z, p)` of the unknowns `z` and the parameter `p`."""
    return jnp.concatenate([z, jnp.asarray(p)[None]])


def state_scale(params: RingParameters):
    """Scale of each state component, `(17,)`: forces `N` and multipliers `Lambda_+-`
    vary like the ridge moment, ~`Kr_bar` per radian of `beta_n`
    (`d Lambda_+ / d beta_n = -2 Kr_bar / sin(beta0)` on the circle), the rest are O(1).
    Unknowns and continuity residuals are both measured in these units, which keeps the
    shooting Jacobian balanced (its small singular values then mean singularity, not
    units)."""
    big = 1.0 + params.Kr_bar
    return jnp.ones(17).at[st.N].set(big).at[st.LAMBDA_P].set(big).at[st.LAMBDA_M].set(big)


FAMILIES = ("ridge", "centerline", "none")


def family_code(family: Family):
    """One-hot weights `(3,)` of the relaxed condition: a traced value, so that switching
    family does not recompile.

    **Raises:** `ValueError` for an unknown family.
    """
    if isinstance(family, str):
        if family not in FAMILIES:
            raise ValueError(f"family must be one of {FAMILIES}, got {family!r}.")
        return to_device([float(family == f) for f in FAMILIES])
    return to_device(family, float)


def shooting_residual(z, params: RingParameters, shooting: Shooting, family):
    """The multiple-shooting residual (module docstring), shape `(num_unknowns,)`.

    `family`: `"ridge"` (relax beta-periodicity), `"centerline"` (relax
    (D_II)_z-periodicity), `"none"` (no phase condition, `mu` pinned to 0: the plain
    17-condition BVP, regular on the circle away from thresholds, with a double null space
    at them), or the weights of :func:`family_code`.
    """
    w = family_code(family)
    M = shooting.num_segments
    scale = state_scale(params)
    x = ShootingUnknowns.unpack(z, M, scale)
    nodes, mu = x.nodes, x.mu
    ends = flow(shooting, nodes, ode_args(params))
    cont = ((ends[:-1] - nodes[1:]) / scale[None, :]).ravel()
    XL, X0 = ends[-1], nodes[0]
    relax_beta, relax_D2z, plain = w[0] * mu, w[1] * mu, w[2]
    per = jnp.concatenate([
        XL[st.R] - X0[st.R],
        (XL[st.BETA] - X0[st.BETA] - relax_beta)[None],
        (XL[st.BETA_P] - X0[st.BETA_P])[None],
        XL[st.D_III_YZ] - X0[st.D_III_YZ],
        (XL[st.D_II_Z] - X0[st.D_II_Z] - relax_D2z)[None],
    ])
    # family "none": no phase condition and mu pinned to 0 (the plain 17-condition BVP,
    # regular on the circle away from thresholds, doubly singular at them)
    phase = plain * mu + (1.0 - plain) * (X0[st.BETA_P] + X0[st.OMEGA_III])
    return jnp.concatenate([cont, per, phase[None]])


def shooting_jacobian(z, params: RingParameters, shooting: Shooting, family):
    """Dense Jacobian of :func:`shooting_residual` with respect to `z` (forward mode)."""
    w = family_code(family)
    return jax.jacfwd(shooting_residual)(z, params, shooting, w)


def segment_starts(shooting: Shooting):
    """The arclength `s_k` at which segment `k` starts, `(M,)` (`s_0 = 0`): `k L / M` on
    the uniform mesh, the partial sums of :attr:`Shooting.lengths` otherwise."""
    if shooting.lengths is None:
        return jnp.arange(shooting.num_segments, dtype=float) * shooting.segment_length
    return shooting.segment_length * jnp.concatenate([jnp.zeros(1), jnp.cumsum(shooting.lengths)[:-1]])


def circle_nodes(params: RingParameters, shooting: Shooting):
    """The circular state at the segment starts, `(M, 17)`."""
    return circular_state(segment_starts(shooting), params.Kr_bar, params.beta0, params.beta_n)


def circle_unknowns(params: RingParameters, shooting: Shooting):
    """The circle's unknowns `z` at `params.beta_n` and their derivative `dz/dbeta_n`
    (forward mode; traced, vmappable): with `dp = 1`, the tangent of the circular branch."""
    def z(b):
        p = RingParameters(params.Kr_bar, params.beta0, b)
        return shooting.pack(circle_nodes(p, shooting), p)

    return jax.jvp(z, (params.beta_n,), (jnp.ones_like(params.beta_n),))


def jacobian_svd(z, params: RingParameters, shooting: Shooting, family):
    """The singular values (descending) and right singular vectors of the dense shooting
    Jacobian at `z`, `(S (N,), Vt (N, N))` (traced, vmappable): the null spaces at branch
    points, whatever the family (`family` is traced: one program for all)."""
    _, S, Vt = jnp.linalg.svd(shooting_jacobian(z, params, shooting, family))
    return S, Vt


def null_vector(z, params: RingParameters, shooting: Shooting, family):
    """The last right singular vector of the shooting Jacobian at `z` and the singular
    values, `(v (N,), S (N,))` (traced, vmappable): the null vector at a branch point."""
    S, Vt = jacobian_svd(z, params, shooting, family)
    return Vt[-1], S
