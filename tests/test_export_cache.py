"""`bistrip_jax._export_cache`: traced programs kept across processes give the results
of the plain `equinox.filter_jit` route, are loaded without tracing, and step aside
(plain route) wherever they cannot be trusted; ``import bistrip_jax`` turns on both caches
(`bistrip_jax._config.setup_compilation_cache`), in a folder that ``BISTRIP_JAX_CACHE``
names or turns off.

This process runs with ``BISTRIP_JAX_CACHE=off`` (``conftest.py``); the tests of the
set-up at import run a new process on a temporary folder."""

import json
import os
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bistrip_jax import _export_cache as ec
from bistrip_jax.continuation import ContinuationProblem, NewtonSettings, PseudoArclength, StepControl, continue_branch

TRACES = []  # appended to at trace time only: a load from disk must not add to it


class Scaled(eqx.Module):
    factor: float = eqx.field(static=True)
    offset: jax.Array


def _f(x, m, power):
    TRACES.append(power)
    return {"y": m.factor * jnp.sin(x) ** power + m.offset, "n": jnp.sum(x)}


f = ec.export_jit(_f)


@pytest.fixture
def folder(tmp_path):
    saved = dict(ec._STATE)
    ec.disable()
    ec.enable(tmp_path / "exported")
    TRACES.clear()
    yield tmp_path / "exported"
    ec.disable()
    ec._STATE.update(saved)


def _new_process():
    """What a new process sees: the files on disk, nothing in memory."""
    ec._MEMORY.clear()


def test_program_is_loaded_without_tracing_and_equals_the_plain_route(folder):
    x, m = jnp.linspace(0.0, 1.0, 7), Scaled(2.5, jnp.asarray(0.25))
    plain = f.plain(x, m, 3)
    before = dict(ec.STATS)
    got = f(x, m, 3)
    assert ec.STATS["exported"] == before["exported"] + 1 and len(TRACES) == 2  # plain + export
    assert len(list(folder.glob("*.hlo"))) == 1 and len(list(folder.glob("*.tree"))) == 1
    _new_process()
    again = f(x, m, 3)
    loads = lambda: ec.STATS["loaded"] + ec.STATS["executables_loaded"]  # noqa: E731
    assert loads() == before["loaded"] + before["executables_loaded"] + 1 and len(TRACES) == 2  # no new trace
    for out in (got, again):
        assert out.keys() == plain.keys()
        for k in plain:
            np.testing.assert_array_equal(out[k], plain[k])
    # new array values reuse the program; a new static value or shape is a new program
    np.testing.assert_array_equal(f(x + 1.0, m, 3)["y"], f.plain(x + 1.0, m, 3)["y"])
    assert len(TRACES) == 2  # same shapes: neither route traced again
    f(x, m, 2)
    f(x, Scaled(1.0, jnp.asarray(0.25)), 3)
    f(jnp.ones(5), m, 3)
    assert len(list(folder.glob("*.hlo"))) == 4


def test_the_compiled_program_is_loaded_in_place_of_the_traced_one_and_equals_the_plain_route(folder):
    x, m = jnp.linspace(0.0, 1.0, 5), Scaled(1.5, jnp.asarray(-0.5))
    plain = f.plain(x, m, 4)
    before = dict(ec.STATS)
    f(x, m, 4)
    # this process runs without JAX's persistent cache (conftest): compiled here, written
    assert ec.STATS["executables_written"] == before["executables_written"] + 1
    (exe,) = folder.glob("*.xla")
    _new_process()
    got = f(x, m, 4)
    assert ec.STATS["executables_loaded"] == before["executables_loaded"] + 1
    assert ec.STATS["loaded"] == before["loaded"] and len(TRACES) == 2  # neither lowered nor traced
    for k in plain:
        np.testing.assert_array_equal(got[k], plain[k])
    # the package's source changed (another salt): traced again, but the same program bytes
    # find the executable
    ec._STATE["salt"] = "another source"
    _new_process()
    np.testing.assert_array_equal(f(x, m, 4)["y"], plain["y"])
    assert ec.STATS["exported"] == before["exported"] + 2 and len(TRACES) == 3
    assert ec.STATS["executables_loaded"] == before["executables_loaded"] + 2
    assert ec.STATS["executables_written"] == before["executables_written"] + 1
    # a damaged executable: the traced program, compiled again, and the file mended
    exe.write_bytes(b"not an executable")
    _new_process()
    np.testing.assert_array_equal(f(x, m, 4)["y"], plain["y"])
    assert ec.STATS["loaded"] == before["loaded"] + 1
    assert ec.STATS["executables_written"] == before["executables_written"] + 2
    _new_process()
    np.testing.assert_array_equal(f(x, m, 4)["y"], plain["y"])
    assert ec.STATS["executables_loaded"] == before["executables_loaded"] + 3


def test_the_executable_s_key_changes_with_what_it_depends_on_beyond_the_program(monkeypatch):
    """Another jaxlib (whose CPU client names its platform version only "cpu"), other XLA
    flags or compiler options: another executable file for the same traced program."""
    import importlib.metadata

    base = ec._machine.__wrapped__()
    real = importlib.metadata.version
    monkeypatch.setattr(importlib.metadata, "version", lambda d: "0.0.0" if d == "jaxlib" else real(d))
    assert ec._machine.__wrapped__() != base
    monkeypatch.setattr(importlib.metadata, "version", real)
    flags = os.environ.get("XLA_FLAGS")
    monkeypatch.setenv("XLA_FLAGS", (flags or "") + " --xla_cpu_enable_fast_math=false")
    assert ec._machine.__wrapped__() != base
    monkeypatch.setenv("XLA_FLAGS", flags) if flags is not None else monkeypatch.delenv("XLA_FLAGS")
    assert ec._machine.__wrapped__() == base
    monkeypatch.setattr(ec, "COMPILER_OPTIONS", {})
    assert ec._machine.__wrapped__() != base


def test_an_executable_from_jax_s_persistent_cache_is_not_written(folder, monkeypatch):
    """JAX's cache answers the compilation (its event, as `compiler.py` records it): that
    executable does not serialise whole, so none is written and the traced program stays."""
    x, m = jnp.linspace(0.0, 1.0, 3), Scaled(0.5, jnp.asarray(0.0))
    compile_ = jax.stages.Lowered.compile

    def answered_by_the_cache(self, *a, **k):
        out = compile_(self, *a, **k)
        jax.monitoring.record_event("/jax/compilation_cache/cache_hits")
        return out

    monkeypatch.setattr(jax.stages.Lowered, "compile", answered_by_the_cache)
    before = dict(ec.STATS)
    np.testing.assert_array_equal(f(x, m, 2)["y"], f.plain(x, m, 2)["y"])
    assert ec.STATS["executables_written"] == before["executables_written"] and not list(folder.glob("*.xla"))
    assert list(folder.glob("*.hlo"))


def test_what_the_key_cannot_describe_takes_the_plain_route(folder):
    captured = jnp.arange(3.0)

    def closure(x):
        return x + captured  # the values of `captured` would be baked into the program

    g = ec.export_jit(closure)
    before = dict(ec.STATS)
    np.testing.assert_array_equal(g(jnp.ones(3)), jnp.ones(3) + captured)
    assert ec.STATS["fallback_calls"] == before["fallback_calls"] + 1 and not list(folder.iterdir())
    # an array inside a captured module (a Shooting's traced `pieces`) is baked in too
    from bistrip_jax.solvers import Shooting

    sh = Shooting(pieces=3)
    h = ec.export_jit(lambda x: x * sh.pieces)
    np.testing.assert_array_equal(h(jnp.ones(2)), 3 * jnp.ones(2))
    assert ec.STATS["fallback_calls"] == before["fallback_calls"] + 2 and not list(folder.iterdir())
    # inside another trace (tracers): the plain route, nested in the outer program
    out = jax.jit(lambda x: f(x, Scaled(1.0, jnp.asarray(0.0)), 1)["y"])(jnp.zeros(2))
    np.testing.assert_array_equal(out, jnp.zeros(2))


def test_a_program_jax_export_refuses_is_remembered(folder):
    def with_callback(x):
        return jax.pure_callback(lambda v: np.asarray(v) * 2, jax.ShapeDtypeStruct(x.shape, x.dtype), x)

    g = ec.export_jit(with_callback)
    before = dict(ec.STATS)
    np.testing.assert_array_equal(g(jnp.ones(2)), 2 * jnp.ones(2))
    assert ec.STATS["refused"] == before["refused"] + 1 and len(list(folder.glob("*.refused"))) == 1
    _new_process()
    np.testing.assert_array_equal(g(jnp.ones(2)), 2 * jnp.ones(2))
    assert ec.STATS["refused"] == before["refused"] + 1  # not tried again


def _s_curve(u, p, args):
    return u**3 - args * u + p


def test_continuation_on_exported_steps_is_the_plain_one_bit_for_bit(folder):
    """The continuation step (`_step`, the biggest exported program) through the cache,
    then reloaded, gives the branch of the plain route exactly."""
    problem = ContinuationProblem(_s_curve, args=jnp.array(1.0))
    alg = PseudoArclength(newton=NewtonSettings(rtol=1e-10, atol=1e-10), steps=StepControl(ds=0.1, ds_max=0.2),
                          max_points=30)
    run = lambda: continue_branch(problem, jnp.array([1.5]), -1.875, alg, p_bounds=(-2.0, 2.0))
    branches = [run()]
    _new_process()
    branches.append(run())
    ec.disable()
    plain = run()
    for b in branches:
        np.testing.assert_array_equal(b.u, plain.u)
        np.testing.assert_array_equal(b.p, plain.p)
        assert [s.p for s in b.folds()] == [s.p for s in plain.folds()]
    assert len(plain.folds()) == 2


ROOT = Path(__file__).resolve().parent.parent

#: a new process: import, one continuation (exported step programs, compiled kernels),
#: then what was configured, as JSON on the last line
_ONE_SOLVE = r"""
import json, jax, jax.numpy as jnp
import bistrip_jax
from bistrip_jax import _export_cache as ec
from bistrip_jax.continuation import ContinuationProblem, PseudoArclength, StepControl, continue_branch
problem = ContinuationProblem(lambda u, p, a: u**3 - a * u + p, args=jnp.array(1.0))
alg = PseudoArclength(steps=StepControl(ds=0.1, ds_max=0.2), max_points=10)
branch = continue_branch(problem, jnp.array([1.5]), -1.875, alg, p_bounds=(-2.0, 2.0))
print(json.dumps(dict(cache=jax.config.jax_compilation_cache_dir,
                      exported=None if ec._STATE["folder"] is None else str(ec._STATE["folder"]),
                      points=int(branch.u.shape[0]))))
"""


def _new_python(code, tmp_path, **env):
    environ = {k: v for k, v in os.environ.items() if k not in ("BISTRIP_JAX_CACHE", "JAX_COMPILATION_CACHE_DIR")}
    environ.update(env, HOME=str(tmp_path / "home"), PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-4000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def _files(folder: Path):
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.exists() else []


def test_import_turns_on_the_caches_in_the_folder_bistrip_jax_cache_names(tmp_path):
    cache = tmp_path / "cache"
    got = _new_python(_ONE_SOLVE, tmp_path, BISTRIP_JAX_CACHE=str(cache))
    assert got["cache"] == str(cache) and got["exported"] == str(cache / "exported")
    assert got["points"] > 3
    compiled = [p for p in _files(cache) if "exported" not in p.parts]
    assert compiled, "no compiled program in the persistent cache after one solve"
    assert list((cache / "exported").glob("*.hlo")), "no exported program after one solve"
    assert not (tmp_path / "home" / ".cache").exists()  # the default folder is not touched


#: a new process that only loads executables (no lowering of a LAPACK call before): the
#: dense solve of the continuation's bordered system runs, and gives the first run's branch
_LOAD_ONLY = _ONE_SOLVE.replace("points=int(branch.u.shape[0])",
                                "points=int(branch.u.shape[0]), u=branch.u.tolist(), stats=ec.STATS")


def test_a_process_that_only_loads_executables_runs_their_lapack_calls(tmp_path):
    cache = tmp_path / "cache"
    first = _new_python(_LOAD_ONLY, tmp_path, BISTRIP_JAX_CACHE=str(cache))
    second = _new_python(_LOAD_ONLY, tmp_path, BISTRIP_JAX_CACHE=str(cache))
    assert first["stats"]["executables_written"] >= 1 and first["stats"]["executables_loaded"] == 0
    assert second["stats"]["executables_loaded"] == first["stats"]["executables_written"]
    assert second["stats"]["loaded"] == 0 and second["stats"]["exported"] == 0
    assert second["u"] == first["u"]  # the same programs: the same branch bit for bit


#: two host devices: a program kept from the first device is called with arrays on the
#: second one (its own compilation there), in this process and in a new one that loads it
_TWO_DEVICES = r"""
import json, os
os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
import jax, jax.numpy as jnp
import bistrip_jax
from bistrip_jax import _export_cache as ec
g = ec.export_jit(lambda x, n: jnp.linalg.solve(x + n * jnp.eye(3), jnp.ones(3)))
a = jnp.diag(jnp.arange(1.0, 4.0))
out = {}
for d in jax.devices():
    y = g(jax.device_put(a, d), 2)
    out[str(d.id)] = dict(y=y.tolist(), on=[e.id for e in y.devices()])
print(json.dumps(dict(out=out, devices=len(jax.devices()), stats=ec.STATS)))
"""


def test_a_kept_program_runs_on_the_device_its_arguments_are_on(tmp_path):
    cache = tmp_path / "cache"
    first = _new_python(_TWO_DEVICES, tmp_path, BISTRIP_JAX_CACHE=str(cache))
    second = _new_python(_TWO_DEVICES, tmp_path, BISTRIP_JAX_CACHE=str(cache))
    assert first["devices"] == 2 and first["stats"]["executables_written"] == 1
    assert second["stats"]["executables_loaded"] == 1 and second["stats"]["executables_written"] == 0
    for got in (first, second):
        for d in ("0", "1"):
            assert got["out"][d]["on"] == [int(d)]
            np.testing.assert_allclose(got["out"][d]["y"], [1 / 3, 1 / 4, 1 / 5], rtol=1e-15)


def test_bistrip_jax_cache_off_turns_both_caches_off(tmp_path):
    got = _new_python(_ONE_SOLVE, tmp_path, BISTRIP_JAX_CACHE="off")
    assert got["cache"] is None and got["exported"] is None
    assert not _files(tmp_path / "home")


def test_without_the_switch_the_cache_is_in_the_home_folder(tmp_path):
    code = ("import json, jax, bistrip_jax; "
            "print(json.dumps(dict(cache=jax.config.jax_compilation_cache_dir)))")
    got = _new_python(code, tmp_path)
    assert got["cache"] == str(tmp_path / "home" / ".cache" / "bistrip_jax" / "jax")


def test_a_cache_folder_the_user_set_is_kept(tmp_path):
    mine = tmp_path / "mine"
    code = ("import json, jax, bistrip_jax; from bistrip_jax import _export_cache as ec; "
            "print(json.dumps(dict(cache=jax.config.jax_compilation_cache_dir, exported=str(ec._STATE['folder']))))")
    got = _new_python(code, tmp_path, JAX_COMPILATION_CACHE_DIR=str(mine), BISTRIP_JAX_CACHE=str(tmp_path / "other"))
    assert got == {"cache": str(mine), "exported": str(mine / "exported")}
    assert not (tmp_path / "other").exists()
