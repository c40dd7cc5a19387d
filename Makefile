# hompc: every target creates the environment it needs from environment-lock.txt.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.lock-installed
export OPENBLAS_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1
export PYDEVD_DISABLE_FILE_VALIDATION ?= 1
FIGURES_DIR ?= figures

.PHONY: env test unit notebooks book figures lab lint format lock clean help

help:
	@echo "make book     regenerate the figures and tables, run every notebook, build the HTML book"
	@echo "make test     unit and property tests, every notebook (pytest --nbmake), the book, a browser check"
	@echo "make figures  regenerate the paper's figures and tables into $(FIGURES_DIR)/"
	@echo "make lab      open the notebooks in JupyterLab"
	@echo "make lint     ruff check + format check"
	@echo "make lock     recompile environment-lock.txt from requirements.in (uv, hashes)"
	@echo "make env      create $(VENV) from the lock (only when the lock changed)"
	@echo "make clean    remove the environment and build outputs"

env: $(STAMP)

# Re-created only when the lock (or pyproject) is newer than the last install.
$(STAMP): environment-lock.txt pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --require-hashes --no-deps -r environment-lock.txt 2>&1 | grep -v "is ignored: it is neither" || true
	@$(BIN)/python -m pip check >/dev/null || { $(BIN)/python -m pip check; exit 1; }
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e . 2>&1 | grep -v "is ignored: it is neither" || true
	@$(BIN)/python -c "import hompc, casadi, cvxpy, quadprog" || { echo "environment is incomplete"; exit 1; }
	@touch $(STAMP)

# Unit, property and claim tests; every notebook; the book with -W; the book in a browser.
test: env
	$(BIN)/python -m pytest tests --ignore=tests/browser
	$(BIN)/python -m pytest --nbmake --nbmake-timeout=1800 notebooks
	$(MAKE) --no-print-directory book
	$(BIN)/python -m pytest tests/browser

unit: env
	$(BIN)/python -m pytest tests --ignore=tests/browser

notebooks: env
	$(BIN)/python -m pytest --nbmake --nbmake-timeout=1800 notebooks

book: env figures
	rm -rf book/_build
	$(BIN)/jupyter-book build book -W -n --keep-going
	@echo
	@echo "Book built: open $(CURDIR)/book/_build/html/index.html"

figures: env
	$(BIN)/python -m hompc figures --out $(FIGURES_DIR)

lab: env
	$(BIN)/jupyter lab notebooks

lint: env
	$(BIN)/ruff check hompc tests notebooks
	$(BIN)/ruff format --check hompc tests

format: env
	$(BIN)/ruff format hompc tests
	$(BIN)/ruff check --fix hompc tests notebooks

lock: env
	$(BIN)/uv pip compile requirements.in --generate-hashes --python-version 3.11.7 \
		--python-platform x86_64-manylinux_2_28 -o environment-lock.txt

clean:
	rm -rf $(VENV) book/_build $(FIGURES_DIR) .pytest_cache .ruff_cache .hypothesis
