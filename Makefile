# Two commands do all the set-up on a fresh machine (README):
#   make run    -- the main job on the paper's default scene, writes out/
#   make test   -- the test suite (also what .ci/run calls)
# and for maintainers: make notebooks (re-execute notebooks/*.ipynb from their percent
# scripts), make bench (the benchmarks, then docs/performance.md and the README's table)
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-slow bench notebooks install clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	$(BIN)/python -m ipykernel install --user --name python3 >/dev/null
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/bistrip diagram --out out/default

# one OpenBLAS thread: its threads only compete with XLA's on these matrix sizes (bistrip_jax/__init__.py).
# TEST_WORKERS pytest processes (pytest-xdist), each test file in one of them: the suite is
# mostly XLA compilation, one core per program, and a file's tests share their programs
TEST_WORKERS ?= 2
PYTEST := OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

test: $(STAMP)
	$(PYTEST) -m "not slow"

test-slow: $(STAMP)
	$(PYTEST) -m slow

BENCHMARKS := threshold_map solve first_solve diagram maps speed_accuracy

bench: $(STAMP)
	for b in $(BENCHMARKS); do $(BIN)/python benchmarks/$$b.py || exit 1; done
	$(BIN)/python benchmarks/performance_page.py

# every notebooks/NN_name.ipynb regenerated from NN_name.py (jupytext) and executed
notebooks: $(STAMP)
	$(BIN)/python notebooks/execute.py

clean:
	rm -rf $(VENV) out .pytest_cache
