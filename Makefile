# Every target sets itself up: `make demo` and `make test` work on a fresh clone.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The real data beside a checkout (as CI lays it out) unless UPTOR_SIM_DATA says otherwise.
ifneq ($(wildcard ../shared/data/cmu),)
export UPTOR_SIM_DATA ?= $(abspath ../shared/data)
endif

.PHONY: venv demo test bench lint clean

venv: $(STAMP)

$(STAMP): pyproject.toml constraints/cpu.txt
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints/cpu.txt -e '.[test,dev,rl,ray]'
	touch $(STAMP)

# The first run downloads the clips the demo reads (CMU test subjects, Bandai test styles, the scenarios'
# clips; the Bandai licence is shown first) into $$UPTOR_SIM_DATA or the user data folder; later runs skip them.
demo: $(STAMP)
	$(BIN)/uptor-sim data fetch demo
	$(BIN)/uptor-sim demo

test: $(STAMP)
	$(BIN)/python -m pytest -n 2 -q

bench: $(STAMP)
	$(BIN)/uptor-sim bench data --out runs/bench
	$(BIN)/uptor-sim bench forecast --out runs/bench
	$(BIN)/uptor-sim bench env --out runs/bench

lint: $(STAMP)
	$(BIN)/ruff check uptor_sim tests
	$(BIN)/ruff format --check uptor_sim tests

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache
