"""Helpers shared by the CLI commands: JSON output, output folders, progress bars (tqdm on
stderr), version records; the persistent compilation cache is the library's
(:func:`bistrip_jax._config.setup_compilation_cache`).

Only ``cli/`` prints or touches files (``STYLE.md``); the commands route all of it
through these helpers so that stdout carries results (a table or ONE JSON object) and
stderr carries progress and errors.
"""

import json
import math
import platform
import sys
from pathlib import Path

import numpy as np

# the cache set-up is the library's (``import bistrip_jax`` runs it); named here for the commands
from .. import cache_dir_from_env, setup_compilation_cache  # noqa: F401

def to_jsonable(obj):
    """Convert NumPy/JAX scalars and arrays, tuples, NamedTuples and paths to plain JSON
    types.  Non-finite floats become ``None`` (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if hasattr(obj, "_asdict"):  # NamedTuple
        return to_jsonable(obj._asdict())
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if hasattr(obj, "__array__"):
        a = np.asarray(obj)
        return to_jsonable(a.item() if a.ndim == 0 else a.tolist())
    return obj


def dumps(obj) -> str:
    return json.dumps(to_jsonable(obj), indent=2, allow_nan=False)


def print_json(obj, file=None) -> None:
    """Print ONE JSON object on stdout (the ``--json`` contract)."""
    print(dumps(obj), file=sys.stdout if file is None else file)


def write_json(path, obj) -> Path:
    path = Path(path)
    path.write_text(dumps(obj) + "\n")
    return path


def write_csv(path, columns: dict) -> Path:
    """The 1-D arrays `columns` (name -> values, one length) as a CSV file with a header row,
    full precision (`%.17g`: every float64 read back exactly)."""
    path = Path(path)
    np.savetxt(path, np.column_stack([np.asarray(v) for v in columns.values()]), delimiter=",",
               header=",".join(columns), comments="", fmt="%.17g")
    return path


def error(message: str) -> None:
    """``bistrip: error: <message>`` on stderr, like argparse."""
    print(f"bistrip: error: {message}", file=sys.stderr)


def info(message: str) -> None:
    """A progress/status line on stderr (keeps stdout for results)."""
    print(message, file=sys.stderr)


def ensure_out_dir(path) -> Path:
    """Create the output folder (and parents) and return it as a ``Path``.

    **Raises:** `ValueError` when the path exists and is not a folder.
    """
    path = Path(path).expanduser()
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out must be a folder, got the existing file {str(path)!r}.")
    path.mkdir(parents=True, exist_ok=True)
    return path


def progress(iterable=None, *, total=None, desc=None, disable=None, **kwargs):
    """A tqdm progress bar on stderr.  ``disable=None`` (default) hides it when stderr is
    not a terminal, so logs and captured output stay clean."""
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, disable=disable, file=sys.stderr,
                dynamic_ncols=True, leave=False, **kwargs)


def versions() -> dict:
    """Versions and device, for metadata files and benchmark records."""
    import jax

    try:
        from importlib.metadata import version

        pkg_version = version("bistrip_jax")
    except Exception:  # noqa: BLE001 - metadata missing in a bare checkout
        pkg_version = "unknown"
    dev = jax.devices()[0]
    return {
        "bistrip_jax": pkg_version,
        "jax": jax.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "backend": jax.default_backend(),
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "x64": bool(jax.config.jax_enable_x64),
    }


def add_ring_parameters(parser) -> None:
    """Add the ring's parameters `--Kr` (`args.Kr_bar`) and `--beta0`, defaults those of the
    default scene (155, 0.535)."""
    parser.add_argument("--Kr", dest="Kr_bar", type=float, default=155.0,
                        help="dimensionless ridge stiffness Kr_bar > 0 (default 155)")
    parser.add_argument("--beta0", type=float, default=0.535,
                        help="ridge half-angle of the circular ring, in (0, pi/2) (default 0.535)")


def add_count(parser, flag: str, default: int, help: str) -> None:
    """Add the integer option `flag` (:func:`number`; checked with :func:`count` where it
    is used) with its `default`, which the help ends with: `"<help> (default <default>)"`."""
    parser.add_argument(flag, type=number, default=default, help=f"{help} (default {default})")


def count(name: str, value, minimum: int) -> int:
    """The option `name`'s `value` as an `int` (an integer-valued float is accepted).

    **Raises:** `ValueError` unless `value` is a finite integer `>= minimum`.
    """
    ok = (isinstance(value, (int, np.integer)) or float(value).is_integer()) and \
        math.isfinite(value) and value >= minimum
    if not ok:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}.")
    return int(value)


def number(text: str):
    """argparse ``type`` for a wavenumber: an ``int`` when the text is an integer, else a
    ``float`` -- so that ``--n 2.5`` reaches the library check and its message."""
    try:
        return int(text)
    except ValueError:
        return float(text)  # argparse reports non-numbers itself
