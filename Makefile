# Two commands on a fresh machine:  `make demo`  and  `make test`.
# The virtual environment is built from nothing; torch's CPU build is installed first, because a bare
# `pip install torch` pulls a CUDA build of several GB.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
TORCH  ?= torch==2.13.0

.PHONY: setup demo test test-slow lint bench reproduce refresh-shipped clean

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

# Every table and figure of generator/RESULTS.md and detector/RESULTS.md, into out/reproduce (minutes); the
# shipped results are soft, so this runs soft and compares with them (sampled is the default execution).
reproduce: setup
	$(BIN)/marlguard reproduce --execution soft

# Maintainers only: rebuild the shipped calibration tables and detector model sets IN PLACE, with the
# settings their manifests record (hours). Nothing else writes into the shipped folders.
# Calibration tables of both execution modes, each into its own folder (calibrations/<mode>/); black-box
# tables use the shipped black-box models of the same mode (blackbox_models/<mode>/<env>/).
CALIBRATIONS := generator/attacks/calibrations
MODES        := soft sampled
refresh-shipped: setup
	for mode in $(MODES); do \
	  $(BIN)/marlguard calibrate --setting white --episodes 5000 --execution $$mode --out $(CALIBRATIONS)/$$mode && \
	  $(BIN)/marlguard calibrate --setting black --attack timed --episodes 3000 --execution $$mode --out $(CALIBRATIONS)/$$mode && \
	  $(BIN)/marlguard calibrate --setting black --attack counterfactual stealthy --episodes 400 --execution $$mode \
	    --out $(CALIBRATIONS)/$$mode || exit 1; \
	done
	$(BIN)/python -m marlguard.tools.commands.ship_model_sets --episodes 8800 --epochs 3 --execution soft --out detector/model_sets
	$(BIN)/python -m marlguard.tools.commands.ship_model_sets --episodes 8800 --epochs 3 --execution sampled --out detector/model_sets

clean:
	rm -rf $(VENV) build dist *.egg-info
