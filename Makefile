# The two commands a new user needs: `make demo` and `make test`. Both run the set-up first.
VENV  ?= .venv
PY    := $(VENV)/bin/python
STAMP := $(VENV)/.autorobotist-setup
DEMO_OUT ?= demo-out

.PHONY: setup demo test test-llm lint bench clean

$(STAMP): pyproject.toml scripts/setup.sh scripts/evogym_patch/apply.py scripts/evogym_patch/FastStatic.cpp
	bash scripts/setup.sh

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/autorobotist demo --out $(DEMO_OUT)

test: $(STAMP)
	$(PY) -m ruff check src tests bench
	$(PY) -m pytest -q

# Opt-in: the tests against a real llama.cpp server (llama-cpp-python, a CPU-only source build; see the
# README's "Tests against a real LLM server") on a tiny model the tests write; installed on first use.
test-llm: $(STAMP)
	@$(PY) -c "import llama_cpp.server.app, gguf" >/dev/null 2>&1 || { \
	  echo "[test-llm] installing llama-cpp-python[server] (built from source, CPU only) and gguf into $(VENV)"; \
	  CMAKE_ARGS="$${CMAKE_ARGS:--DLLAVA_BUILD=OFF}" $(PY) -m pip install -q -e ".[llm-server]"; }
	$(PY) -m pytest -q -m real_llm tests/llm

lint: $(STAMP)
	$(PY) -m ruff check src tests bench

bench: $(STAMP)
	$(PY) bench/bench_sim.py
	$(PY) bench/bench_protocols.py

clean:
	rm -rf $(VENV) .cache $(DEMO_OUT)
