"""`bistrip diagram`: files, JSON summary, and resuming an interrupted run."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

ARGS = ["diagram", "--segments", "32", "--steps-per-segment", "8", "--max-points", "4",
        "--families", "ridge,centerline", "--stability-grid", "32", "--no-plots", "--json"]


def _run(out, cache, wait_for=None, extra=()):
    env = dict(os.environ, BISTRIP_JAX_CACHE=str(cache), MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "bistrip_jax.cli.main", *ARGS, "--out", str(out), *extra]
    if wait_for is None:
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout), r.stderr
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while not (out / "branches" / wait_for).exists():
        assert proc.poll() is None, "finished before it could be interrupted"
        assert time.time() - t0 < 900
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    return None, None


@pytest.mark.slow  # three CLI runs: ~3 min on 2 cores
def test_interrupted_run_resumes_to_the_same_result(tmp_path):
    """Kill a run as soon as its first branch is on disk; the rerun loads that branch
    (says so) and computes the rest; its summary equals an uninterrupted run's.  The
    reference runs the branches on two threads, the interrupted run on one (so that it
    is caught between its branches): the files agree, so the threads change nothing."""
    cache = tmp_path / "cache"
    ref, _ = _run(tmp_path / "ref", cache, extra=("--workers", "2"))
    assert ref["workers"] == 2
    out = tmp_path / "run"
    _run(out, cache, wait_for="ridge_n2.json", extra=("--workers", "1"))
    assert not (out / "branches" / "centerline_n2.json").exists()  # really interrupted
    got, err = _run(out, cache)
    assert "ridge_n2: loaded" in err
    key = lambda b: (b["family"], b["n"])
    for a, b in zip(sorted(ref["branches"], key=key), sorted(got["branches"], key=key)):
        assert key(a) == key(b) and a["num_points"] == b["num_points"] == 4
        np.testing.assert_allclose(a["bifurcation"], b["bifurcation"], rtol=1e-12)
        np.testing.assert_allclose(a["beta_n_range"], b["beta_n_range"], rtol=1e-10)
    for name in ("ridge_n2", "centerline_n2"):
        r = dict(np.load(tmp_path / "ref" / "branches" / f"{name}.npz"))
        g = dict(np.load(out / "branches" / f"{name}.npz"))
        np.testing.assert_allclose(g["I_r"], r["I_r"], rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(g["I_c"], r["I_c"], rtol=1e-9, atol=1e-14)
    # the summary's required keys, per branch
    for b in got["branches"]:
        assert {"family", "n", "bifurcation", "folds", "end_reason"} <= set(b)
    # the ridge branch is planar, the centerline branch twisted (sec. 5.6-5.7)
    r = dict(np.load(out / "branches" / "ridge_n2.npz"))
    c = dict(np.load(out / "branches" / "centerline_n2.npz"))
    assert np.all(r["I_c"] < 1e-10) and np.all(r["I_r"] > 1e-3)
    assert np.all(c["I_c"] > 1e-3)
    assert (out / "branches" / "ridge_n2.csv").read_text().startswith("beta_n,I_r,I_c")
    # stability of every point (discrete energy, 32 cells): the ridge branch is entered on
    # its unstable, subcritical side (1 direction, docs/stability.md), the centerline
    # branch is stable; the circle's stable interval matches the closed forms to the
    # 32-cell grid's error (2.4e-4 and 1.5e-4 measured, docs/stability.md)
    stab = {b["family"]: b["stability"] for b in got["branches"]}
    assert stab["ridge"]["num_unstable"] == [1, 1, 1, 1]
    assert stab["centerline"]["num_unstable"] == [0, 0, 0, 0]
    lo, hi = got["circle_stable_interval"]
    assert abs(lo - 0.1775094294) < 3e-4 and abs(hi - 0.5483824938) < 3e-4


def test_bad_input_exit_2(capsys):
    from bistrip_jax.cli.main import main

    assert main(["diagram", "--families", "twist"]) == 2
    assert "families must be a subset of ('ridge', 'centerline'), got ('twist',)" in capsys.readouterr().err
    assert main(["diagram", "--n", "1"]) == 2
    assert "n must be an integer >= 2" in capsys.readouterr().err
    assert main(["diagram", "--beta0", "2"]) == 2
    assert "beta0 must lie in" in capsys.readouterr().err
    assert main(["diagram", "--workers", "-1"]) == 2
    assert "workers must be 0 (one per CPU)" in capsys.readouterr().err
    assert main(["diagram", "--refine-steps", "-1"]) == 2
    assert "refine_steps must be 0 (off)" in capsys.readouterr().err
    assert main(["diagram", "--beta-n-min", "1", "--beta-n-max", "0"]) == 2
    assert "beta_n_bounds must have lo < hi" in capsys.readouterr().err


def test_plot_marks_a_covered_circle_crossing_apart_from_folds():
    """A branch that passes through the m-covered circle is marked there (a diamond at
    I = 0, on both panels), not with the fold's cross."""
    from bistrip_jax.plotting._diagram import plot_diagram

    bn = np.linspace(0.55, 1.26, 8)
    b = dict(beta_n=bn, I_r=0.01 * np.ones(8), I_c=np.linspace(0.0, 1.0, 8), family="centerline", n=2,
             folds=[], bifurcation=0.5484, covered_circles=[dict(beta_n=1.2692, m=3)])
    fig = plot_diagram({"centerline_n2": b}, [(0.5484, "centerline", 2)], (0.5, 1.3))
    for ax in fig.axes:
        marks = [ln for ln in ax.lines if ln.get_marker() == "D"]
        assert len(marks) == 1 and marks[0].get_xdata()[0] == 1.2692
        assert not [ln for ln in ax.lines if ln.get_marker() == "x"]
        assert any("3-covered circle" in t.get_text() for t in ax.texts)


@pytest.mark.slow  # two CLI runs of the default diagram in new processes: ~95 s on 2 cores
def test_branches_on_two_threads_equal_one_thread(tmp_path):
    """The branches run on worker threads (`--workers`); each branch is computed by the
    same code on its own, so two threads must give the files of one thread bit for bit
    (branches and stability).  Run as separate processes, as a user runs them, sharing
    one cache folder (the second run loads the programs the first exported)."""
    cache = tmp_path / "cache"
    args = ["diagram", "--max-points", "3", "--stability-grid", "16", "--refine-steps", "0", "--no-plots",
            "--json"]
    env = dict(os.environ, BISTRIP_JAX_CACHE=str(cache), MPLBACKEND="Agg")
    summaries = {}
    for w in (2, 1):
        cmd = [sys.executable, "-m", "bistrip_jax.cli.main", *args, "--workers", str(w), "--out",
               str(tmp_path / f"w{w}")]
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, r.stderr
        summaries[w] = json.loads(r.stdout)
    assert summaries[2]["workers"] == 2 and summaries[1]["workers"] == 1
    for name in ("ridge_n2", "centerline_n2", "ridge_n2_stability", "centerline_n2_stability"):
        a, b = (dict(np.load(tmp_path / f"w{w}" / "branches" / f"{name}.npz")) for w in (2, 1))
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"{name}: {k}")
    assert [b["num_points"] for b in summaries[2]["branches"]] == [3, 3]
    # the first run exported its big programs into the cache folder (the second one loaded them)
    assert any(cache.joinpath("exported").glob("*.hlo"))
