#!/usr/bin/env bash
# Build once, install on every node: the wheels and pinned requirements a Ray cluster node needs, in
# .cache/wheels/cluster/ (docs/cluster.md).  Run on the machine that ran scripts/setup.sh (same OS and
# Python minor version as the nodes: the EvoGym wheel is compiled).
#   .cache/wheels/cluster/autorobotist-*.whl    this checkout
#   .cache/wheels/cluster/evogym-*.whl          the patched EvoGym build that setup.sh installed
#   .cache/wheels/cluster/requirements.txt      every other package, pinned to this venv's versions
#                                               (--all: setuptools too, which EvoGym needs below 81)
#   .cache/wheels/cluster/python-version.txt    this venv's Python: nodes and driver must run exactly it
#                                               (Ray refuses a patch-level mismatch)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
OUT=${OUT:-.cache/wheels/cluster}
[ -f "$VENV/.autorobotist-setup" ] || bash scripts/setup.sh
VPY="$VENV/bin/python"
PATCH_ID=$("$VPY" scripts/evogym_patch/apply.py --print-id)
rm -rf "$OUT"
mkdir -p "$OUT"
cp "${CACHE:-.cache}/wheels/$PATCH_ID"/evogym-*.whl "$OUT"/
"$VPY" -m pip wheel -q --no-deps --no-build-isolation -w "$OUT" .
"$VPY" -m pip freeze --all --exclude-editable --exclude evogym --exclude autorobotist --exclude pip \
  > "$OUT/requirements.txt"
grep -q '^setuptools==' "$OUT/requirements.txt" || { echo "[cluster_wheels] setuptools missing from the venv" >&2; exit 1; }
"$VPY" -c 'import platform; print(platform.python_version())' > "$OUT/python-version.txt"
echo "[cluster_wheels] $(ls "$OUT" | tr '\n' ' ')"
