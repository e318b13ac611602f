"""Every ``notebooks/*.ipynb`` runs top to bottom without an error (nbclient, kernel
``python3``, 300 s per cell).  New notebooks are picked up by the glob."""

import subprocess
import sys
from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
KERNEL = "python3"
CELL_TIMEOUT_S = 300


def _ensure_kernel():
    from jupyter_client.kernelspec import KernelSpecManager

    if KERNEL not in KernelSpecManager().find_kernel_specs():
        # the Makefile does the same on install
        subprocess.run([sys.executable, "-m", "ipykernel", "install", "--user", "--name",
                        KERNEL], check=True, capture_output=True)


def test_notebooks_found():
    # the glob must see at least the model/thresholds notebook, or nothing is tested
    assert NOTEBOOK_DIR / "01_model_and_thresholds.ipynb" in NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("MPLBACKEND", "Agg")  # inherited by the kernel
    monkeypatch.setenv("BISTRIP_JAX_CACHE", "off")
    _ensure_kernel()
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name=KERNEL,
                            resources={"metadata": {"path": str(path.parent)}})
    client.execute()  # raises CellExecutionError on the first failing cell
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors, errors
