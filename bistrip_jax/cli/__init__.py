"""Command-line interface: ``bistrip <command> ...`` (entry point :func:`main.main`).

Each command is a module ``bistrip_jax/cli/<name>.py`` exposing ``add_parser(subparsers)``
and ``run(args) -> int``, listed in :data:`bistrip_jax.cli.main.COMMAND_MODULES`.  This is
the only layer that prints or touches files (``STYLE.md``).
"""
