"""Regenerate every notebook ``notebooks/NN_name.ipynb`` from its jupytext percent script
``notebooks/NN_name.py`` and execute it top to bottom (kernel ``python3``, the notebook's
folder as working directory), storing the outputs.  ``make notebooks`` runs it;
``tests/test_notebooks.py`` runs the same :func:`execute` on every script.

    python notebooks/execute.py [NN_name.py ...]     (default: every NN_*.py here)
"""

import sys
from pathlib import Path

import jupytext
from nbclient import NotebookClient

HERE = Path(__file__).resolve().parent
KERNEL = "python3"
CELL_TIMEOUT_S = 600


def scripts() -> list:
    """The percent scripts of the notebooks: ``NN_name.py`` in this folder."""
    return sorted(HERE.glob("[0-9][0-9]_*.py"))


def execute(script, timeout: int = CELL_TIMEOUT_S):
    """The notebook of `script`, executed (raises `nbclient.exceptions.CellExecutionError`
    at the first failing cell)."""
    script = Path(script)
    nb = jupytext.read(script)
    nb.metadata["kernelspec"] = {"name": KERNEL, "display_name": "Python 3", "language": "python"}
    NotebookClient(nb, timeout=timeout, kernel_name=KERNEL,
                   resources={"metadata": {"path": str(script.parent)}}).execute()
    return nb


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    for script in [HERE / a if not Path(a).is_absolute() else Path(a) for a in argv] or scripts():
        nb = execute(script)
        target = script.with_suffix(".ipynb")
        jupytext.write(nb, target)
        print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
