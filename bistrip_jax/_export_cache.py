r"""Traced programs kept across processes (`jax.export`), so that a second run of a job
neither traces nor lowers its big jitted functions again.

JAX's persistent compilation cache (set up by ``import bistrip_jax``:
:func:`bistrip_jax._config.setup_compilation_cache`) stores *compiled* programs, but
every new process still traces and lowers each jitted function before it can look the
program up: for the diagram job that is about 15 s of a warm run (measured,
``docs/numerics.md``).  :func:`export_jit` wraps a function like `equinox.filter_jit`
(arrays traced, everything else static) and, once :func:`enable` has named a folder,
stores each traced program there with `jax.export` (StableHLO, plus a pickled template of
the output's tree structure).  A later process loads it and calls it: no tracing, no
lowering of the function.

Beside each traced program, the compiled one (`jax.experimental.serialize_executable`),
keyed by the traced program's bytes (each operation located by its innermost frame only,
so that the program traced from another call site is the same) and by what the executable
depends on beyond them (the versions of jax and jaxlib, the compiler options,
``XLA_FLAGS``, the device kind, the platform version, the CPU's instruction sets): a later process deserialises it and calls it, with
no lowering of the traced program and no look-up in JAX's persistent cache, and a program
traced again after a change of the package's source that left it as it was finds its
executable.  Only a program compiled in this process is written: an executable that
JAX's persistent cache returned does not serialise whole (jax 0.10.2: its copy runs into
``Function ... not found``).

The key of a program is everything that can change it: the function (module, name,
code), every static argument (recursively: module fields, functions and their closures,
numbers by `repr`), the shapes, dtypes and weak types of the arrays, the source of this
package (a hash of every ``.py`` file), the versions of jax, jaxlib, equinox, diffrax,
optimistix, lineax and numpy, the backend and the x64 flag.  Anything the key cannot
describe (e.g. an array captured by a closure), a call with tracers (inside another
trace), keyword arguments, or a program `jax.export` refuses (host callbacks) takes the
plain `equinox.filter_jit` route, so results never depend on the cache; a refusal is
remembered on disk so that later runs do not try again.
"""

import dataclasses
import functools
import hashlib
import os
import pickle
import threading
import types
from pathlib import Path

import equinox as eqx
import jax
import numpy as np
from jax._src import config as jax_config

#: XLA options of every program compiled through :func:`export_jit`: no loop-invariant code
#: motion.  Its analysis of the trip counts of nested while loops (the continuation step
#: nests diffrax's loops in optimistix's in its own) copies each loop's computation again
#: and again: measured on the default diagram (one worker), 62 -> 49 s of XLA compilation
#: (the continuation step 9.8 -> 6.6 s), the same branch files bit for bit
#: (``docs/numerics.md``).
COMPILER_OPTIONS = {"xla_disable_hlo_passes": "while-loop-invariant-code-motion"}

_STATE = {"folder": None, "salt": None}
_MEMORY: dict = {}  # key -> _Entry or _REFUSED
_LOCKS: dict = {}
_LOCK = threading.Lock()
_REFUSED = object()
#: counters (tests, benchmarks): programs exported, loaded from disk, calls on the plain route
STATS = {"exported": 0, "loaded": 0, "executables_written": 0, "executables_loaded": 0,
         "fallback_calls": 0, "refused": 0}
_CACHE_HIT = threading.local()  # .hit: JAX's persistent cache answered this thread's last compilation


def _on_event(event, **kwargs):
    if event == "/jax/compilation_cache/cache_hits":
        _CACHE_HIT.hit = True


jax.monitoring.register_event_listener(_on_event)


class _Unkeyable(Exception):
    pass


def enable(folder) -> Path:
    """Keep exported programs in `folder` (created); returns it."""
    folder = Path(folder).expanduser()
    folder.mkdir(parents=True, exist_ok=True)
    _STATE["folder"], _STATE["salt"] = folder, _salt()
    return folder


def disable() -> None:
    """Back to plain `equinox.filter_jit` (and forget the programs held in memory)."""
    _STATE["folder"] = None
    _MEMORY.clear()


def _salt() -> str:
    """Hash of this package's source and of the versions and flags that change traces."""
    from importlib.metadata import PackageNotFoundError, version

    h = hashlib.sha256()
    root = Path(__file__).parent
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    for dist in ("jax", "jaxlib", "equinox", "diffrax", "optimistix", "lineax", "numpy"):
        try:
            h.update(f"{dist}={version(dist)}".encode())
        except PackageNotFoundError:
            h.update(f"{dist}=none".encode())
    h.update(f"{jax.default_backend()} x64={jax.config.jax_enable_x64}".encode())
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def _machine() -> str:
    """Hash of what a compiled program depends on beyond its trace (module docstring):
    the versions of jax and jaxlib (the CPU client's `platform_version` is only
    ``"cpu"``), the compiler options, ``XLA_FLAGS``, the device and the CPU's flags."""
    from importlib.metadata import PackageNotFoundError, version

    versions = []
    for dist in ("jax", "jaxlib"):
        try:
            versions.append(version(dist))
        except PackageNotFoundError:
            versions.append(getattr(jax, "__version__", "none"))
    device = jax.devices()[0]
    h = hashlib.sha256(repr((versions, COMPILER_OPTIONS, os.environ.get("XLA_FLAGS", ""), device.platform,
                             device.device_kind, device.client.platform_version)).encode())
    try:
        with open("/proc/cpuinfo") as f:
            h.update(next((line for line in f if line.startswith("flags")), "").encode())
    except OSError:
        import platform

        h.update(platform.processor().encode())
    return h.hexdigest()[:16]


def _content(serialized: bytes) -> str:
    return hashlib.sha256(serialized).hexdigest()[:40]


def _executable_path(folder: Path, content: str) -> Path:
    return folder / f"{content}.{_machine()}.xla"


def _describe(obj, out: list) -> None:
    """Append a process-independent description of `obj` to `out` (arrays by shape,
    dtype and weak type only: they are the traced inputs)."""
    if isinstance(obj, jax.core.Tracer):
        raise _Unkeyable("tracer")
    if isinstance(obj, (jax.Array, np.ndarray)):
        out.append(("array", tuple(obj.shape), str(obj.dtype), bool(getattr(obj, "weak_type", False))))
    elif obj is None or isinstance(obj, (bool, int, float, complex, str, bytes, np.generic)):
        out.append((type(obj).__name__, repr(obj)))
    elif isinstance(obj, (tuple, list)):
        out.append((type(obj).__qualname__, len(obj)))
        for v in obj:
            _describe(v, out)
    elif isinstance(obj, dict):
        out.append(("dict", len(obj)))
        for k in sorted(obj, key=repr):
            out.append(repr(k))
            _describe(obj[k], out)
    elif isinstance(obj, type):
        out.append(("type", obj.__module__, obj.__qualname__))
    elif isinstance(obj, np.dtype):
        out.append(("dtype", str(obj)))
    elif isinstance(obj, types.FunctionType):
        out.append(("function", obj.__module__, obj.__qualname__))
        _describe(obj.__code__, out)
        _describe(obj.__defaults__, out)
        _describe(obj.__kwdefaults__, out)
        for cell in obj.__closure__ or ():
            v = cell.cell_contents
            # an array anywhere in it (e.g. a Shooting's traced `pieces`): its values are
            # baked into the trace, which the key (shapes only) would not tell apart
            if any(isinstance(leaf, (jax.Array, np.ndarray)) for leaf in jax.tree.leaves(v)):
                raise _Unkeyable("closure over an array")
            _describe(v, out)
    elif isinstance(obj, types.CodeType):  # by content: a repr would hold addresses
        out.append(("code", obj.co_name, obj.co_firstlineno, hashlib.sha256(obj.co_code).hexdigest(),
                    obj.co_names, obj.co_varnames))
        for c in obj.co_consts:
            _describe(c, out) if isinstance(c, (types.CodeType, tuple, frozenset)) else out.append(repr(c))
    elif isinstance(obj, frozenset):
        out.append(("frozenset", sorted(repr(v) for v in obj)))
    elif isinstance(obj, types.MethodType):
        out.append("method")
        _describe(obj.__func__, out)
        _describe(obj.__self__, out)
    elif isinstance(obj, functools.partial):
        out.append("partial")
        _describe((obj.func, obj.args, obj.keywords), out)
    elif isinstance(obj, types.BuiltinFunctionType):
        out.append(("builtin", getattr(obj, "__module__", None), obj.__qualname__))
    elif dataclasses.is_dataclass(obj):  # equinox modules included
        out.append(("dataclass", type(obj).__module__, type(obj).__qualname__))
        for f in dataclasses.fields(obj):
            out.append(f.name)
            _describe(getattr(obj, f.name), out)
    else:
        raise _Unkeyable(type(obj).__qualname__)


def _key(fun, args) -> str:
    out = [_STATE["salt"]]
    _describe(fun, out)
    _describe(args, out)
    return hashlib.sha256(repr(out).encode()).hexdigest()[:40]


class _Entry:
    """A program and its output structure, and its callable on each device: the kept
    executable (deserialised onto the default device), or the traced program compiled
    there (or loaded from JAX's persistent cache) at the device's first call, which writes
    the executable to `path` for the first device; other threads wait for that call
    instead of compiling the same program at the same time (the diagram's two branch
    threads share programs)."""

    def __init__(self, treedef, hlo: Path, path: Path, exported=None, executable=None, device=None):
        self.treedef = treedef
        self._hlo, self._path, self._exported = hlo, path, exported
        self._calls = {} if executable is None else {device: executable}
        self._first = threading.Lock()

    def _compile(self, leaves, write: bool):
        from jax import export

        if self._exported is None:
            self._exported = export.deserialize(bytearray(self._hlo.read_bytes()))
        exported = self._exported

        def exported_program(*xs):
            return exported.call(*xs)

        # named by the executable's key: JAX's cache holds this name only beside an
        # executable of that key (so a new key is a miss there too, and gets written)
        exported_program.__name__ = exported_program.__qualname__ = f"exported_{_machine()}"
        _CACHE_HIT.hit = False
        compiled = jax.jit(exported_program, compiler_options=COMPILER_OPTIONS).lower(*leaves).compile()
        if write and not _CACHE_HIT.hit:  # compiled here: its executable serialises whole
            from jax.experimental import serialize_executable

            try:
                _write(self._path, pickle.dumps(serialize_executable.serialize(compiled)))
                STATS["executables_written"] += 1
            except Exception:  # noqa: BLE001 - not serialisable here: the traced route stays
                pass
        return compiled

    def call(self, device, *leaves):
        """The program on `leaves`, all committed to `device`."""
        fn = self._calls.get(device)
        if fn is None:
            with self._first:
                fn = self._calls.get(device)
                if fn is None:
                    fn = self._calls[device] = self._compile(leaves, write=not self._calls)
        return fn(*leaves)


def _default_device():
    return jax.config.jax_default_device or jax.devices()[0]


def _load_executable(path: Path, device):
    """The executable at `path` deserialised onto `device`, or `None` (missing or
    unreadable)."""
    from jax._src.lax import linalg
    from jax.experimental import serialize_executable

    if not path.exists():
        return None
    # the LAPACK kernels' addresses, which jaxlib sets up at the first lowering of a LAPACK
    # call (and `jax.export`'s call at every load): a process that only loads executables
    # would run their LAPACK calls on null pointers (a segmentation fault, measured)
    linalg.initialize_lapack()
    try:
        blob, in_tree, out_tree = pickle.loads(path.read_bytes())
        return serialize_executable.deserialize_and_load(blob, in_tree, out_tree, backend=device.client,
                                                         execution_devices=[device])
    except Exception:  # noqa: BLE001 - damaged or foreign: the traced route
        return None


def _export(fun, args, key, folder):
    from jax import export

    dyn, static = eqx.partition(args, eqx.is_array)
    leaves, dyn_def = jax.tree.flatten(dyn)
    holder = []

    def flat(*xs):
        out = fun(*eqx.combine(jax.tree.unflatten(dyn_def, list(xs)), static))
        out_leaves, out_def = jax.tree.flatten(out)
        if not all(eqx.is_array(v) for v in out_leaves):
            raise _Unkeyable("non-array output")
        holder.append(out_def)
        return out_leaves

    specs = [jax.ShapeDtypeStruct(v.shape, v.dtype, weak_type=bool(getattr(v, "weak_type", False)))
             for v in leaves]
    # each operation located by its innermost frame only (no traceback of the call): the
    # same program traced from another call site has the same bytes, and so its executable
    with jax_config.include_full_tracebacks_in_locations(False), jax_config.traceback_in_locations_limit(0):
        exported = export.export(jax.jit(flat))(*specs)
    out_def = holder[-1]
    template = jax.tree.unflatten(out_def, [0] * out_def.num_leaves)
    blob = pickle.dumps(template)
    if jax.tree.structure(pickle.loads(blob)) != out_def:
        raise _Unkeyable("output structure does not survive pickling")
    hlo = bytes(exported.serialize())
    content = _content(hlo)
    _write(folder / f"{key}.tree", blob)
    _write(folder / f"{key}.hlo", hlo)
    _write(folder / f"{key}.program", content.encode())
    STATS["exported"] += 1
    return _program(out_def, folder / f"{key}.hlo", content, folder, exported)


def _program(treedef, hlo: Path, content: str, folder, exported=None):
    """The entry of the traced program in file `hlo`, whose bytes hash to `content`: its
    executable where one is kept and fits, else the traced program (`exported`, or read
    from `hlo`), to be compiled.

    **Raises:** `ValueError` where the program read from `hlo` does not fit `treedef`."""
    from jax import export

    path = _executable_path(folder, content)
    device = _default_device()
    executable = _load_executable(path, device)
    if executable is not None and executable.out_tree.num_leaves == treedef.num_leaves:
        STATS["executables_loaded"] += 1
        return _Entry(treedef, hlo, path, exported, executable, device)
    if exported is None:
        exported = export.deserialize(bytearray(hlo.read_bytes()))
        if treedef.num_leaves != len(exported.out_avals):
            raise ValueError("the traced program does not fit its output structure")
        STATS["loaded"] += 1
    return _Entry(treedef, hlo, path, exported)


def _write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)  # atomic: a reader sees the whole file or none


def _load(key, folder):
    hlo, tree, program = (folder / f"{key}.{ext}" for ext in ("hlo", "tree", "program"))
    if (folder / f"{key}.refused").exists():
        return _REFUSED
    if not (hlo.exists() and tree.exists() and program.exists()):
        return None
    try:
        return _program(jax.tree.structure(pickle.loads(tree.read_bytes())), hlo, program.read_text(), folder)
    except Exception:  # noqa: BLE001 - a damaged file: export again
        return None


def _entry(fun, args, key):
    folder = _STATE["folder"]
    with _LOCK:
        lock = _LOCKS.setdefault(key, threading.Lock())
    with lock:
        if key in _MEMORY:
            return _MEMORY[key]
        entry = _load(key, folder)
        if entry is None:
            try:
                entry = _export(fun, args, key, folder)
            except Exception as e:  # noqa: BLE001 - jax.export refused (e.g. a host callback)
                STATS["refused"] += 1
                _write(folder / f"{key}.refused", f"{fun.__qualname__}: {type(e).__name__}: {e}"[:2000].encode())
                entry = _REFUSED
        _MEMORY[key] = entry
        return entry


def _committed(leaves):
    """`(leaves, device)`: `leaves` all committed to one device (the one they are on, else
    the default), or `None` if they are on several: a jitted exported call compiles again
    when the mix of committed and uncommitted arguments changes (measured: the
    continuation step, 12 s, twice)."""
    devices = {d for v in leaves if isinstance(v, jax.Array) and v.committed for d in v.devices()}
    if len(devices) > 1:
        return None
    device = devices.pop() if devices else _default_device()
    return jax.device_put(leaves, device), device


def export_jit(fun):
    """`equinox.filter_jit(fun)`, compiled with :data:`COMPILER_OPTIONS`, whose traced
    programs are kept across processes once :func:`enable` has been called (module
    docstring); positional arguments only on the cached route (keyword arguments take the
    plain route)."""
    top_level = eqx.filter_jit(fun, compiler_options=COMPILER_OPTIONS)
    nested = eqx.filter_jit(fun)  # inside another trace, where JAX refuses compiler options

    def jitted(*args, **kwargs):
        if any(isinstance(v, jax.core.Tracer) for v in jax.tree.leaves((args, kwargs))):
            return nested(*args, **kwargs)
        try:
            return top_level(*args, **kwargs)
        except ValueError as e:  # under a trace with no traced argument
            if "compiler_options" not in str(e):
                raise
            return nested(*args, **kwargs)

    @functools.wraps(fun)
    def wrapper(*args, **kwargs):
        if _STATE["folder"] is None or kwargs:
            return jitted(*args, **kwargs)
        try:
            key = _key(fun, args)
        except _Unkeyable:
            STATS["fallback_calls"] += 1
            return jitted(*args)
        entry = _MEMORY.get(key) or _entry(fun, args, key)
        if entry is _REFUSED:
            STATS["fallback_calls"] += 1
            return jitted(*args)
        committed = _committed([v for v in jax.tree.leaves(args) if eqx.is_array(v)])
        if committed is None:  # arrays on several devices: the plain route decides
            STATS["fallback_calls"] += 1
            return jitted(*args)
        leaves, device = committed
        return jax.tree.unflatten(entry.treedef, entry.call(device, *leaves))

    wrapper.plain = jitted
    return wrapper
