r"""An adaptive shooting mesh: segment lengths redistributed from a solution, and the
unknowns carried over to the new mesh (sec. 7, `eq:auto-BVP`; ``docs/numerics.md``).

The mesh is :attr:`Shooting.lengths` (a traced array: `M` segments of lengths
`lengths[k] L / M`, each on the same fixed steps), so a new mesh recompiles nothing.

- **Monitor.** Past the ridge branch's fold the profile of $\beta$ localises: a sharp
  maximum (measured on the default scene at `beta_n = -0.0129`: $\beta'' = -367$ over a
  width ~0.03) and a near-corner at its minimum ($\beta'' = 4$ over ~0.01, where the local
  growth rate of the linearised flow reaches ~120).  The mesh equidistributes a density
  `w(s) + c <w>` (:func:`equidistribute`): `w` the local error of the fixed steps
  (`kind="error"`, the default: each of `points` pieces of a segment integrated on its
  steps and on twice as many, the difference to the power `1 / (p + 1)` over the piece's
  length, which equalises the pieces' local errors) or $|\beta''|^{1/2}$ (`kind="beta"`,
  the inverse length scale of $\beta$; it misses the minimum's near-corner).  The floor
  `c` keeps every segment at most `(1 + c) / c` uniform lengths long (the transition
  matrices of the segments stay moderate, ``DESIGN.md``).
- **Carrying the unknowns over.** The nodes are the states at the segment starts, so the
  new nodes are the dense solution at the new starts: each is integrated from the old node
  that precedes it over the distance between them (:func:`states_at`), on the old
  segment's steps.  `s = 0` stays a boundary (the normalised node and the phase condition
  are untouched), and a node that does not move is copied exactly.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..base_state._params import RING_LENGTH, RingParameters
from ..model import state as st
from .shooting import Shooting, _phi, ode_args, segment_starts, state_scale


def uniform_lengths(num_segments: int) -> jax.Array:
    """The lengths of the uniform mesh, `(M,)` ones (units of `L / M`)."""
    return jnp.ones(num_segments)


def with_lengths(shooting: Shooting, lengths) -> Shooting:
    """`shooting` on the mesh `lengths` (`None`: the uniform mesh without a lengths array)."""
    return eqx.tree_at(lambda s: s.lengths, shooting, None if lengths is None else jnp.asarray(lengths, float),
                       is_leaf=lambda x: x is None)


def mesh_boundaries(shooting: Shooting) -> jax.Array:
    """The segment boundaries `s_0 = 0 < s_1 < ... < s_M = L`, `(M + 1,)`."""
    return jnp.concatenate([segment_starts(shooting), jnp.full(1, RING_LENGTH)])


def states_at(shooting: Shooting, nodes, params: RingParameters, s) -> jax.Array:
    """The dense solution at the arclengths `s` `(K,)` in `[0, L]`: each from the node of
    the segment that holds it, over the distance to it, on that segment's steps (a
    distance 0 returns the node itself).

    **Returns:** the states `(K, 17)`.
    """
    s = jnp.asarray(s, float)
    bounds = mesh_boundaries(shooting)
    k = jnp.clip(jnp.searchsorted(bounds, s, side="right") - 1, 0, shooting.num_segments - 1)
    frac = (s - bounds[k]) / shooting.segment_length
    args = ode_args(params)
    return jax.vmap(lambda X, f: shooting.integrate(X, args, length=f))(nodes[k], frac)


class MeshAdaptation(eqx.Module):
    """How the mesh follows the solution (module docstring).

    **Arguments:**

    - `points`: samples of the monitor per segment (static).
    - `kind`: the monitor, `"error"` or `"beta"` (:func:`monitor`).
    - `floor`: `c`, the monitor's floor as a fraction of its mean: segments are at most
      `(1 + c) / c` uniform lengths long.
    - `every`: continuation points between two re-meshings (`scenes.ring.follow_branch`).
    - `min_change`: a mesh whose lengths all change by less than this factor is kept.
    """

    points: int = eqx.field(static=True, default=8)
    kind: str = eqx.field(static=True, default="error")
    floor: float = eqx.field(static=True, default=0.5)
    every: int = eqx.field(static=True, default=3)
    min_change: float = eqx.field(static=True, default=1.2)

    def __check_init__(self):
        if not (isinstance(self.points, int) and self.points >= 2):
            raise ValueError(f"points must be an integer >= 2, got {self.points!r}.")
        if self.kind not in ("error", "beta"):
            raise ValueError(f"kind must be 'error' or 'beta', got {self.kind!r}.")
        if not (np.isfinite(self.floor) and self.floor > 0):
            raise ValueError(f"floor must be a finite number > 0, got {self.floor!r}.")
        if not (isinstance(self.every, int) and self.every >= 1):
            raise ValueError(f"every must be an integer >= 1, got {self.every!r}.")
        if not (np.isfinite(self.min_change) and self.min_change >= 1):
            raise ValueError(f"min_change must be a number >= 1, got {self.min_change!r}.")


def monitor(shooting: Shooting, nodes, params: RingParameters, points: int, kind: str = "error"):
    r"""Samples `(s, w)` of the monitor density on the current mesh, `points` per segment
    (module docstring): `kind="error"`: each segment cut into `points` equal pieces, each
    integrated on its steps and on twice as many from the dense solution, `w` the
    difference in units of :func:`state_scale` to the power `1 / (p + 1)` (`p` the solver's
    order) over the piece's length; `kind="beta"`: $|\beta''|^{1/2}$ at the pieces' starts.
    `s`: the pieces' starts (`"beta"`) or midpoints (`"error"`)."""
    args = ode_args(params)
    M = shooting.num_segments
    lengths = uniform_lengths(M) if shooting.lengths is None else shooting.lengths
    X = jax.vmap(lambda X0, ell: shooting.integrate_dense(X0, args, points, length=ell))(nodes, lengths)
    X = X.reshape(-1, st.STATE_SIZE)
    ts = jnp.arange(points, dtype=float) / points
    h = shooting.segment_length * lengths
    s = (segment_starts(shooting)[:, None] + h[:, None] * ts[None, :]).ravel()
    if kind == "beta":
        return s, jnp.sqrt(jnp.abs(jax.vmap(lambda x: _phi(x, args))(X)[:, st.BETA_P]))
    piece = Shooting(num_segments=M * points, steps_per_segment=-(-shooting.steps_per_segment // points),
                     solver=shooting.solver, rtol=shooting.rtol, atol=shooting.atol, max_steps=shooting.max_steps,
                     pieces=shooting.pieces)
    double = eqx.tree_at(lambda sh: sh.pieces, piece, 2 * piece.pieces)
    sub = jnp.repeat(lengths, points)
    one = jax.vmap(lambda x, ell: piece.integrate(x, args, length=ell))(X, sub)
    two = jax.vmap(lambda x, ell: double.integrate(x, args, length=ell))(X, sub)
    err = jnp.max(jnp.abs(one - two) / state_scale(params)[None, :], axis=1)
    order = shooting.solver.order(None) or 4
    dh = jnp.repeat(h, points) / points
    return s + 0.5 * dh, err ** (1.0 / (order + 1)) / dh


def equidistribute(s, w, num_segments: int, floor: float) -> jax.Array:
    """The lengths `(M,)` (units of `L / M`) of the mesh that puts equal shares of
    `int (w + floor <w>) ds` in every segment, `w` sampled at the increasing `s` in
    `[0, L)` (periodic, `w(0) = w(L)` taken from the last sample; trapezoid rule, linear
    inverse), `s = 0` a boundary."""
    s_ext = jnp.concatenate([jnp.zeros(1), s, jnp.full(1, RING_LENGTH)])
    w_ext = jnp.concatenate([w[-1:], w, w[:1]])
    ds = jnp.diff(s_ext)
    mean = jnp.sum(0.5 * (w_ext[1:] + w_ext[:-1]) * ds) / RING_LENGTH
    v = w_ext + floor * jnp.maximum(mean, jnp.finfo(float).tiny)
    W = jnp.concatenate([jnp.zeros(1), jnp.cumsum(0.5 * (v[1:] + v[:-1]) * ds)])
    targets = W[-1] * jnp.arange(num_segments + 1, dtype=float) / num_segments
    b = jnp.interp(targets, W, s_ext).at[0].set(0.0).at[-1].set(RING_LENGTH)
    ell = jnp.diff(b) * (num_segments / RING_LENGTH)
    return ell * (num_segments / jnp.sum(ell))


@eqx.filter_jit
def adapted_lengths(z, params: RingParameters, shooting: Shooting, adaptation: MeshAdaptation):
    """The equidistributed lengths `(M,)` for the solution `z` on `shooting`'s mesh."""
    nodes = shooting.unpack(z, params).nodes
    s, w = monitor(shooting, nodes, params, adaptation.points, adaptation.kind)
    return equidistribute(s, w, shooting.num_segments, adaptation.floor)


def transfer(z, params: RingParameters, old: Shooting, new: Shooting) -> jax.Array:
    """The unknowns `z` of a solution on `old`'s mesh carried over to `new`'s (same
    segments): the new nodes are the dense solution at the new segment starts
    (:func:`states_at`), `mu` is kept.  Differentiable (`jax.jvp` carries a tangent)."""
    x = old.unpack(z, params)
    nodes = states_at(old, x.nodes, params, segment_starts(new))
    nodes = nodes.at[0].set(x.nodes[0])  # s = 0 stays a boundary: the normalised node is kept
    return new.pack(nodes, params, x.mu)


@eqx.filter_jit
def transfer_point(z, p, dz, dp, params: RingParameters, parameter: str, old: Shooting, new: Shooting):
    """:func:`transfer` of a continuation point `(z, p)` and its tangent `(dz, dp)`, `p`
    the value of the field `parameter` of `params` (e.g. `"beta_n"`): `(z_new, dz_new)`."""
    return jax.jvp(lambda z, p: transfer(z, params.replace(**{parameter: p}), old, new), (z, p), (dz, dp))
