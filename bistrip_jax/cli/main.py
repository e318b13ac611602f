"""``bistrip``: the command-line entry point (``pyproject.toml``:
``bistrip = "bistrip_jax.cli.main:entry"``; also ``python -m bistrip_jax.cli.main``).

Each command is a module ``bistrip_jax/cli/<name>.py`` exposing ``add_parser(subparsers)``
and ``run(args) -> int``; :data:`COMMAND_MODULES` lists them and they are imported with
:mod:`importlib`.  A listed module that does not exist (yet) is skipped; an import error
*inside* a module is not hidden.

Exit status: 0 on success; 2 for bad input -- argparse's own errors, and every
`ValueError` a command raises, printed as ``bistrip: error: <message>`` on stderr.
"""

import argparse
import importlib
import logging
import os
import sys

import jax

from . import _common

COMMAND_MODULES = ("thresholds", "map", "solve", "diagram", "fit", "fold_curve", "phase_map")

#: exit status for bad input (the same as argparse's)
EXIT_USAGE = 2


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("bistrip_jax")
    except Exception:  # noqa: BLE001 - metadata missing in a bare checkout
        return "unknown"


def load_commands(names=None) -> dict:
    """Import ``bistrip_jax.cli.<name>`` for each name (default :data:`COMMAND_MODULES`);
    skip names whose module is absent."""
    names = COMMAND_MODULES if names is None else names
    modules = {}
    for name in names:
        full = f"{__package__}.{name}"
        try:
            modules[name] = importlib.import_module(full)
        except ModuleNotFoundError as e:
            if e.name != full:  # the module exists but one of its imports is missing
                raise
    return modules


def build_parser(modules=None) -> argparse.ArgumentParser:
    modules = load_commands() if modules is None else modules
    parser = argparse.ArgumentParser(
        prog="bistrip",
        description="Folded elastic strips (Dias & Audoly): thresholds, maps, solves.",
        epilog="JAX's persistent compilation cache lives in ~/.cache/bistrip_jax/jax; "
        "set BISTRIP_JAX_CACHE to another folder, or to 'off'.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in modules.values():
        before = set(sub.choices)
        module.add_parser(sub)
        for name in set(sub.choices) - before:  # the parser(s) this module added
            sub.choices[name].set_defaults(_run=module.run)
    return parser


def _named_command(argv) -> list | None:
    """The command module named by `argv`'s first word that is not an option (the command
    ``fold-curve`` is the module ``fold_curve``), as a list for :func:`load_commands`;
    `None` (every command: ``--help``, a misspelt command, whose error lists them all)
    where it names none."""
    words = [a for a in argv if not a.startswith("-")]
    if not words or "_" in words[0]:
        return None
    name = words[0].replace("-", "_")
    return [name] if name in COMMAND_MODULES else None


def main(argv=None) -> int:
    """Run ``bistrip`` with `argv` (default ``sys.argv[1:]``); return the exit status.
    Only the named command's module is imported (each imports the layers it uses: the
    diagram neither the fits nor the maps, ``docs/profile.md``, lever 25); ``bistrip
    --help`` imports them all."""
    argv = sys.argv[1:] if argv is None else list(argv)
    modules = load_commands(_named_command(argv))
    parser = build_parser(modules)
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version, argparse errors (status 2)
        return int(e.code) if isinstance(e.code, int) else (0 if e.code is None else 1)
    _common.setup_compilation_cache()
    try:
        return int(args._run(args) or 0)
    except ValueError as e:
        _common.error(str(e))
        return EXIT_USAGE
    except BrokenPipeError:  # stdout closed early (``bistrip ... | head``): not an error
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


def entry():
    """The console script: :func:`main`, then the process ends at once with its status.
    The command has closed its files by then; JAX's pending effects are waited for and
    the standard streams and logging flushed, and the interpreter's teardown (JAX's
    clean-up of its backends and compiled programs, then the modules': 1.0-1.4 s of a
    default diagram's process, measured on a 2-core AMD EPYC, ``docs/profile.md``) is
    skipped.  An exception out of :func:`main` (Ctrl-C) takes Python's normal exit."""
    status = main()
    jax.effects_barrier()
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream: nothing more to tell it
            pass
    os._exit(status)


if __name__ == "__main__":
    entry()
