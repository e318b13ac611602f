"""The notebooks: each ``notebooks/NN_name.py`` (a jupytext percent script) runs top to
bottom without an error (nbclient, kernel ``python3``, at the small sizes written in it;
those of :data:`SLOW_NOTEBOOKS` in the slow suite),
and its stored ``NN_name.ipynb`` has the same cells and carries the outputs of every code
cell that prints or draws (``make notebooks`` regenerates them).  New notebooks are
picked up by the glob."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
SCRIPTS = sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.py"))
CELL_TIMEOUT_S = 300
#: notebooks run by `make test-slow` (their stored outputs are checked by the fast suite):
#: 07 compiles the fold system and its sweeps (minutes on 2 cores); 02 and 06 took 70 s and
#: 44 s of the fast suite's 900 s on a 2-core AMD EPYC (the 15-minute budget)
SLOW_NOTEBOOKS = {"02_solve_and_branches", "06_ring_fit", "07_fold_curves_and_window"}


def _runner():
    """``notebooks/execute.py`` (not a package: loaded from its path)."""
    spec = importlib.util.spec_from_file_location("notebooks_execute", NOTEBOOK_DIR / "execute.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _ensure_kernel(name):
    from jupyter_client.kernelspec import KernelSpecManager

    if name not in KernelSpecManager().find_kernel_specs():
        # the Makefile does the same on install
        subprocess.run([sys.executable, "-m", "ipykernel", "install", "--user", "--name", name],
                       check=True, capture_output=True)


def _cells(nb):
    return [(c.cell_type, c.source.strip()) for c in nb.cells]


def test_notebooks_found():
    # the glob must see at least the model/thresholds notebook, or nothing is tested
    assert NOTEBOOK_DIR / "01_model_and_thresholds.py" in SCRIPTS
    assert [p.name for p in _runner().scripts()] == [p.name for p in SCRIPTS]
    # no notebook without its script, and no script without its notebook
    assert sorted(p.stem for p in NOTEBOOK_DIR.glob("*.ipynb")) == [p.stem for p in SCRIPTS]


@pytest.mark.parametrize("script", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_stored_notebook_is_in_sync_with_its_script_and_has_outputs(script):
    import jupytext

    stored = jupytext.read(script.with_suffix(".ipynb"))
    assert _cells(stored) == _cells(jupytext.read(script)), (
        f"{script.with_suffix('.ipynb').name} differs from {script.name}: run `make notebooks`")
    assert stored.metadata.get("jupytext", {}).get("formats") == "ipynb,py:percent"
    code = [c for c in stored.cells if c.cell_type == "code"]
    assert code and all(c.get("execution_count") for c in code), f"{script.stem}: not executed"
    assert any(c.get("outputs") for c in code), f"{script.stem}: stored without outputs"
    errors = [o for c in code for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors, errors


@pytest.mark.parametrize("script", [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW_NOTEBOOKS else p
                                    for p in SCRIPTS], ids=[p.stem for p in SCRIPTS])
def test_notebook_executes(script, monkeypatch):
    runner = _runner()
    monkeypatch.setenv("MPLBACKEND", "Agg")  # inherited by the kernel
    monkeypatch.setenv("BISTRIP_JAX_CACHE", "off")
    _ensure_kernel(runner.KERNEL)
    nb = runner.execute(script, timeout=CELL_TIMEOUT_S)  # raises at the first failing cell
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors, errors
    assert any(c.get("outputs") for c in nb.cells if c.cell_type == "code")
