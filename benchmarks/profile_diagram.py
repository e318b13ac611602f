"""Where the time of a warm default diagram goes (``docs/profile.md``).

One process, the persistent caches as a previous run left them (run ``bistrip diagram``
once before, or pass ``--runs 2``: the first run warms them and the last is profiled):

- program loading: every compiled program the job gets from JAX (its persistent
  compilation cache or a compilation), counted and timed through `jax.monitoring`, and
  the traced programs of `_export_cache` (loaded / exported);
- the diagram itself (`ring_diagram`, default settings, the CLI's worker count), with
  cProfile in each worker thread: the continuation (`follow_branch`; the calls of the
  compiled continuation step, the host work between them), the stability of the points
  (dense states, sampling, polish) and the circle's interval on the calling thread;
- the plots of the CLI (`bistrip diagram` without `--no-plots`);
- the pieces of one continuation step, each as its own compiled program at a point of
  the ridge branch: the shooting residual, the residual and its Jacobian (the
  variational equations), and the dense solve of the bordered Jacobian.

    python benchmarks/profile_diagram.py [--runs 1] [--workers 0]

Prints the numbers and writes benchmarks/results/profile_diagram.json (not a section of
docs/performance.md: docs/profile.md quotes it).
"""

import argparse
import cProfile
import collections
import importlib
import io
import json
import logging
import re
import os
import pstats
import tempfile
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import bistrip_jax  # noqa: F401  (sets up the persistent compilation cache)
from _provenance import write_record  # noqa: E402  (benchmarks/ is on sys.path)

RESULTS = Path(__file__).parent / "results"

EVENTS = collections.Counter()
DURATIONS = collections.defaultdict(float)
COUNTS = collections.Counter()
_LOCK = threading.Lock()


def _on_event(name, **kw):
    with _LOCK:
        EVENTS[name] += 1


def _on_duration(name, secs, **kw):
    with _LOCK:
        DURATIONS[name] += secs
        COUNTS[name] += 1


jax.monitoring.register_event_listener(_on_event)
jax.monitoring.register_event_duration_secs_listener(_on_duration)

#: the programs the job compiles or loads, by name (`jax_log_compiles` log lines)
PROGRAMS = collections.Counter()


class _CompileLog(logging.Handler):
    def emit(self, record):
        m = re.match(r"Compiling (\S+)", record.getMessage())
        if m:
            with _LOCK:
                PROGRAMS[m.group(1)] += 1


jax.config.update("jax_log_compiles", True)
for _name in ("jax._src.interpreters.pxla", "jax._src.dispatch", "jax._src.pjit", "jax._src.compiler"):
    logging.getLogger(_name).addHandler(_CompileLog())
    logging.getLogger(_name).propagate = False


def _timeit(f, *args, repeat=20):
    jax.block_until_ready(f(*args))  # compile
    t = time.perf_counter()
    for _ in range(repeat):
        jax.block_until_ready(f(*args))
    return (time.perf_counter() - t) / repeat


def step_pieces(diagram):
    """Seconds per call of the pieces of a continuation step at the middle point of the
    ridge n = 2 branch on the coarse discretisation."""
    from bistrip_jax.solvers.shooting import shooting_jacobian, shooting_residual

    b = diagram.branch("ridge_n2")
    k = int(np.flatnonzero(~np.asarray(b.refined))[len(np.flatnonzero(~np.asarray(b.refined))) // 2])
    sh = diagram.settings.shooting
    p = diagram.params.replace(beta_n=float(b.beta_n[k]))
    z = jnp.asarray(b.u[k])
    res = jax.jit(lambda z, p: shooting_residual(z, p, sh, "ridge"))
    jac = jax.jit(lambda z, p: shooting_jacobian(z, p, sh, "ridge"))
    J = jac(z, p)
    n = J.shape[1]
    A = jnp.concatenate([J, jnp.ones((n - J.shape[0], n))], axis=0)  # the bordered (square) matrix
    solve = jax.jit(lambda A, r: jnp.linalg.solve(A, r))
    r = jnp.ones((n,))
    return dict(point_beta_n=float(b.beta_n[k]), unknowns=int(n), jacobian_shape=list(J.shape),
                residual_s=_timeit(res, z, p), residual_and_jacobian_s=_timeit(jac, z, p),
                dense_solve_s=_timeit(solve, A, r))


def _stats(profiles, patterns, top=25):
    """Cumulative seconds and calls of the functions whose `file:name` holds a pattern,
    summed over the worker threads' profiles, and the text of the top functions."""
    st = None
    for pr in profiles:
        st = pstats.Stats(pr) if st is None else st.add(pr)
    out = {}
    for (file, line, name), (cc, nc, tt, ct, callers) in st.stats.items():
        key = f"{os.path.basename(file)}:{name}"
        for label, pat in patterns.items():
            if pat == key:
                out[label] = dict(calls=int(nc), cumulative_s=float(ct), own_s=float(tt))
    buf = io.StringIO()
    st.stream = buf
    st.sort_stats("cumulative").print_stats(top)
    return out, buf.getvalue()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1, help="diagrams in this process; the last one is profiled")
    ap.add_argument("--workers", type=int, default=0)
    a = ap.parse_args()
    from bistrip_jax import DiagramSettings, RingParameters, ring_diagram
    from bistrip_jax import _export_cache
    from bistrip_jax.cli import diagram as cli_diagram
    rd = importlib.import_module("bistrip_jax.scenes._ring_diagram")

    params = RingParameters(155.0, 0.535, 0.535)
    settings = DiagramSettings(workers=a.workers)
    for _ in range(a.runs - 1):
        ring_diagram(params, settings)
    EVENTS.clear(), DURATIONS.clear(), COUNTS.clear()
    export0 = dict(_export_cache.STATS)

    profiles, lock = [], threading.Lock()
    orig_call, orig_interval, orig_warm = rd._Job.__call__, rd._Job.circle_interval, rd._Job.warm_up_stability
    spans = {}

    cpu = {}

    def profiled(self, position, bp):
        pr = cProfile.Profile()
        c0 = time.thread_time()
        pr.enable()
        try:
            return orig_call(self, position, bp)
        finally:
            pr.disable()
            with lock:
                profiles.append(pr)
                cpu[f"{bp.family}_n{bp.n}"] = time.thread_time() - c0

    def timed(name, f):
        def g(self, *args):
            t = time.perf_counter()
            try:
                return f(self, *args)
            finally:
                spans[name] = time.perf_counter() - t
        return g

    rd._Job.__call__ = profiled
    rd._Job.circle_interval = timed("circle_interval", orig_interval)
    rd._Job.warm_up_stability = timed("warm_up_stability", orig_warm)
    PROGRAMS.clear()
    t0, c0 = time.perf_counter(), time.process_time()
    d = ring_diagram(params, settings)
    wall, process_cpu = time.perf_counter() - t0, time.process_time() - c0
    rd._Job.__call__, rd._Job.circle_interval, rd._Job.warm_up_stability = orig_call, orig_interval, orig_warm
    programs = dict(
        events={k: v for k, v in EVENTS.items() if "compil" in k or "cache" in k},
        durations_s={k: v for k, v in DURATIONS.items()}, duration_counts=dict(COUNTS),
        by_name=dict(PROGRAMS.most_common()),
        export_cache={k: _export_cache.STATS[k] - export0.get(k, 0) for k in _export_cache.STATS})
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        drawer = cli_diagram._Drawer(Path(tmp), params, settings)  # the CLI's pictures, on its thread
        for b in d.branches:
            drawer.branch(b)
        drawer.finish(d)
        plots = time.perf_counter() - t
    patterns = {
        "follow_branch": "ring.py:follow_branch",
        "continuation_step_calls": "_export_cache.py:__call__",
        "stability_of_points": "ring_diagram.py:_stability_of_points",
        "solution_states (dense states of the points)": "postprocess.py:solution_states",
        "sample_state": "equilibrium.py:sample_state",
        "polish (_chunked)": "equilibrium.py:_chunked",
        "block_until_ready / host transfers (np.asarray of device arrays)": "array.py:__array__",
    }
    fn, text = _stats(profiles, patterns)
    pieces = step_pieces(d)
    points = sum(len(b.beta_n) for b in d.branches)
    steps = {b.name: dict(points=len(b.beta_n), newton_steps=int(np.sum(b.newton_steps))) for b in d.branches}
    rec = dict(benchmark="profile_diagram", wall_s=wall, process_cpu_s=process_cpu, worker_thread_cpu_s=cpu,
               timings_s=dict(d.timings), spans_s=spans, plots_s=plots,
               points=points, steps=steps, programs=programs, functions=fn, step_pieces=pieces,
               workers=d.workers, jax=jax.__version__, load_average=list(os.getloadavg()))
    write_record(RESULTS / "profile_diagram.json", rec)
    print(json.dumps({k: v for k, v in rec.items()}, indent=1, default=str))
    print(text)


if __name__ == "__main__":
    main()
