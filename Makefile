# The two commands a new user needs: `make demo` and `make test`. Both run the set-up first.
VENV  ?= .venv
PY    := $(VENV)/bin/python
STAMP := $(VENV)/.autorobotist-setup
DEMO_OUT ?= demo-out

.PHONY: setup demo test lint bench clean

$(STAMP): pyproject.toml scripts/setup.sh scripts/evogym_patch/apply.py scripts/evogym_patch/FastStatic.cpp
	bash scripts/setup.sh

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/autorobotist demo --out $(DEMO_OUT)

test: $(STAMP)
	$(PY) -m ruff check src tests bench
	$(PY) -m pytest -q

lint: $(STAMP)
	$(PY) -m ruff check src tests bench

bench: $(STAMP)
	$(PY) bench/bench_sim.py
	$(PY) bench/bench_protocols.py

clean:
	rm -rf $(VENV) .cache $(DEMO_OUT)
