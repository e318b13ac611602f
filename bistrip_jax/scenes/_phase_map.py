r"""The stable-state map of an experiment (sec. 6, fig. `OverUnderCurv`): at a fixed ridge
stiffness `Kr_bar`, over the plane `(beta0, beta_n)` (or `(gamma, beta_n)`, `gamma` the
removed sector, `eq:planar-beta0`: $\beta_0 = \cos^{-1}(1 - \gamma/2\pi)$), where the
circle, the ridge `n = 2` branch and the centerline `n = 2` branch are stable, and where
two of them are (bistable): :func:`phase_map`.

What each boundary is, and what it rests on (``docs/phase_map.md``):

- **the circle** is stable for
  $\beta_{n,crit}^{ridge}(n{=}2) < \beta_n < \beta_{n,crit}^{ctl}(n{=}2)$: the closed forms
  `eq:RidgeModeCriterion` and `eq:centerlineModeCriterion` (:mod:`analysis`); `n = 2` is
  the binding wavenumber of both families (the ridge thresholds fall with `n`, the
  centerline ones rise), as the discrete energy confirms at the default scene
  (``docs/stability.md``, *Measured: the circle*);
- **the ridge branch** is stable below its fold where the bifurcation is subcritical (the
  leg from the threshold to the fold is unstable, the branch past the fold stable), below
  the threshold where it is supercritical.  The fold is the fold curve of
  :func:`scenes.ring_folds.fold_curve` continued in `beta0`; where the window closes (the
  degenerate point) the bifurcation turns supercritical.  Below the fold the branch is
  *assumed* stable down to the map's lower edge (measured at `beta0 = 0.535`: no unstable
  direction past the fold down to `beta_n = 0.011`, and at 0.9 down to 0.50, below which
  the discrete energy does not resolve the localised branch: ``docs/phase_map.md``);
- **the centerline branch** is stable above its threshold where the bifurcation is
  supercritical (above its fold where subcritical), up to where it reaches the triply
  covered circle, $\beta_n = \beta_0' - \tan\beta_0' / (2\overline{K}_r)$ with
  $\cos\beta_0' = \cos\beta_0 / 3$ (`eq:centerlineModeCriterion` for the circle of radius
  1/3, `n = 2/3`: :func:`centerline_end`), and not above $\pi/2$ (the flaps interpenetrate,
  sec. 7).  That the branch ends there, stable all along, is measured at the default scene
  (``docs/stability.md``, the centerline branch and the triply covered circle) and assumed
  elsewhere;
- **the criticality** of both families is sampled by :func:`scenes.criticality.circle_criticality`
  (`a2`, Lyapunov-Schmidt) at `criticality_samples` values of `beta0`; the ridge family's
  split into sub- and supercritical is the fold curve's degenerate point.

Every region is a bit mask (:data:`CIRCLE`, :data:`RIDGE`, :data:`CENTERLINE`; two bits:
bistable); :data:`UNKNOWN` marks the columns where a family's boundary was not computed
(the fold curve did not reach them).  This module touches no file and prints nothing.
"""

import math

import equinox as eqx
import numpy as np
from scipy.interpolate import CubicSpline

from .._validation import check_beta0, check_gamma, check_Kr_bar
from ..analysis import BETA_N_MAX, centerline_threshold, ridge_threshold
from ..base_state import RingParameters, beta0_from_gamma, gamma_from_beta0, transition_beta_n
from ._criticality import STABLE_SIDE, circle_criticality, default_criticality_shooting
from ._ring_folds import default_fold_shooting, fold_curve, start_fold

#: the region bits of :attr:`PhaseMap.labels`
CIRCLE, RIDGE, CENTERLINE, UNKNOWN = 1, 2, 4, 8

#: the wavenumber of the map (the fundamental mode of both families, sec. 7)
N = 2

#: the region names of the labels `0..7` (the bits of :data:`CIRCLE`, :data:`RIDGE`,
#: :data:`CENTERLINE`)
REGION_NAMES = {0: "none", CIRCLE: "circle", RIDGE: "ridge", CENTERLINE: "centerline",
                CIRCLE | RIDGE: "circle+ridge", CIRCLE | CENTERLINE: "circle+centerline",
                RIDGE | CENTERLINE: "ridge+centerline", CIRCLE | RIDGE | CENTERLINE: "circle+ridge+centerline"}

#: the default scene's `beta0` (sec. 7), where the ridge fold curve starts when in range
DEFAULT_START_BETA0 = 0.535

#: the claims of each boundary and the assumptions (written into the map's record)
ASSUMPTIONS = (
    "circle stable between the closed-form ridge and centerline thresholds n = 2 (eq:RidgeModeCriterion, "
    "eq:centerlineModeCriterion); n = 2 binds for both families",
    "ridge branch: stable below its fold (subcritical) or below its threshold (supercritical), down to the "
    "map's lower edge -- the leg between threshold and fold is unstable; stability past the fold measured "
    "at beta0 = 0.535 (down to beta_n = 0.011) and 0.9 (down to 0.50) only (docs/phase_map.md)",
    "centerline branch: stable above its threshold (supercritical) or fold (subcritical), up to the triply "
    "covered circle's threshold (centerline_end) and pi/2; measured at the default scene only",
    "criticality: the ridge family's from its fold curve (the degenerate point closes the window); both "
    "families' a2 sampled at criticality_samples values of beta0 (none: the centerline family assumed "
    "supercritical, as at every beta0 of the Kr_bar = 155 scan in docs/criticality.md)",
    "other states (higher n, the localized mode past the model's edge beta = 0, the triply covered "
    "circle) are not drawn: 'none' means none of the three",
)


def centerline_end(Kr_bar, beta0):
    r"""`beta_n` where the centerline `n = 2` branch meets the triply covered circle:
    `eq:centerlineModeCriterion` for the circle covered three times (radius 1/3:
    $\overline{K}_r/9$, $\cos\beta_0' = \cos\beta_0/3$, `eq:kappaG-OmegaII`, wavenumber
    `n = 2/3`), $\beta_n = \beta_0' - \tan\beta_0' / (2\overline{K}_r)$.  At the default
    scene 1.2691803336, the branch's largest `beta_n` on the diagram (1.269180,
    ``docs/discrepancies.md``)."""
    b = np.arccos(np.cos(np.asarray(beta0, dtype=float)) / 3.0)
    return b - np.tan(b) / (2.0 * float(Kr_bar))


def _check_range(name, r, lo, hi, lo_text, hi_text, closed=False, note=""):
    try:
        a, b = (float(x) for x in r)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be two numbers A < B, got {r!r}.") from None
    inside = (lo <= a and b <= hi) if closed else (lo < a and b < hi)
    if not (math.isfinite(a) and math.isfinite(b) and a < b and inside):
        brackets = "[]" if closed else "()"
        raise ValueError(f"{name} must be A < B inside {brackets[0]}{lo_text}, {hi_text}{brackets[1]}{note}, "
                         f"got {r!r}.")
    return a, b


def check_phase_map_input(Kr_bar, beta0_range=None, gamma_range=None, beta_n_range=(0.0, BETA_N_MAX),
                          num_beta0=121, num_beta_n=401, criticality_samples=3, start_beta0=DEFAULT_START_BETA0):
    """Check the arguments of :func:`phase_map` before anything is solved.

    **Returns:** `(beta0_lo, beta0_hi, beta_n_lo, beta_n_hi, axis)`, `axis` `"beta0"` or `"gamma"`.

    **Raises:** `ValueError` naming the argument and its range.
    """
    check_Kr_bar(Kr_bar)
    if (beta0_range is None) == (gamma_range is None):
        raise ValueError("give exactly one of beta0_range and gamma_range.")
    if gamma_range is not None:
        g = _check_range("gamma range", gamma_range, 0.0, 2 * math.pi, "0", "2*pi")
        check_gamma(np.asarray(g))
        lo, hi, axis = float(beta0_from_gamma(g[0])), float(beta0_from_gamma(g[1])), "gamma"
    else:
        lo, hi = _check_range("beta0 range", beta0_range, 0.0, math.pi / 2, "0", "pi/2")
        axis = "beta0"
    check_beta0(np.asarray([lo, hi]))
    blo, bhi = _check_range("beta_n range", beta_n_range, -BETA_N_MAX, BETA_N_MAX, "-pi/2", "pi/2", closed=True,
                            note=" (beyond, the flaps interpenetrate, sec. 7)")
    for name, v, least in (("num_beta0", num_beta0, 2), ("num_beta_n", num_beta_n, 2),
                           ("criticality_samples", criticality_samples, 0)):
        if not (isinstance(v, (int, np.integer)) and v >= least):
            raise ValueError(f"{name} must be an integer >= {least}, got {v!r}.")
    check_beta0(start_beta0)
    return lo, hi, blo, bhi, axis


def _frozen(x, dtype=float) -> np.ndarray:
    a = np.array(x, dtype=dtype)
    a.setflags(write=False)
    return a


class FamilyBoundary(eqx.Module):
    """Where one family's branch stops being stable, over `beta0` (host data).

    - `family`; `fold_beta0`, `fold_beta_n`: the fold curve's points sorted by `beta0`
      (empty without a fold); `known`: `(lo, hi)` the `beta0` interval over which the
      boundary is determined (the fold curve's span, extended to the range's end past a
      degenerate point, or the whole range when the family is supercritical throughout);
    - `subcritical`: `(lo, hi)` the `beta0` interval with a fold (`None`: none);
    - `degenerate`: the degenerate points `{Kr_bar, beta0, beta_n}`; `end_reasons`: of the
      fold curve's two halves; `start_beta0`: where the fold curve started (`None`: none).
    """

    family: str
    fold_beta0: np.ndarray = eqx.field(converter=_frozen)
    fold_beta_n: np.ndarray = eqx.field(converter=_frozen)
    known: tuple
    subcritical: tuple | None
    degenerate: tuple
    end_reasons: tuple
    start_beta0: float | None

    def edge(self, Kr_bar, beta0, threshold=None) -> np.ndarray:
        """`beta_n` past which the branch is stable at each `beta0` (1-D): the fold where
        subcritical (a cubic spline through the fold curve's points), the threshold where
        supercritical (`threshold`, the family's closed form at `beta0` when not given),
        `NaN` where not determined."""
        b = np.asarray(beta0, dtype=float)
        thr = np.asarray((ridge_threshold if self.family == "ridge" else centerline_threshold)(Kr_bar, b, N)
                         if threshold is None else threshold)
        out = np.where((b >= self.known[0]) & (b <= self.known[1]), thr, np.nan)
        if self.subcritical is not None and len(self.fold_beta0) >= 2:
            s = (b >= self.subcritical[0]) & (b <= self.subcritical[1])
            out = np.where(s, self._spline()(np.clip(b, self.fold_beta0[0], self.fold_beta0[-1])), out)
        return out

    def _spline(self):
        if len(self.fold_beta0) < 4:
            return lambda x: np.interp(x, self.fold_beta0, self.fold_beta_n)
        return CubicSpline(self.fold_beta0, self.fold_beta_n)

    def interpolation_error(self) -> float | None:
        """An estimate of the error of the fold between the curve's points (the cubic
        spline of :meth:`edge`): the largest difference, at the left-out points, of the
        spline through every other point, divided by 16 (the spline's error goes as
        `h^4`); `None` with fewer than 8 points."""
        b, f = self.fold_beta0, self.fold_beta_n
        if len(b) < 8:
            return None
        return float(np.max(np.abs(CubicSpline(b[0::2], f[0::2])(b[1:-1:2]) - f[1:-1:2]))) / 16.0

    def record(self) -> dict:
        return dict(family=self.family, known=list(self.known),
                    subcritical=None if self.subcritical is None else list(self.subcritical),
                    degenerate=list(self.degenerate), end_reasons=list(self.end_reasons),
                    start_beta0=self.start_beta0, interpolation_error=self.interpolation_error(),
                    fold=[dict(beta0=float(a), beta_n=float(b)) for a, b in zip(self.fold_beta0, self.fold_beta_n)])


def _supercritical(family, lo, hi, reason):
    return FamilyBoundary(family=family, fold_beta0=np.zeros(0), fold_beta_n=np.zeros(0), known=(lo, hi),
                          subcritical=None, degenerate=(), end_reasons=(reason,), start_beta0=None)


def family_boundary(Kr_bar, family, lo, hi, starts, shooting=None, max_points=200) -> FamilyBoundary:
    """The family's fold curve over `beta0` in `[lo, hi]` (:func:`scenes.ring_folds.fold_curve`,
    two halves from the first of `starts` whose branch has a fold), and where it is
    determined (:class:`FamilyBoundary`).  Without a fold at any start the family is taken
    as supercritical over the whole range (the reason says so)."""
    sh = default_fold_shooting() if shooting is None else shooting
    start, s0, tried = None, None, []
    for s in starts:
        try:
            start = start_fold(RingParameters(float(Kr_bar), float(s), 0.0), sh, family, N)
            s0 = float(s)
            break
        except ValueError as e:
            tried.append(f"beta0 = {float(s):.6g}: {e}")
    if start is None:
        return _supercritical(family, lo, hi, "no fold at the starts tried (" + "; ".join(tried) + ")")
    params = RingParameters(float(Kr_bar), s0, 0.0)
    b0s, bns, degenerate, reasons = [np.array([s0])], [np.array([float(start[0][-1])])], [], []
    k_lo, k_hi, sub_lo, sub_hi = s0, s0, s0, s0
    for to in (lo, hi):
        if to == s0:
            reasons.append(f"start at the range's end beta0 = {s0:g}")
            continue
        c = fold_curve(params, family=family, n=N, vary="beta0", to=to, start=start, max_points=max_points)
        reasons.append(c.end_reason)
        b0s.append(np.asarray(c.beta0))
        bns.append(np.asarray(c.beta_n))
        reach = float(c.beta0[-1]) if len(c.beta0) else s0
        deg = c.degenerate if c.degenerate is not None else _extrapolated_degenerate(c)
        if deg is not None and c.degenerate is None:
            reasons[-1] += f"; degenerate point extrapolated from the window's square root: beta0 = {deg['beta0']:.8f}"
        if deg is not None:  # the fold meets the threshold there: a point of the curve
            degenerate.append(dict(family=family, **deg))
            reach = float(deg["beta0"])
            b0s.append(np.array([reach]))
            bns.append(np.array([float(deg["beta_n"])]))
        far = to if (deg is not None or c.end_reason.startswith("reached")) else reach
        if to < s0:
            k_lo, sub_lo = far, reach
        else:
            k_hi, sub_hi = far, reach
    b0, bn = np.concatenate(b0s), np.concatenate(bns)
    order = np.argsort(b0)
    b0, bn = b0[order], bn[order]
    keep = np.concatenate([[True], np.diff(b0) > 0])
    return FamilyBoundary(family=family, fold_beta0=b0[keep], fold_beta_n=bn[keep], known=(k_lo, k_hi),
                          subcritical=(sub_lo, sub_hi), degenerate=tuple(degenerate), end_reasons=tuple(reasons),
                          start_beta0=s0)


#: the last points of a fold curve from which :func:`_extrapolated_degenerate` fits
DEGENERATE_FIT_POINTS = 4


def _extrapolated_degenerate(curve):
    """The degenerate point of a fold curve that stopped at a small amplitude without
    locating it (its fixed-amplitude solves failed): the window `w = beta_n - threshold`
    grows like the square of the distance to it (measured exponent 2.02,
    ``docs/criticality.md``), so `sqrt(w)` is linear in `beta0` there; the root of the line
    through the last :data:`DEGENERATE_FIT_POINTS` points, `beta_n` the threshold there.
    `None` unless the curve ended that way with positive windows."""
    if not curve.end_reason.startswith("the fold's amplitude fell to 0") or len(curve.beta0) < DEGENERATE_FIT_POINTS:
        return None
    b = np.asarray(curve.beta0[-DEGENERATE_FIT_POINTS:])
    w = np.asarray(curve.beta_n[-DEGENERATE_FIT_POINTS:]) - np.asarray(curve.threshold[-DEGENERATE_FIT_POINTS:])
    if not np.all(w > 0):
        return None
    slope, icpt = np.polyfit(b, np.sqrt(w), 1)
    if slope == 0:
        return None
    b_star = -icpt / slope
    thr = ridge_threshold if curve.family == "ridge" else centerline_threshold
    return dict(Kr_bar=float(curve.Kr_bar[-1]), beta0=float(b_star),
                beta_n=float(thr(float(curve.Kr_bar[-1]), b_star, N)), method="extrapolated")


def region_labels(Kr_bar, beta0, beta_n, ridge: FamilyBoundary, centerline: FamilyBoundary) -> np.ndarray:
    """The region bits (module docstring) on the grid `beta_n[:, None]`, `beta0[None, :]`:
    shape `(len(beta_n), len(beta0))`; a 2-D `beta_n` `(R, len(beta0))` gives each column
    its own rows."""
    b0, bn = np.asarray(beta0, dtype=float), np.asarray(beta_n, dtype=float)
    bn = bn[:, None] if bn.ndim == 1 else bn
    # the closed forms once per column (1-D: one compiled shape), broadcast over the rows
    r, c = np.asarray(ridge_threshold(Kr_bar, b0, N)), np.asarray(centerline_threshold(Kr_bar, b0, N))
    e_r, e_c = ridge.edge(Kr_bar, b0, r)[None, :], centerline.edge(Kr_bar, b0, c)[None, :]
    thr_r, thr_c = r[None, :], c[None, :]
    top = np.minimum(centerline_end(Kr_bar, b0), BETA_N_MAX)[None, :]
    labels = np.where((bn > thr_r) & (bn < thr_c), CIRCLE, 0)
    labels |= np.where(bn < e_r, RIDGE, 0)  # NaN compares False
    labels |= np.where((bn > e_c) & (bn < top), CENTERLINE, 0)
    labels |= np.where(np.isnan(e_r) | np.isnan(e_c), UNKNOWN, 0)
    return labels.astype(np.int8)


class PhaseMap(eqx.Module):
    """The result of :func:`phase_map` (read-only host arrays; columns: `beta0`).

    - `Kr_bar`, `axis` (`"beta0"` or `"gamma"`: the plotted abscissa); `beta0`, `gamma`
      `(B,)` the columns (evenly spaced in `axis`); `beta_n` `(R,)` the rows;
    - `labels` `(R, B)` int8: the region bits (:data:`CIRCLE` | :data:`RIDGE` |
      :data:`CENTERLINE`, :data:`UNKNOWN`);
    - per column: `ridge_threshold`, `centerline_threshold` (closed forms, `n = 2`),
      `transition` (over/undercurved), `ridge_edge`, `centerline_edge` (where each branch
      becomes stable: its fold where subcritical, its threshold where supercritical, `NaN`
      where not determined), `centerline_end` (:func:`centerline_end`);
    - `ridge`, `centerline`: the :class:`FamilyBoundary` of each family (fold curves,
      degenerate points); `criticality`: the sampled `a2` (dicts of
      :meth:`scenes.criticality.Criticality.to_dict` plus `beta0`);
    - `timings`: seconds per phase.
    """

    Kr_bar: float
    axis: str
    beta0: np.ndarray = eqx.field(converter=_frozen)
    gamma: np.ndarray = eqx.field(converter=_frozen)
    beta_n: np.ndarray = eqx.field(converter=_frozen)
    labels: np.ndarray = eqx.field(converter=lambda x: _frozen(x, np.int8))
    ridge_threshold: np.ndarray = eqx.field(converter=_frozen)
    centerline_threshold: np.ndarray = eqx.field(converter=_frozen)
    transition: np.ndarray = eqx.field(converter=_frozen)
    ridge_edge: np.ndarray = eqx.field(converter=_frozen)
    centerline_edge: np.ndarray = eqx.field(converter=_frozen)
    centerline_end: np.ndarray = eqx.field(converter=_frozen)
    ridge: FamilyBoundary
    centerline: FamilyBoundary
    criticality: tuple
    timings: dict

    def labels_at(self, beta0, beta_n) -> np.ndarray:
        """The region bits on another grid (`beta_n[:, None]`, `beta0[None, :]`), from the
        same boundaries (:func:`region_labels`)."""
        return region_labels(self.Kr_bar, beta0, beta_n, self.ridge, self.centerline)

    def regions(self) -> dict:
        """Per region name (:data:`REGION_NAMES`) present on the grid: the fraction of grid
        cells and the `beta0` span of the columns where it occurs; `unknown_fraction`."""
        out = {}
        lab = self.labels & 7
        for code, name in REGION_NAMES.items():
            m = lab == code
            if m.any():
                cols = np.flatnonzero(m.any(axis=0))
                out[name] = dict(fraction=float(m.mean()), beta0=[float(self.beta0[cols[0]]),
                                                                   float(self.beta0[cols[-1]])])
        return dict(regions=out, unknown_fraction=float(np.mean((self.labels & UNKNOWN) > 0)))

    def record(self) -> dict:
        """JSON-able: the parameters, per column the curves, the fold curves and
        degenerate points, the criticality samples, the regions and the assumptions."""
        fin = lambda a: [float(x) if np.isfinite(x) else None for x in np.asarray(a)]
        return dict(
            Kr_bar=float(self.Kr_bar), n=N, axis=self.axis,
            beta0_range=[float(self.beta0[0]), float(self.beta0[-1])],
            gamma_range=[float(self.gamma[0]), float(self.gamma[-1])],
            beta_n_range=[float(self.beta_n[0]), float(self.beta_n[-1])],
            grid=[len(self.beta_n), len(self.beta0)],
            columns=dict(beta0=fin(self.beta0), gamma=fin(self.gamma), ridge_threshold=fin(self.ridge_threshold),
                         ridge_edge=fin(self.ridge_edge), centerline_threshold=fin(self.centerline_threshold),
                         centerline_edge=fin(self.centerline_edge), centerline_end=fin(self.centerline_end),
                         transition=fin(self.transition)),
            ridge=self.ridge.record(), centerline=self.centerline.record(),
            degenerate=list(self.ridge.degenerate) + list(self.centerline.degenerate),
            criticality=list(self.criticality), **self.regions(),
            region_bits=dict(circle=CIRCLE, ridge=RIDGE, centerline=CENTERLINE, unknown=UNKNOWN),
            assumptions=list(ASSUMPTIONS), timings_s=dict(self.timings))


def phase_map(Kr_bar, beta0_range=None, *, gamma_range=None, beta_n_range=(0.0, BETA_N_MAX), num_beta0=121,
              num_beta_n=401, criticality_samples=3, start_beta0=DEFAULT_START_BETA0, shooting=None,
              max_points=200) -> PhaseMap:
    r"""The stable-state map at `Kr_bar` over `beta0` (or `gamma`) and `beta_n` (module
    docstring, ``docs/phase_map.md``).

    **Arguments:**

    - `Kr_bar > 0`; exactly one of `beta0_range = (A, B)` inside `(0, pi/2)` and
      `gamma_range` inside `(0, 2 pi)` (`eq:planar-beta0`; the columns are then evenly
      spaced in `gamma`); `beta_n_range` inside `[-pi/2, pi/2]`;
    - `num_beta0`, `num_beta_n`: the grid; `criticality_samples`: values of `beta0`
      (evenly spaced over the range, ends included) at which `a2` of both families is
      computed (:func:`scenes.criticality.circle_criticality`; 0: none, the centerline
      family is then assumed supercritical);
    - `start_beta0`: where the ridge fold curve starts (clipped into the range; the
      range's upper end is tried next); `shooting`: the discretisation of the folds
      (default :func:`scenes.ring_folds.default_fold_shooting`); `max_points` per fold-curve half.

    **Returns:** a :class:`PhaseMap`.

    **Raises:** `ValueError` on bad input (:func:`check_phase_map_input`), before any solve.
    """
    import time

    lo, hi, blo, bhi, axis = check_phase_map_input(Kr_bar, beta0_range, gamma_range, beta_n_range, num_beta0,
                                                   num_beta_n, criticality_samples, start_beta0)
    K = float(Kr_bar)
    timings = {}
    t = time.perf_counter()
    crit = []
    if criticality_samples:
        csh = default_criticality_shooting(K)
        for b in np.linspace(lo, hi, criticality_samples):
            for family in ("ridge", "centerline"):
                c = circle_criticality(RingParameters(K, float(b), 0.0), family, N, csh)
                crit.append(dict(beta0=float(b), **c.to_dict()))
    timings["criticality"] = time.perf_counter() - t

    t = time.perf_counter()
    s = min(max(float(start_beta0), lo), hi)
    sub_r = [c["beta0"] for c in crit if c["family"] == "ridge" and c["criticality"] == "subcritical"]
    ridge = family_boundary(K, "ridge", lo, hi, list(dict.fromkeys([s, hi, *sub_r[::-1]])), shooting, max_points)
    timings["ridge_folds"] = time.perf_counter() - t

    t = time.perf_counter()
    sub_c = [c["beta0"] for c in crit if c["family"] == "centerline" and c["criticality"] == "subcritical"]
    if sub_c:
        centerline = family_boundary(K, "centerline", lo, hi, sub_c, shooting, max_points)
    else:
        why = ("supercritical at every sampled beta0 (a2)" if crit else
               "assumed supercritical (no criticality samples)")
        centerline = _supercritical("centerline", lo, hi, why)
    timings["centerline_folds"] = time.perf_counter() - t

    if axis == "gamma":
        gamma = np.linspace(float(gamma_from_beta0(lo)), float(gamma_from_beta0(hi)), num_beta0)
        beta0 = np.array(beta0_from_gamma(np.clip(gamma, 1e-300, 2 * math.pi - 1e-12)))
        beta0[0], beta0[-1] = lo, hi
    else:
        beta0 = np.linspace(lo, hi, num_beta0)
        gamma = np.asarray(gamma_from_beta0(beta0))
    beta_n = np.linspace(blo, bhi, num_beta_n)
    thr_r, thr_c = np.asarray(ridge_threshold(K, beta0, N)), np.asarray(centerline_threshold(K, beta0, N))
    return PhaseMap(
        Kr_bar=K, axis=axis, beta0=beta0, gamma=gamma, beta_n=beta_n,
        labels=region_labels(K, beta0, beta_n, ridge, centerline),
        ridge_threshold=thr_r, centerline_threshold=thr_c,
        transition=np.asarray(transition_beta_n(K, beta0)),
        ridge_edge=ridge.edge(K, beta0, thr_r), centerline_edge=centerline.edge(K, beta0, thr_c),
        centerline_end=centerline_end(K, beta0), ridge=ridge, centerline=centerline,
        criticality=tuple(crit), timings=timings)


def diagram_check(pm: PhaseMap, diagram) -> dict:
    """The map's claims at the diagram's `beta0` against the diagram's stability verdicts
    (:func:`scenes.ring_diagram.ring_diagram` with a stability grid, `n = 2`).

    **Returns:** a dict: `circle` (the discrete circle's stable interval against the
    closed-form thresholds), and per branch `ridge_n2`, `centerline_n2` the `beta_n` span of
    its resolved stable points and of its resolved unstable points, next to the map's edge
    (fold or threshold) and end, and the points whose verdict contradicts the map: a
    stable point where the map has no stable state of that family, and (ridge) an unstable
    point outside the leg between threshold and fold.
    """
    b0, K = float(diagram.params.beta0), pm.Kr_bar
    thr = dict(ridge=float(ridge_threshold(K, b0, N)), centerline=float(centerline_threshold(K, b0, N)))
    out = dict(beta0=b0)
    ci = diagram.circle_stable_interval
    out["circle"] = dict(diagram=None if ci is None else [float(ci[0]), float(ci[1])],
                         closed_form=[thr["ridge"], thr["centerline"]])
    for name, fam in (("ridge_n2", pm.ridge), ("centerline_n2", pm.centerline)):
        try:
            br = diagram.branch(name)
        except KeyError:
            continue
        stab = diagram.stability[[b.name for b in diagram.branches].index(name)]
        edge = float(fam.edge(K, np.array([b0]))[0])
        end = -BETA_N_MAX if fam.family == "ridge" else float(min(centerline_end(K, b0), BETA_N_MAX))
        bn, ok = np.asarray(br.beta_n), np.asarray(stab.resolved, dtype=bool)
        stable = ok & (np.asarray(stab.num_unstable) == 0)
        unstable = ok & ~stable
        side = STABLE_SIDE[fam.family]  # ridge: stable below the edge; centerline: above
        claimed = (bn < edge) if side > 0 else ((bn > edge) & (bn < end))
        leg = (bn > min(edge, thr[fam.family]) - 1e-12) & (bn < max(edge, thr[fam.family]) + 1e-12)
        span = lambda m: [float(bn[m].min()), float(bn[m].max())] if m.any() else None
        out[name] = dict(map_edge=edge, map_end=end, threshold=thr[fam.family], stable_span=span(stable),
                         unstable_span=span(unstable), num_resolved=int(ok.sum()),
                         stable_outside_map=[float(x) for x in bn[stable & ~claimed]],
                         unstable_outside_leg=[float(x) for x in bn[unstable & ~leg]])
    return out
