"""`scenes.ring_diagram`: the diagram as a library call (no CLI, no files), its resume from
a store, its cancellation, and its settings' checks; the CLI's pictures of the same small
diagram (drawn as each branch is handed over)."""

import signal
import threading
import time

import numpy as np
import pytest

from bistrip_jax import analysis
from bistrip_jax.base_state import RingParameters
from bistrip_jax.scenes._ring import RingBranch
from bistrip_jax.scenes._ring_diagram import (
    DiagramSettings,
    MemoryStore,
    RingBranchStability,
    diagram_shootings,
    ring_diagram,
)
from bistrip_jax.solvers import Shooting

PARAMS = RingParameters(155.0, 0.535, 0.535)  # the default scene (sec. 7)


def _settings(**kw):
    """A small diagram: the ridge branch n = 2 on 16 x 8 Dopri8 steps, 4 points, one
    discretisation, the stability on 16 cells."""
    shooting, refine = diagram_shootings(segments=16, refine_steps=0)
    return DiagramSettings(**dict(dict(families=("ridge",), ns=(2,), shooting=shooting, refine=refine, max_points=4,
                                       stability_grid=16, workers=1), **kw))


class Recorder:
    """`progress` and `log` of `ring_diagram`: every update of every bar, every log line."""

    def __init__(self, on_update=None):
        self.updates, self.lines, self.closed, self.on_update = {}, [], [], on_update

    def __call__(self, name, total):
        self.updates[name] = []
        recorder = self

        class Handle:
            def update(self, done, beta_n=None):
                recorder.updates[name].append((done, beta_n))
                if recorder.on_update is not None:
                    recorder.on_update(name, done)

            def close(self):
                recorder.closed.append(name)

        return Handle()

    def log(self, message):
        self.lines.append(message)


def _assert_same_branch(a: RingBranch, b: RingBranch):
    (xa, ma), (xb, mb) = a.to_record(), b.to_record()
    assert ma == mb and xa.keys() == xb.keys()
    for k in xa:
        np.testing.assert_array_equal(xa[k], xb[k], err_msg=k)


def test_diagram_through_the_library_resumes_from_its_store():
    """A diagram computed by `ring_diagram` alone, into a `MemoryStore`; the same call again
    takes every piece from the store: no bar opened, no point computed, equal results."""
    store, rec = MemoryStore(), Recorder()
    settings = _settings()
    handed = []  # (thread, branch, the bars opened by then) of every on_branch call

    def on_branch(branch):
        handed.append((threading.current_thread(), branch, sorted(rec.updates)))

    d = ring_diagram(PARAMS, settings, store=store, progress=rec, log=rec.log, on_branch=on_branch)
    assert [b.name for b in d.branches] == ["ridge_n2"] and d.loaded == ()
    # the finished branch handed over once, from its worker, before its stability began
    assert [(b, bars) for _, b, bars in handed] == [(d.branches[0], ["ridge_n2"])]
    assert handed[0][0] is not threading.current_thread()
    (bp,), (b,), (stab,) = d.bifurcations, d.branches, d.stability
    # the circle's branch point from the exact Jacobian vs the closed form
    # eq:RidgeModeCriterion (Brent's method to 1e-13; both in float64)
    assert abs(bp.beta_n - analysis.ridge_threshold(155.0, 0.535, 2)) < 1e-9 and bp.null_dim == 2
    assert b.bifurcation == bp.beta_n and len(b.beta_n) == 4 and not b.refined.any()
    # the ridge branch is planar (sec. 5.6): no twist, beta modulated
    assert np.all(b.I_c < 1e-10) and np.all(b.I_r > 1e-3)
    # every point computed and reported once: 4 branch points (with their beta_n), 4 stability points
    assert [done for done, _ in rec.updates["ridge_n2"]] == [1, 2, 3, 4]
    np.testing.assert_array_equal([bn for _, bn in rec.updates["ridge_n2"]], b.beta_n)
    assert rec.updates["ridge_n2_stability"][-1] == (4, None)
    assert sorted(rec.closed) == ["ridge_n2", "ridge_n2_stability"]
    assert stab.num_unstable.shape == (4,) and stab.eigenvalues.shape == (4, 4)
    np.testing.assert_array_equal(stab.stable, (stab.num_unstable == 0) & stab.polished)
    np.testing.assert_array_equal(stab.abs_mu, np.abs(b.mu))
    np.testing.assert_array_equal(stab.resolved, stab.polished & (np.abs(b.mu) <= 1e-6))
    # the pieces in the store, under the settings they were computed with
    assert sorted(store.pieces) == ["circle_stability", "ridge_n2", "ridge_n2_stability"]
    assert store.pieces["circle_stability"][1]["settings"] == settings.stability_record(PARAMS)
    assert store.pieces["ridge_n2"][1]["settings"] == settings.record(PARAMS)
    assert store.pieces["ridge_n2_stability"][1]["settings"] == settings.stability_record(PARAMS)
    assert store.load("ridge_n2", _settings(max_points=3).record(PARAMS)) is None  # other settings: not reused
    summary = d.summary()
    assert summary["branches"][0]["num_points"] == 4 and summary["settings"] == settings.record(PARAMS)
    assert summary["branches"][0]["stability"]["num_unstable"] == stab.num_unstable.tolist()
    assert {"circle", "ridge_n2", "ridge_n2_stability", "branches_wall"} <= set(d.timings)

    again, handed = Recorder(), []
    d2 = ring_diagram(PARAMS, settings, store=store, progress=again, log=again.log, on_branch=on_branch)
    assert again.updates == {} and d2.loaded == ("circle_stability", "ridge_n2", "ridge_n2_stability")
    # the circle's interval taken back, not found again
    assert d2.circle_stable_interval == d.circle_stable_interval and "circle_stability: loaded (finished earlier)" in again.lines
    assert [b for _, b, _ in handed] == [d2.branches[0]]  # a branch taken from the store is handed over too
    assert "ridge_n2: loaded (finished earlier)" in again.lines
    assert "ridge_n2" not in d2.timings  # nothing followed
    _assert_same_branch(d2.branches[0], b)
    for k in RingBranchStability.ARRAYS:
        np.testing.assert_array_equal(getattr(d2.stability[0], k), getattr(stab, k), err_msg=k)
    s1, s2 = summary, d2.summary()
    for k in ("wall_time_s", "timings_s"):
        s1.pop(k), s2.pop(k)
    assert s1 == s2


def test_the_cli_draws_each_branch_as_it_is_handed_over_and_raises_a_failed_picture(tmp_path, monkeypatch, capsys):
    """`bistrip diagram` with pictures on the small diagram above: its branch's pictures
    (the `beta` profiles, the 3-D picture) are queued when the branch is handed over
    (`on_branch`, above) and drawn on the drawing thread, like the diagram's; every picture
    is a PNG listed in `diagram.json`; a picture that fails raises its error from the
    command instead of leaving a file out (here the 3-D picture, replaced by one that
    raises)."""
    import json

    from bistrip_jax import plotting
    from bistrip_jax.cli import main as cli

    args = ["diagram", "--segments", "16", "--refine-steps", "0", "--max-points", "4", "--families", "ridge",
            "--stability-grid", "16", "--workers", "1"]
    drawn = []
    real = plotting.plot_solution_3d
    monkeypatch.setattr(plotting, "plot_solution_3d",
                        lambda *a, **k: drawn.append(threading.current_thread().name) or real(*a, **k))
    assert cli.main([*args, "--out", str(tmp_path / "d")]) == 0
    summary = json.loads((tmp_path / "d" / "diagram.json").read_text())
    names = {"diagram", "beta_profiles_ridge_n2", "solution_ridge_n2"}
    assert names <= set(summary["files"]) and drawn == ["pictures"]
    for name in names:
        assert (tmp_path / "d" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    def broken(*a, **k):
        raise RuntimeError("no 3-D picture")

    monkeypatch.setattr(plotting, "plot_solution_3d", broken)
    with pytest.raises(RuntimeError, match="no 3-D picture"):
        cli.main([*args, "--out", str(tmp_path / "e")])
    capsys.readouterr()


def test_the_step_compiles_once_beside_the_circle_and_the_branches_run_it():
    """The continuation step compiles on the side thread while the calling thread finds the
    circle's bifurcation points (`prepare_continuation`), and both branches, on two
    workers, run that program: across the diagram `_step` compiles once, on that thread
    (a discretisation no other test of this file uses, so that it compiles here; the tests
    run without the caches, where nothing else keeps two threads from compiling it at once)."""
    import jax

    compiled = []

    def listener(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration" and kw.get("fun_name") == "jit(_step)":
            compiled.append(threading.current_thread().name)

    shooting, _ = diagram_shootings(segments=12, refine_steps=0)
    settings = _settings(families=("ridge", "centerline"), shooting=shooting, max_points=3, stability_grid=0,
                         workers=2)
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        d = ring_diagram(PARAMS, settings)
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
    assert [len(b.beta_n) for b in d.branches] == [3, 3]
    assert compiled == ["side-work"]
    # the circle's stable interval, found on that thread too, is not computed without a grid
    assert d.circle_stable_interval is None


@pytest.mark.slow  # a second diagram compiled: ~15 s on 2 cores
def test_ctrl_c_stops_the_worker_at_its_next_point():
    """Ctrl-C (SIGINT to the main thread) once the branch has its first point: the call
    raises `KeyboardInterrupt`, the worker stops at its next point, nothing unfinished is
    stored.  The worker goes on to its next point only once the main thread has taken the
    signal (and half a second more): on a loaded machine (the slow tests of several files
    at once) the main thread can otherwise be scheduled after the worker's next points,
    and the test would measure the scheduler, not the stop."""
    store = MemoryStore()
    taken = threading.Event()

    def on_sigint(signum, frame):  # Python's own handler, which also says it ran
        taken.set()
        raise KeyboardInterrupt

    def interrupt(name, done):
        if done == 1:
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
            assert taken.wait(60), "the main thread did not take the signal"
            time.sleep(0.5)

    rec = Recorder(on_update=interrupt)
    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        with pytest.raises(KeyboardInterrupt):
            ring_diagram(PARAMS, _settings(max_points=40, stability_grid=0), store=store, progress=rec)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert store.pieces == {}
    done = [d for d, _ in rec.updates["ridge_n2"]]
    assert done[-1] <= 2, done  # the point under way when the signal came, at most
    assert rec.closed == ["ridge_n2"]


def test_records_round_trip_and_results_are_read_only():
    e = np.linspace(0.0, 1.0, 3)
    b = RingBranch(family="centerline", n=2, bifurcation=np.float64(0.548), beta_n=e, u=np.zeros((3, 5)), I_r=e,
                   I_c=e, energy=e, beta_min=e, mu=e, s=e, beta=np.zeros((3, 3)), folds=[0.6], end_reason="max points",
                   newton_steps=np.ones(3), covered_circles=[(1.2692, 3)], refined=[0, 0, 1])
    arrays, meta = b.to_record()
    assert meta["covered_circles"] == [{"beta_n": 1.2692, "m": 3}] and meta["num_points"] == 3
    c = RingBranch.from_record(arrays, meta)
    _assert_same_branch(b, c)
    assert c.covered_circles[0].m == 3 and c.folds == (0.6,) and c.refined.dtype == bool
    with pytest.raises(ValueError, match="read-only"):
        c.beta_n[0] = 1.0
    e[0] = 5.0  # the branch holds its own copy
    assert b.beta_n[0] == 0.0
    with pytest.raises(ValueError, match=r"needs \['u'\]"):
        RingBranch.from_record({k: v for k, v in arrays.items() if k != "u"}, meta)


@pytest.mark.parametrize("kw, match", [
    (dict(families=("ridge", "twist")), r"families must be a subset of \('ridge', 'centerline'\)"),
    (dict(ns=(2, 1)), "n must be an integer >= 2"),
    (dict(ns=(2.5,)), "n must be an integer >= 2"),
    (dict(beta_n_bounds=(0.5, 0.1)), "beta_n_bounds must have lo < hi, got lo = 0.5 and hi = 0.1"),
    (dict(beta_n_bounds=(0.1,)), "beta_n_bounds must be two finite numbers"),
    (dict(stability_grid=4), r"stability_grid must be 0 \(off\) or an integer >= 8, got 4"),
    (dict(workers=-1), r"workers must be 0 \(one per CPU\) or an integer >= 1, got -1"),
    (dict(max_points=0), "max_points must be an integer >= 1, got 0"),
    (dict(amplitude=0.0), "amplitude must be a finite, nonzero distance"),
    (dict(refine=Shooting(num_segments=8)), r"refine must have the num_segments of shooting \(32\), got 8"),
])
def test_bad_settings_raise(kw, match):
    with pytest.raises(ValueError, match=match):
        DiagramSettings(**kw)


def test_shootings_of_the_options():
    """The refined discretisation shares the coarse one's programs (more `pieces`) when
    the solver is the same and the steps a multiple; else its own steps."""
    coarse, fine = diagram_shootings()
    assert (coarse.num_segments, coarse.steps_per_segment, fine.steps_per_segment, int(fine.pieces)) == (32, 8, 8, 4)
    _, fine = diagram_shootings(refine_steps=12)
    assert (fine.steps_per_segment, int(fine.pieces)) == (12, 1)
    _, fine = diagram_shootings(refine_solver="tsit5", refine_steps=64)
    assert type(fine.solver).__name__ == "Tsit5" and fine.steps_per_segment == 64
    assert diagram_shootings(refine_steps=0)[1] is None
    with pytest.raises(ValueError, match=r"solver must be one of \['dopri8', 'tsit5'\], got 'rk4'"):
        diagram_shootings(solver="rk4")
    with pytest.raises(ValueError, match=r"refine_steps must be 0 \(off\) or an integer >= 1, got -1"):
        diagram_shootings(refine_steps=-1)
    with pytest.raises(ValueError, match="settings must be a DiagramSettings"):
        ring_diagram(PARAMS, dict(max_points=4))


def test_shared_tasks_run_once_each_keep_their_order_and_never_wait_on_a_busy_pool():
    """`share_tasks` (a worker done with its branch takes part of another's stability):
    each task runs once, in the calling thread or in a free worker; results come back in
    the tasks' order; with every worker busy the calling thread runs them all instead of
    waiting; a task's exception is raised in the calling thread."""
    from concurrent.futures import ThreadPoolExecutor

    from bistrip_jax.scenes._ring_diagram import share_tasks

    def task(k, seconds=0.0, fail=False):
        def run():
            threading.Event().wait(seconds)
            ran.append((k, threading.current_thread().name))
            if fail:
                raise RuntimeError(f"task {k}")
            return k * k
        return run

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="worker") as pool:
        ran = []
        # the first task is the caller's and lasts: the free worker takes the second
        assert share_tasks(pool, [task(1, 0.5), task(2), task(3)]) == [1, 4, 9]
        assert sorted(k for k, _ in ran) == [1, 2, 3]
        assert dict(ran)[1] == "MainThread" and dict(ran)[2].startswith("worker")
        ran = []
        release = threading.Event()
        busy = pool.submit(release.wait)  # the only worker is busy: the caller runs all three
        assert share_tasks(pool, [task(1), task(2), task(3)]) == [1, 4, 9]
        assert [name for _, name in ran] == ["MainThread"] * 3
        release.set()
        busy.result()
        ran = []
        with pytest.raises(RuntimeError, match="task 2"):
            share_tasks(pool, [task(1, 0.5), task(2, fail=True)])
    assert share_tasks(None, [task(4)]) == [16]
