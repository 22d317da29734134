#!/usr/bin/env bash
# The version-sensitive part of the suite on the newest Python this machine has (issue 21).
#
# `make test` runs everything on the venv's Python (3.11 by default: the only one for which the pinned
# CPU torch wheel is at hand).  Float results that depend on the interpreter (Python 3.12 made sum()
# of floats compensated) show up in the run baseline, so this runs, on the newest Python >= 3.12
# found, in a light venv without EvoGym or torch (.venv-newest, a minute to create; pillow for the report
# helpers the skills tests read): the byte-identity
# test of the run baseline (debug protocol: no simulator), the stored-sums test, the body and answer
# parsing tests and the architecture check.  No Python >= 3.12, or packages that cannot be installed,
# is a skip with one line, never a failure; a failing test is a failure.
set -uo pipefail
cd "$(dirname "$0")/.."
VENV=${NEWEST_VENV:-.venv-newest}
cands=()
[ -n "${PYTHON_NEWEST:-}" ] && cands+=("$PYTHON_NEWEST")
for v in 3.14 3.13 3.12; do
  cands+=("python$v")
  for root in "${PYENV_ROOT:-$HOME/.pyenv}/versions" /usr/local/bin /opt/python; do
    for p in "$root"/"$v"*/bin/python3 "$root"/python"$v"; do [ -x "$p" ] && cands+=("$p"); done
  done
done
PY=""
for c in "${cands[@]}"; do
  if "$c" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)' >/dev/null 2>&1; then PY=$c; break; fi
done
if [ -z "$PY" ]; then
  echo "[newest-python] skipped: no working Python >= 3.12 on this machine"
  exit 0
fi
VER=$("$PY" -c 'import platform; print(platform.python_version())')
if [ ! -x "$VENV/bin/python" ] || [ "$("$VENV/bin/python" -c 'import platform; print(platform.python_version())')" != "$VER" ]; then
  rm -rf "$VENV"
  "$PY" -m venv "$VENV" || { echo "[newest-python] skipped: cannot create a venv with $PY"; exit 0; }
fi
if ! "$VENV/bin/python" -m pip install -q "numpy>=1.24" "gymnasium>=1.0" "pyyaml>=6" "jinja2>=3.1" "openai>=1.30" \
      "tqdm>=4.60" "pillow>=9" "pytest>=8" "pytest-timeout>=2" >/dev/null 2>&1; then
  echo "[newest-python] skipped: the test packages cannot be installed for Python $VER"
  exit 0
fi
echo "[newest-python] Python $VER: run baseline, stored sums, bodies, answer parsing, architecture"
PYTHONPATH=src "$VENV/bin/python" -m pytest -q -p no:cacheprovider tests/test_refactor_baseline.py \
  tests/run/test_portable_sums.py tests/skills tests/design/test_body_hostile.py tests/design/test_validity.py \
  tests/test_architecture.py
