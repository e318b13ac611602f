r"""``bistrip solve``: one solve of the ring BVP (`eq:auto-BVP`, sec. 7) from a seeded guess.

Builds the guess (circle plus ``amplitude`` times the linear mode ``n`` of the ``--seed``
family, or the bare circle for ``--seed none``), runs :func:`bistrip_jax.solvers.solve_ring`
(multiple shooting + Newton) and reports ``converged``, ``residual`` (max-norm of the
scaled shooting residual), ``iterations``, ``I_r``, ``I_c``
(`eq:auto-buckling-indicators`), ``energy``, ``reason``, ``mu`` (the unfolding unknown,
~0 on true solutions), ``beta_min``, the parameters, the shooting options and the wall time
of the solve (on a cold compilation cache it includes the ~25 s compile).

``--out DIR`` also writes ``solution.npz`` (``s[K]``, ``X[K,17]``, ``nodes[M,17]`` and the
scalars), ``solution.json`` (the report plus versions) and ``solution.png`` (the ridge and
both flaps in 3-D, :func:`bistrip_jax.plotting._surfaces.plot_solution_3d`; skipped when the
solution is not finite).

Exit status: 0 when the solve converged; **1 when it failed** (the report is still printed,
with ``converged = false`` and the reason, and ``--out`` files are still written, so that a
script can tell a failed solve from bad input); 2 for bad input (``Kr <= 0``, ``beta0``
outside ``(0, pi/2)``, ``n`` not an integer ``>= 2``, non-finite numbers, bad shooting
options), printed as ``bistrip: error: <message>`` before anything is compiled.  A negative
``--amplitude`` is fine: it is the sign of the mode.
"""

import math
import time

from .. import (
    NewtonOptions,
    RingParameters,
    Shooting,
    check_finite,
    check_n,
    default_num_segments,
    solve_ring,
)
from . import _common

#: exit status of a solve that ran but did not converge
EXIT_NOT_CONVERGED = 1
SOLVERS = ("tsit5", "dopri8", "kvaerno5")
STEM = "solution"


def add_parser(subparsers):
    p = subparsers.add_parser(
        "solve",
        help="solve the ring BVP from a seeded guess (sec. 7): indicators, energy, 3-D picture",
        description="Solve the closed ring's periodic BVP (sec. 7) by multiple shooting and "
        "Newton from the circle plus a small linear mode. Exit status 0: converged; 1: the "
        "solve failed (reported with the reason); 2: bad input.",
    )
    _common.add_ring_parameters(p)
    p.add_argument("--beta-n", dest="beta_n", type=float, default=0.18,
                   help="natural ridge half-angle beta_n (default 0.18: a buckled ridge "
                   "solution at the default scene)")
    p.add_argument("--seed", choices=("ridge", "centerline", "none"), default="ridge",
                   help="guess: circle plus the linear ridge or centerline mode, or the bare "
                   "circle (default ridge)")
    _common.add_count(p, "--n", 2, "wavenumber of the seed mode, an integer >= 2")
    p.add_argument("--amplitude", type=float, default=0.05,
                   help="amplitude of the seed mode; its sign picks the mode's sign "
                   "(default 0.05)")
    p.add_argument("--segments", type=_common.number, default=None,
                   help="shooting segments M (default: from Kr_bar, "
                   "solvers.default_num_segments)")
    _common.add_count(p, "--steps-per-segment", 8, "fixed integration steps per segment")
    p.add_argument("--solver", choices=SOLVERS, default="tsit5",
                   help="diffrax solver (default tsit5)")
    _common.add_count(p, "--max-newton", 40, "Newton iteration limit")
    p.add_argument("--width", type=float, default=0.12,
                   help="flap width drawn in the picture, units r0 = 1 (default 0.12)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="also write solution.npz, solution.json and solution.png into DIR")
    _common.add_count(p, "--dpi", 120, "PNG resolution")
    return p


def _solver(name):
    import diffrax

    return {"tsit5": diffrax.Tsit5, "dopri8": diffrax.Dopri8, "kvaerno5": diffrax.Kvaerno5}[name]()


def build_problem(args):
    """`(params, shooting, newton, seed kwargs)` from the arguments, all checked.

    **Raises:** `ValueError` (the library's messages) for bad input, before any compile.
    """
    params = RingParameters(args.Kr_bar, args.beta0, args.beta_n)  # checks all three
    check_n(args.n)
    check_finite("amplitude", args.amplitude)
    if not (math.isfinite(args.width) and args.width > 0):
        raise ValueError(f"--width must be a finite number > 0, got {args.width!r}.")
    segments = (default_num_segments(args.Kr_bar) if args.segments is None
                else _common.count("--segments", args.segments, 2))
    shooting = Shooting(num_segments=segments,
                        steps_per_segment=_common.count("--steps-per-segment", args.steps_per_segment, 1),
                        solver=_solver(args.solver))
    newton = NewtonOptions(max_steps=_common.count("--max-newton", args.max_newton, 1))
    seed = dict(seed=args.seed, n=int(args.n), amplitude=float(args.amplitude))
    return params, shooting, newton, seed


def solve_report(args):
    """Run the solve; return `(report dict, solution)`."""
    import jax

    params, shooting, newton, seed = build_problem(args)  # ValueError before any compile
    t0 = time.perf_counter()
    sol = solve_ring(params, **seed, shooting=shooting, newton=newton, throw=False)
    sol = jax.block_until_ready(sol)
    wall = time.perf_counter() - t0
    report = {
        "converged": sol.converged,
        "reason": sol.reason if not sol.converged else "",
        "residual": float(sol.residual_norm),
        "iterations": int(sol.iterations),
        "I_r": float(sol.I_r),
        "I_c": float(sol.I_c),
        "energy": float(sol.energy),
        "mu": float(sol.mu),
        "beta_min": float(sol.beta_min),
        "family": sol.family_name,
        "params": {"Kr_bar": args.Kr_bar, "beta0": args.beta0, "beta_n": args.beta_n,
                   "kappa_g": float(params.kappa_g)},
        "seed": seed,
        "shooting": {"segments": shooting.num_segments,
                     "steps_per_segment": shooting.steps_per_segment,
                     "solver": args.solver, "max_newton": newton.max_steps,
                     "residual_tol": newton.residual_tol},
        "wall_time_s": wall,
    }
    return report, sol


def write_outputs(out_dir, report, sol, width, dpi):
    """Write ``solution.npz``, ``solution.json`` and (finite solutions) ``solution.png``.

    **Returns:** `dict` kind -> path written (``png`` is ``None`` when skipped).
    """
    import numpy as np

    out = _common.ensure_out_dir(out_dir)
    X = np.asarray(sol.X)
    files = {"npz": out / f"{STEM}.npz", "json": out / f"{STEM}.json", "png": None}
    scalars = {k: report[k] for k in ("converged", "residual", "iterations", "I_r", "I_c",
                                      "energy", "mu", "beta_min")}
    np.savez(files["npz"], s=np.asarray(sol.s), X=X, nodes=np.asarray(sol.nodes),
             Kr_bar=report["params"]["Kr_bar"], beta0=report["params"]["beta0"],
             beta_n=report["params"]["beta_n"], kappa_g=report["params"]["kappa_g"],
             reason=report["reason"], **scalars)
    if np.all(np.isfinite(X)):
        from ..plotting import close_figure, ensure_backend, plot_solution_3d

        ensure_backend()
        fig = plot_solution_3d(sol, width=width)
        files["png"] = out / f"{STEM}.png"
        fig.savefig(files["png"], dpi=dpi)
        close_figure(fig)
    summary = {**report, "files": {k: (None if v is None else v.name) for k, v in files.items()},
               "versions": _common.versions()}
    _common.write_json(files["json"], summary)
    return files


def format_report(r: dict) -> str:
    p, sh = r["params"], r["shooting"]
    lines = [
        f"Ring solve (sec. 7) at Kr_bar = {p['Kr_bar']:g}, beta0 = {p['beta0']:g}, "
        f"beta_n = {p['beta_n']:g}",
        f"  seed: {r['seed']['seed']} (n = {r['seed']['n']}, amplitude = "
        f"{r['seed']['amplitude']:g}); relaxed condition: {r['family']}",
        f"  shooting: {sh['segments']} segments x {sh['steps_per_segment']} steps, "
        f"{sh['solver']}; Newton <= {sh['max_newton']} steps",
        f"  converged   {'yes' if r['converged'] else 'NO'}",
    ]
    if not r["converged"]:
        lines.append(f"  reason      {r['reason']}")
    for key, fmt in (("residual", ".3e"), ("iterations", "d"), ("I_r", ".6g"), ("I_c", ".6g"),
                     ("energy", ".10g"), ("mu", ".3e"), ("beta_min", ".6f"),
                     ("wall_time_s", ".2f")):
        v = r[key]
        lines.append(f"  {key:<11s} {'nan' if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)}")
    if "files" in r:
        lines.append("  wrote " + ", ".join(str(f) for f in r["files"].values() if f is not None))
    return "\n".join(lines)


def run(args) -> int:
    report, sol = solve_report(args)
    if args.out is not None:
        files = write_outputs(args.out, report, sol, args.width, args.dpi)
        report["files"] = {k: (None if v is None else str(v)) for k, v in files.items()}
    if args.json:
        _common.print_json(report)
    else:
        print(format_report(report))
    return 0 if report["converged"] else EXIT_NOT_CONVERGED
