# The two commands a new user needs: `make demo` and `make test`. Both run the set-up first.
VENV  ?= .venv
PY    := $(VENV)/bin/python
STAMP := $(VENV)/.autorobotist-setup
DEMO_OUT ?= demo-out

.PHONY: setup demo test test-llm test-cluster test-stress lint bench clean

$(STAMP): pyproject.toml scripts/setup.sh scripts/evogym_patch/apply.py scripts/evogym_patch/FastStatic.cpp
	bash scripts/setup.sh

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/autorobotist demo --out $(DEMO_OUT)

test: $(STAMP)
	$(PY) -m ruff check src tests bench studies
	$(PY) -m pytest -q

# Opt-in: the tests against a real llama.cpp server (llama-cpp-python, a CPU-only source build; see the
# README's "Tests") on a tiny model the tests write; installed on first use.
test-llm: $(STAMP)
	@$(PY) -c "import llama_cpp.server.app, gguf" >/dev/null 2>&1 || { \
	  echo "[test-llm] installing llama-cpp-python[server] (built from source, CPU only) and gguf into $(VENV)"; \
	  CMAKE_ARGS="$${CMAKE_ARGS:--DLLAVA_BUILD=OFF}" $(PY) -m pip install -q -e ".[llm-server]"; }
	$(PY) -m pytest -q -m real_llm tests/llm

# Opt-in (long: 33 minutes on a loaded 2-core machine): docs/cluster.md §1 followed literally -- scripts/cluster_wheels.sh into a temp folder,
# a fresh venv from its requirements.txt and wheels, `autorobotist doctor` on a one-node Ray cluster started from it
test-cluster: $(STAMP)
	$(PY) -m pytest -q -m cluster_install tests/cli/test_cluster_install.py

# For contributors, not CI: the suite N times under a busy load on every core, one row per run in
# bench/data/suite-stress.jsonl (bench/bench_suite_stress.py; STRESS="--load external ..." for a load already there)
N ?= 5
STRESS ?=
test-stress: $(STAMP)
	$(PY) bench/run.py suite-stress --runs $(N) $(STRESS)

lint: $(STAMP)
	$(PY) -m ruff check src tests bench studies

# A quick benchmark (a few minutes on 2 cores, no network, no GPU) through the benchmarks' entry point
# bench/run.py: the simulator builds side by side on one body per task and size, the fitness protocols'
# timing on the sample bodies, and a check that the cost model's calibration matches the data rows. It
# prints its results and leaves bench/RESULTS.md alone (`python bench/run.py report` writes that page from
# bench/data; `python bench/run.py --help` lists every benchmark).
BENCH_OUT ?= /tmp/autorobotist-bench
bench: $(STAMP)
	$(PY) bench/run.py quick --out $(BENCH_OUT)

clean:
	rm -rf $(VENV) .cache $(DEMO_OUT)
