"""Batched maps over (Kr_bar, beta0) (bistrip_jax/maps): numeric thresholds from the exact
Jacobian vs the closed forms, vmap vs a Python loop, failures flagged (NaN + status), the
2-device sharded run vs the 1-device run, tile resume, and the ridge bistability window
at the default scene vs the single-branch route."""

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

from bistrip_jax.analysis import centerline_threshold, ridge_threshold, threshold_map
from bistrip_jax.cli.main import main
from bistrip_jax.cli.map import TileStore
from bistrip_jax.maps import (
    NumericThresholds,
    numeric_threshold_map,
    point_thresholds_loop,
    status,
)

from .helpers import DEFAULT_SCENE

R, code_of = status.RESULTS, status.to_code

# a 3 x 3 grid with points whose thresholds leave (-pi/2, pi/2): Kr_bar = 10, beta0 = 1.2
# has centerline 2.10 (no root in the bounds); tiles of 4 points -> 3 tiles, the last padded
KR = np.array([10.0, 155.0, 1e4])
B0 = np.array([0.2, 0.535, 1.2])
N = np.array([2, 3])
TILE = 4
#: bisection stops at |interval| < 1e-12 and |f / slope| < 1e-12 (f divided by its secant
#: slope, so both are radians of beta_n); round-off in the 17 x 17 determinant moves the
#: root by ~1e-13 (measured max 4e-13 on this grid): 1e-10 is a safe bound, and far below
#: any discretisation effect (there is none: the Jacobian is exact)
TOL = 1e-10


@pytest.fixture(scope="module")
def numeric():
    return numeric_threshold_map(KR, B0, N, tile_size=TILE)


def test_numeric_thresholds_equal_closed_form(numeric):
    """Where the closed form (eq:RidgeModeCriterion, eq:centerlineModeCriterion) lies in
    the searched bounds, the root of the exact-Jacobian test function is solved and equal
    to it; where it lies outside, the point says `no_bracket` and holds NaN."""
    r, c, _ = threshold_map(KR[:, None, None], B0[None, :, None], N[None, None, :])
    for fam, closed in (("ridge", np.asarray(r)), ("centerline", np.asarray(c))):
        got, code = numeric[fam], numeric[f"{fam}_status"]
        inside = np.abs(closed) < math.pi / 2 - 1e-6
        assert np.all(code[inside] == code_of(R.solved)), code
        np.testing.assert_allclose(got[inside], closed[inside], rtol=0, atol=TOL)
        assert np.all(code[~inside] == code_of(R.no_bracket)) and np.all(np.isnan(got[~inside]))
    assert (np.abs(np.asarray(c)) > math.pi / 2).any()  # the grid exercises no_bracket
    assert numeric["info"]["num_tiles"] == 3 and numeric["info"]["computed"] == [0, 1, 2]


def test_map_statuses_extend_the_continuation_stops():
    """The map layer of the result family: `maps.RESULTS` extends `continuation.RESULTS`
    (a promoted stop equals the map's member of the same name, with its message), the
    stored integers are fixed by name (tiles and NPZ files keep their meaning), and the
    kernels' `RESULTS.where` chains run under jit and vmap."""
    from bistrip_jax.continuation import RESULTS

    assert issubclass(R, RESULTS)
    assert R.promote(RESULTS.p_bound) == R.p_bound and R[R.p_bound] == RESULTS[RESULTS.p_bound]
    with pytest.raises(ValueError):
        RESULTS.p_bound == R.p_bound  # noqa: B015 (a parent's item must be promoted first)
    assert [code_of(getattr(R, name)) for name in status.NAMES] == list(range(len(status.NAMES)))
    assert code_of(R.solved) == 0 and code_of(R.fold_not_located) == 12 and code_of(R.p_bound) == 11
    for c in range(len(status.NAMES)):
        assert code_of(status.from_code(c)) == c and status.status_message(c) == R[status.from_code(c)]
    with pytest.raises(ValueError, match="status code"):
        status.from_code(len(status.NAMES))

    def kernel(x):
        stop = R.promote(RESULTS.where(x > 0, RESULTS.p_bound, RESULTS.max_points))
        r = R.where(stop == R.max_points, R.no_fold, stop)
        return code_of(R.where(x > 5, R.solved, r))

    got = jax.jit(jax.vmap(kernel))(np.array([-1.0, 1.0, 6.0]))
    assert [status.status_name(c) for c in got] == ["no_fold", "p_bound", "solved"]
    assert status.count_statuses(np.asarray(got)) == {"solved": 1, "no_fold": 1, "p_bound": 1}


def test_vmap_equals_python_loop(numeric):
    """The vmapped map and a Python loop of the same single-point solver agree (same
    algorithm, batched or not: round-off only)."""
    loop = point_thresholds_loop(KR[:2], B0[1:], N)
    for k in ("ridge", "centerline"):
        np.testing.assert_allclose(loop[k], numeric[k][:2, 1:], rtol=0, atol=1e-14)
        np.testing.assert_array_equal(loop[f"{k}_status"], numeric[f"{k}_status"][:2, 1:])
        np.testing.assert_array_equal(loop[f"{k}_steps"], numeric[f"{k}_steps"][:2, 1:])


FAIL_ALG = NumericThresholds(beta_n_bounds=(-1.0, 0.3), max_steps=3)


def test_forced_failures_are_flagged_not_filled():
    """Bounds that exclude the centerline threshold (0.548 > 0.3 at the default scene)
    and a 3-step bisection budget: the centerline says no_bracket, the ridge (bracketed:
    0.1775 lies in the bounds) says not_converged; both hold NaN, never a number."""
    m = numeric_threshold_map(KR, B0, N, FAIL_ALG, tile_size=TILE)
    i, j = 1, 1  # Kr_bar = 155, beta0 = 0.535
    assert m["ridge_status"][i, j, 0] == code_of(R.not_converged)
    assert m["centerline_status"][i, j, 0] == code_of(R.no_bracket)
    for fam in ("ridge", "centerline"):
        code = m[f"{fam}_status"]
        assert not np.any(code == code_of(R.solved))  # 3 halvings of a scan cell cannot reach 1e-12
        assert np.all(np.isnan(m[fam]))
    assert status.status_name(code_of(R.not_converged)) == "not_converged"
    assert "did not converge" in status.status_message(m["ridge_status"][i, j, 0])


def test_bad_input_raises():
    with pytest.raises(ValueError, match="Kr_bar"):
        numeric_threshold_map([-1.0], [0.5], [2])
    with pytest.raises(ValueError, match="beta0"):
        numeric_threshold_map([1.0], [2.0], [2])
    with pytest.raises(ValueError, match="n"):
        numeric_threshold_map([1.0], [0.5], [1])
    with pytest.raises(ValueError, match="beta_n_bounds"):
        NumericThresholds(beta_n_bounds=(1.0, 0.0))
    with pytest.raises(ValueError, match="tile_size"):
        numeric_threshold_map([1.0], [0.5], [2], tile_size=0)


#: the prologue of every 2-device script: 2 forced host devices, set before JAX starts
_TWO_DEVICES = textwrap.dedent("""
    import os, sys
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    import jax, numpy as np
    import bistrip_jax
    assert len(jax.devices()) == 2, jax.devices()
""")


def run_on_two_devices(body, tmp_path, timeout=300):
    """Run `body` (Python source; it saves its arrays with ``np.savez(sys.argv[1], ...)``)
    after :data:`_TWO_DEVICES` in a fresh interpreter (the device count is fixed when
    JAX starts, so it cannot change in this process); returns the saved arrays."""
    out = tmp_path / "two.npz"
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    p = subprocess.run([sys.executable, "-c", _TWO_DEVICES + textwrap.dedent(body), str(out)],
                       capture_output=True, text=True, env=env, timeout=timeout, check=False)
    assert p.returncode == 0, p.stderr[-3000:]
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def test_two_device_sharded_run_equals_one_device(numeric, tmp_path):
    """With 2 (host) devices the map is sharded over both (the output's sharding spans 2
    devices) and equals the 1-device map of this process exactly (same per-point
    program)."""
    assert len(jax.devices()) == 1 and numeric["info"]["num_devices"] == 1
    two = run_on_two_devices(f"""
        from bistrip_jax.maps import numeric_threshold_map
        m = numeric_threshold_map(np.array({KR.tolist()}), np.array({B0.tolist()}),
                                  np.array({N.tolist()}), tile_size={TILE})
        info = m.pop("info")
        np.savez(sys.argv[1], num_devices=info["num_devices"], **m)
    """, tmp_path)
    assert int(two["num_devices"]) == 2
    for k in ("ridge", "centerline", "ridge_status", "centerline_status", "ridge_steps"):
        np.testing.assert_array_equal(two[k], numeric[k])


class _Interrupt(Exception):
    pass


def test_tiles_resume_and_changed_settings_recompute(numeric, tmp_path):
    """An interrupted scan keeps its finished tiles; the rerun loads them and computes
    only the rest, and gives the same arrays as an uninterrupted run; a deleted tile is
    recomputed alone; changed settings reuse nothing."""
    store = TileStore(tmp_path / "tiles")

    def stop_after_first(i, total, loaded):
        if i == 0:
            raise _Interrupt

    with pytest.raises(_Interrupt):
        numeric_threshold_map(KR, B0, N, tile_size=TILE, store=store, on_tile=stop_after_first)
    assert len(store.saved) == 1
    again = numeric_threshold_map(KR, B0, N, tile_size=TILE, store=store)
    assert again["info"]["loaded"] == [0] and again["info"]["computed"] == [1, 2]
    for k in ("ridge", "centerline", "ridge_status", "centerline_status"):
        np.testing.assert_array_equal(again[k], numeric[k])
    key = again["info"]["store_key"]
    store.path(key, 2).unlink()
    third = numeric_threshold_map(KR, B0, N, tile_size=TILE, store=store)
    assert third["info"]["loaded"] == [0, 1] and third["info"]["computed"] == [2]
    np.testing.assert_array_equal(third["ridge"], numeric["ridge"])
    # other settings (bounds, step budget): a new key, nothing loaded, other results
    other = numeric_threshold_map(KR, B0, N, FAIL_ALG, tile_size=TILE, store=store)
    assert other["info"]["loaded"] == [] and other["info"]["store_key"] != key
    assert np.all(np.isnan(other["ridge"]))
    # a tile file saved under another key is refused even at the same path
    assert store.load("0" * 64, 0) is None


def test_cli_numeric_map(capsys, tmp_path, monkeypatch):
    """``bistrip map --numeric --json``: files, counts of every status, NaN exactly where
    not solved, agreement with the closed form; a rerun loads every tile."""
    monkeypatch.setenv("BISTRIP_JAX_CACHE", "off")
    argv = ["map", "--num-Kr", "3", "--num-beta0", "3", "--n-max", "3", "--numeric",
            "--numeric-num-Kr", "3", "--numeric-num-beta0", "3", "--tile-size", str(TILE),
            "--out", str(tmp_path / "m"), "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    num = summary["numeric"]
    assert set(num["files"]) == {"png", "npz", "json"}
    assert set(summary["files"]) == {"png", "npz", "json"}  # the closed-form map, unchanged
    for fam in ("ridge", "centerline"):
        assert sum(num["counts"][fam].values()) == 3 * 3 * 2
        assert num["max_abs_diff_closed_form"][fam] < TOL
    with np.load(num["files"]["npz"]) as z:
        d = {k: z[k] for k in z.files}
    for fam in ("ridge", "centerline"):
        solved = d[f"{fam}_status"] == code_of(R.solved)
        assert np.all(np.isfinite(d[fam][solved])) and np.all(np.isnan(d[fam][~solved]))
    assert Path(num["files"]["png"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert num["tiles"]["computed"] == [0, 1, 2]
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["numeric"]["tiles"]["loaded"] == [0, 1, 2]


# ------------------------------------------------------------------ the window map (slow)


@pytest.mark.slow
def test_window_map_default_scene_matches_single_branch(capsys):
    """The ridge window at the default scene (32 segments x 8 Tsit5 steps): the
    threshold equals the closed form (1e-10, as above); the fold equals the one located
    on the host-side branch of scenes.ring.follow_branch with the same discretisation
    (both are zeros of dp/ds along the branch from bordered solves; they differ only by
    the location tolerances, 1e-7 in arclength here, so ~1e-13 in beta_n: 1e-7 allows
    for the Newton tolerance 1e-8 of the correctors), and the paper's 0.196 to its three
    digits.  A second point (beta0 = 0.1, threshold searched in (0, 1.5) only: its ridge
    threshold is -0.0009) is flagged threshold_failed with NaN."""
    from bistrip_jax.base_state import RingParameters
    from bistrip_jax.maps import WindowSettings, window_map
    from bistrip_jax.scenes import _ring as ring
    from bistrip_jax.solvers import Shooting

    sh = Shooting(num_segments=32, steps_per_segment=8)
    win = WindowSettings(shooting=sh, num_points=16)
    m = window_map([DEFAULT_SCENE["Kr_bar"]], [0.1, DEFAULT_SCENE["beta0"]], win,
                   NumericThresholds(beta_n_bounds=(0.0, 1.5)), tile_size=2)
    assert m["status"].tolist() == [[code_of(R.threshold_failed), code_of(R.solved)]], m["status"]
    assert np.isnan(m["fold"][0, 0]) and np.isnan(m["threshold"][0, 0])
    thr, fold = float(m["threshold"][0, 1]), float(m["fold"][0, 1])
    assert abs(thr - float(ridge_threshold(155.0, 0.535, 2))) < TOL
    p = RingParameters(beta_n=0.535, **DEFAULT_SCENE)
    bp = next(b for b in ring.circle_bifurcations(p, sh, (0.0, 0.4), ns=(2,)) if b.family == "ridge")
    br = ring.follow_branch(bp, p, sh, ring.default_algorithm(sh, detection=dict(branch_points=False),
                                                              max_points=12))
    with capsys.disabled():
        print(f"\nwindow map: threshold {thr:.10f}, fold {fold:.8f}; follow_branch fold "
              f"{br.folds[0]:.8f}; mu at fold {float(m['fold_mu'][0, 1]):.1e}")
    assert abs(fold - br.folds[0]) < 1e-7
    assert abs(fold - 0.196) < 5e-4
    assert abs(float(m["fold_mu"][0, 1])) < 1e-5  # mu ~ 0: a true solution
    assert abs(float(m["width"][0, 1]) - (fold - thr)) < 1e-15


@pytest.mark.slow
def test_window_map_step_budget_too_small_is_flagged():
    """Three continuation rows cannot reach the fold (it needs ~6 at these steps): the
    point says no_fold and holds NaN, with its threshold still reported."""
    from bistrip_jax.maps import WindowSettings, window_map
    from bistrip_jax.solvers import Shooting

    win = WindowSettings(shooting=Shooting(num_segments=32, steps_per_segment=8), num_points=3)
    m = window_map([155.0], [0.535], win, tile_size=1)
    assert int(m["status"][0, 0]) == code_of(R.no_fold)
    assert np.isnan(m["fold"][0, 0]) and np.isnan(m["width"][0, 0])
    assert abs(float(m["threshold"][0, 0]) - float(ridge_threshold(155.0, 0.535, 2))) < TOL


def test_cli_window_route_must_be_known(tmp_path, capsys):
    # argparse rejects it before anything is computed or written (exit status 2)
    assert main(["map", "--window", "--window-route", "bisection", "--out", str(tmp_path / "m")]) == 2
    assert "window-route" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()


def test_cli_window_workers_must_be_positive(tmp_path, capsys):
    # checked with the other window options, before the map or any file is written
    assert main(["map", "--window", "--workers", "0", "--num-Kr", "2", "--num-beta0", "2",
                 "--out", str(tmp_path / "m")]) == 2
    assert "--workers" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()


def test_centerline_import_used():
    # the closed forms used above are the library's (sanity of the grid's regimes)
    assert float(centerline_threshold(10.0, 1.2, 2)) > math.pi / 2


@pytest.mark.slow
@pytest.mark.parametrize("route", ["per-point", "folds"])
def test_cli_window_map(capsys, tmp_path, monkeypatch, route):
    """``bistrip map --window --json`` on one point (the default scene), by either route:
    files, counts, the fold in the NPZ equals the paper's 0.196 to its digits; a rerun
    loads the tile (the row)."""
    monkeypatch.setenv("BISTRIP_JAX_CACHE", "off")
    argv = ["map", "--num-Kr", "3", "--num-beta0", "3", "--window", "--window-Kr", "155", "155",
            "--window-beta0", "0.535", "0.535", "--window-num", "1", "1", "--window-route", route,
            "--out", str(tmp_path / "m"), "--json"]
    assert main(argv) == 0
    w = json.loads(capsys.readouterr().out)["window"]
    assert w["route"] == route
    assert w["counts"] == {"solved": 1} and set(w["files"]) == {"png", "npz", "json"}
    with np.load(w["files"]["npz"]) as z:
        assert abs(float(z["fold"][0, 0]) - 0.196) < 5e-4
    assert main(argv) == 0
    assert json.loads(capsys.readouterr().out)["window"]["tiles"]["loaded"] == [0]


# ------------------------------------------------- the window map on 2 devices (CPU route)

#: a cheap stand-in for the window kernel with its control flow: a while loop (Newton for
#: the cube root of `a`) around a LAPACK solve, one point per call
_TOY_KERNEL = textwrap.dedent("""
    import jax.numpy as jnp
    from jax import lax

    def toy_kernel(a, b, extras):
        A = extras * jnp.eye(3) + b

        def step(c):
            x, k = c
            return x - (x**3 - a) / (3 * x**2), k + 1

        x, k = lax.while_loop(lambda c: (jnp.abs(c[0]**3 - a) > 1e-13 * a) & (c[1] < 100),
                              step, (1.0 + a, 0))
        return dict(root=x, steps=k, sol=jnp.linalg.solve(A, jnp.full(3, x)))
""")


def test_serial_sharding_two_devices_equals_one_device(tmp_path):
    """The window map's CPU route (`sharded_vmap(serial=True)`: vmap over the devices,
    `lax.map` over each device's points) on 2 devices: sharded over both, equal bitwise
    to the 1-device run (same per-point program), roots equal to `a**(1/3)` (Newton
    stops at a relative residual 1e-13, so the root is within ~4e-14 relative; 1e-12
    allows for round-off) and 5 points (odd: padded to 6) all returned."""
    from bistrip_jax.maps._sharding import sharded_vmap

    scope = {}
    exec(_TOY_KERNEL, scope)  # noqa: S102  (the same source runs in the subprocess)
    a = np.array([0.5, 2.0, 8.0, 27.0, 1e3])
    b = np.linspace(0.0, 0.4, a.size)
    one, nd = sharded_vmap(scope["toy_kernel"], (a, b), 4.0, serial=True)
    assert nd == 1
    two = run_on_two_devices(_TOY_KERNEL + textwrap.dedent(f"""
        from bistrip_jax.maps._sharding import sharded_vmap
        out, nd = sharded_vmap(toy_kernel, (np.array({a.tolist()}), np.array({b.tolist()})),
                               4.0, serial=True)
        np.savez(sys.argv[1], num_devices=nd, **out)
    """), tmp_path, timeout=120)
    assert int(two["num_devices"]) == 2
    for k in ("root", "steps", "sol"):
        assert two[k].shape[0] == a.size
        np.testing.assert_array_equal(two[k], one[k])
    np.testing.assert_allclose(one["root"], np.cbrt(a), rtol=1e-12, atol=0)


#: the smallest discretisation that resolves the window at these points: 16 x 8 (measured:
#: 8 segments, or Kr_bar <= 20, stop on |mu| > 1e-4 before the fold; 16 x 8 stops so at
#: Kr_bar = 155, see docs/maps.md)
WINDOW_KR = np.array([80.0, 100.0])
WINDOW_B0 = np.array([0.535])


@pytest.mark.slow
def test_window_map_two_devices_equals_one_device(tmp_path, capsys):
    """The window map on a 2 x 1 grid, 16 x 8, sharded over 2 host devices (one point
    each, the CPU route of `batch="serial"`), equals the 1-device map of this process:
    statuses, fold rows, continuation and Newton step counts exactly; the values to
    round-off (measured: thresholds differ by 3.9e-16, folds by 1.1e-16; presumably the
    numeric map of step 1, batched 2 points on 1 device vs 1 per device on 2; 1e-12 is
    that map's round-off bound (TOL above: ~1e-13), 1e-10 for the folds, which start
    from those thresholds and are located to ~1e-13 in beta_n).  Its thresholds equal the
    closed form eq:RidgeModeCriterion (1e-10, as above) and its folds the ones located
    on the host-side branch of scenes.ring.follow_branch at the same discretisation
    (1e-7, as in the default-scene test above)."""
    import time

    from bistrip_jax.base_state import RingParameters
    from bistrip_jax.maps import WindowSettings, window_map
    from bistrip_jax.scenes import _ring as ring
    from bistrip_jax.solvers import Shooting

    sh = Shooting(num_segments=16, steps_per_segment=8)
    win = WindowSettings(shooting=sh, num_points=16)
    t0 = time.perf_counter()
    one = window_map(WINDOW_KR, WINDOW_B0, win, tile_size=2)
    t_one = time.perf_counter() - t0
    # on CPU the points of a device run one at a time (the batched route deadlocked, also
    # once with one OpenBLAS thread: docs/maps.md, CPU batching)
    assert one["info"]["num_devices"] == 1
    assert one["info"]["batch"] == "serial"
    two = run_on_two_devices(f"""
        import time
        from bistrip_jax.maps import WindowSettings, window_map
        from bistrip_jax.solvers import Shooting
        win = WindowSettings(shooting=Shooting(num_segments=16, steps_per_segment=8),
                             num_points=16)
        t0 = time.perf_counter()
        m = window_map(np.array({WINDOW_KR.tolist()}), np.array({WINDOW_B0.tolist()}), win,
                       tile_size=2)
        seconds = time.perf_counter() - t0
        info = m.pop("info")
        np.savez(sys.argv[1], num_devices=info["num_devices"], seconds=seconds, **m)
    """, tmp_path, timeout=1800)
    closed = np.asarray(ridge_threshold(WINDOW_KR[:, None], WINDOW_B0[None, :], 2))
    folds = []
    for kr in WINDOW_KR:
        p = RingParameters(Kr_bar=float(kr), beta0=float(WINDOW_B0[0]), beta_n=float(WINDOW_B0[0]))
        bp = next(b for b in ring.circle_bifurcations(p, sh, (0.0, 0.4), ns=(2,))
                  if b.family == "ridge")
        br = ring.follow_branch(bp, p, sh, ring.default_algorithm(sh, detection=dict(branch_points=False),
                                                                  max_points=16))
        folds.append(br.folds[0])
    with capsys.disabled():
        print(f"\nwindow map 2 x 1, 16 x 8: 1 device {t_one:.1f} s, 2 devices "
              f"{float(two['seconds']):.1f} s (cold); folds {one['fold'][:, 0].tolist()}, "
              f"2 - 1 device: threshold {np.max(np.abs(two['threshold'] - one['threshold'])):.1e}, "
              f"fold {np.max(np.abs(two['fold'] - one['fold'])):.1e}; "
              f"follow_branch {folds}; |threshold - closed form| "
              f"{np.max(np.abs(one['threshold'] - closed)):.1e}")
    assert int(two["num_devices"]) == 2
    for k in ("status", "fold_index", "num_valid", "newton_steps", "threshold_status"):
        np.testing.assert_array_equal(two[k], one[k])
    np.testing.assert_allclose(two["threshold"], one["threshold"], rtol=0, atol=1e-12)
    for k in ("fold", "width", "fold_mu"):
        np.testing.assert_allclose(two[k], one[k], rtol=0, atol=1e-10)
    assert np.all(one["status"] == code_of(R.solved)), one["status"]
    np.testing.assert_allclose(one["threshold"], closed, rtol=0, atol=TOL)
    np.testing.assert_allclose(one["fold"][:, 0], folds, rtol=0, atol=1e-7)
