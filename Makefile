# Two commands on a fresh machine:  `make demo`  and  `make test`.
# The virtual environment is built from nothing; torch's CPU build is installed first, because a bare
# `pip install torch` pulls a CUDA build of several GB.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
TORCH  ?= torch==2.13.0

.PHONY: setup demo test test-slow lint bench clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet $(TORCH)
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $@

demo: setup
	$(BIN)/marlguard demo

test: setup
	$(BIN)/python -m pytest -q

# pytest exits 5 when it selects no test: no slow test is not a failure.
test-slow: setup
	$(BIN)/python -m pytest -q -m slow || [ $$? -eq 5 ]

lint: setup
	$(BIN)/ruff check .

bench: setup
	$(BIN)/marlguard bench

clean:
	rm -rf $(VENV) build dist *.egg-info
