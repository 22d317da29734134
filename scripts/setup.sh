#!/usr/bin/env bash
# Idempotent set-up: system packages, EvoGym 2.0.0 built from source for this Python, and the
# autorobotist package (with dev extras) in .venv.  Safe to run again; every step checks first.
#
# Why a source build: evogym 2.0.0 on PyPI declares requires-python <3.11 and bundles pybind11 2.9,
# which does not compile against Python 3.11+ (PyFrameObject became opaque).  We build its sdist with
# pybind11 2.13, lift the Python cap and the numpy<2 pin.  The wheels are cached in .cache/wheels:
# the stock build and the patched one (scripts/evogym_patch), which is installed.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
PY=${PYTHON:-python3}
VENV=${VENV:-$ROOT/.venv}
CACHE=$ROOT/.cache
EVOGYM_VERSION=2.0.0
PYBIND11_VERSION=2.13.6
TORCH_VERSION=2.13.0   # the CPU build; an unpinned torch would pull a multi-GB CUDA build
log() { printf '[setup] %s\n' "$*"; }

# 1. System packages (compilers and X/GL headers for the simulator; xvfb for rendering; chromium for the
#    headless-browser checks of the HTML report).
APT_PKGS="cmake g++ make xorg-dev libglu1-mesa-dev xvfb chromium"
missing=""
for p in $APT_PKGS; do dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"; done
if [ -n "$missing" ]; then
  if [ "$(id -u)" = 0 ]; then
    log "installing Debian packages:$missing"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends $missing >/dev/null
  else
    log "WARNING: missing Debian packages:$missing (not root: install them with sudo apt-get install$missing)"
  fi
fi

# 2. Virtual environment.
if [ ! -x "$VENV/bin/python" ]; then
  log "creating $VENV"
  "$PY" -m venv "$VENV"
fi
VPY="$VENV/bin/python"
"$VPY" -m pip install -q --upgrade pip >/dev/null 2>&1 || true
"$VPY" -m pip install -q "setuptools<81" wheel "pybind11==$PYBIND11_VERSION"

# 3. EvoGym wheels, built once per Python version and cached: the stock build (the sdist with the
#    build fixes above only) and the patched build (the same plus scripts/evogym_patch: the
#    "fast-static" simulator, bit-identical and several times faster; it also ships the stock
#    extension, selected at import time with AUTOROBOTIST_SIMULATOR=stock).  The patched one is
#    installed.
PYTAG=$("$VPY" -c 'import sys; print(f"cp{sys.version_info[0]}{sys.version_info[1]}")')
mkdir -p "$CACHE/wheels" "$CACHE/build"
PB_DIR=$("$VPY" -c 'import pybind11; print(pybind11.get_cmake_dir())')
PATCH_ID=$("$VPY" "$ROOT/scripts/evogym_patch/apply.py" --print-id)
prepare_src() {  # prepare_src DIR: fresh sdist in DIR with the build fixes applied
  local src=$1
  rm -rf "$src"
  if [ ! -f "$CACHE/build/evogym-$EVOGYM_VERSION.tar.gz" ]; then
    "$VPY" -m pip download -q --no-deps --no-binary :all: --ignore-requires-python \
      "evogym==$EVOGYM_VERSION" -d "$CACHE/build"
  fi
  mkdir -p "$src.tmp"
  tar xzf "$CACHE/build/evogym-$EVOGYM_VERSION.tar.gz" -C "$src.tmp"
  mv "$src.tmp/evogym-$EVOGYM_VERSION" "$src"
  rmdir "$src.tmp"
  "$VPY" - "$src" "$PB_DIR" <<'PYEOF'
import pathlib, re, sys
src, pb = pathlib.Path(sys.argv[1]), sys.argv[2]
cm = src / "evogym/simulator/externals/CMakeLists.txt"
text = cm.read_text()
text = text.replace("add_subdirectory(pybind11)",
                    f'find_package(pybind11 CONFIG REQUIRED GLOBAL PATHS "{pb}")')
cm.write_text(text)
pp = src / "pyproject.toml"
t = pp.read_text()
t = re.sub(r'requires-python = "[^"]*"', 'requires-python = ">=3.7"', t)
t = t.replace('"numpy<2.0.0"', '"numpy"')
pp.write_text(t)
# setup.py builds with -j8; follow the machine instead.
sp = src / "setup.py"
sp.write_text(sp.read_text().replace("'-j8'", "'-j%d' % (os.cpu_count() or 2)"))
PYEOF
}
STOCK_WHEEL=$(ls "$CACHE/wheels"/evogym-$EVOGYM_VERSION-$PYTAG-*.whl 2>/dev/null | head -n1 || true)
if [ -z "$STOCK_WHEEL" ]; then
  log "building stock evogym $EVOGYM_VERSION from source for $PYTAG (about a minute)"
  SRC="$CACHE/build/evogym-$EVOGYM_VERSION"
  prepare_src "$SRC"
  (cd "$SRC" && "$VPY" -m pip wheel -q --no-deps --no-build-isolation -w "$CACHE/wheels" .)
  STOCK_WHEEL=$(ls "$CACHE/wheels"/evogym-$EVOGYM_VERSION-$PYTAG-*.whl | head -n1)
  log "built $STOCK_WHEEL"
fi
PATCHED_DIR="$CACHE/wheels/$PATCH_ID"
WHEEL=$(ls "$PATCHED_DIR"/evogym-$EVOGYM_VERSION-$PYTAG-*.whl 2>/dev/null | head -n1 || true)
if [ -z "$WHEEL" ]; then
  log "building patched evogym $EVOGYM_VERSION ($PATCH_ID) for $PYTAG (about a minute)"
  SRC="$CACHE/build/evogym-$EVOGYM_VERSION-patched"
  prepare_src "$SRC"
  STOCK_SO_DIR="$CACHE/build/stock-so"
  rm -rf "$STOCK_SO_DIR"
  STOCK_SO=$("$VPY" - "$STOCK_WHEEL" "$STOCK_SO_DIR" <<'PYEOF'
import pathlib, sys, zipfile
whl, out = sys.argv[1], pathlib.Path(sys.argv[2])
names = [n for n in zipfile.ZipFile(whl).namelist() if n.startswith("evogym/simulator_cpp") and n.endswith(".so")]
if len(names) != 1:
    sys.exit(f"stock wheel {whl}: expected one evogym/simulator_cpp*.so, found {names}")
out.mkdir(parents=True)
(out / pathlib.Path(names[0]).name).write_bytes(zipfile.ZipFile(whl).read(names[0]))
print(out / pathlib.Path(names[0]).name)
PYEOF
)
  "$VPY" "$ROOT/scripts/evogym_patch/apply.py" "$SRC" --stock-so "$STOCK_SO" >/dev/null
  mkdir -p "$PATCHED_DIR"
  (cd "$SRC" && "$VPY" -m pip wheel -q --no-deps --no-build-isolation -w "$PATCHED_DIR" .)
  WHEEL=$(ls "$PATCHED_DIR"/evogym-$EVOGYM_VERSION-$PYTAG-*.whl | head -n1)
  log "built $WHEEL"
fi
INSTALLED=$(AUTOROBOTIST_SIMULATOR=patched "$VPY" -c \
  "import evogym.simulator_cpp as s; print(getattr(s, 'AUTOROBOTIST_PATCH_ID', getattr(s, 'AUTOROBOTIST_SIMULATOR_BUILD', 'stock')))" 2>/dev/null || true)
if [ "$INSTALLED" != "$PATCH_ID" ]; then
  log "installing evogym with the $PATCH_ID simulator (was: ${INSTALLED:-none})"
  "$VPY" -m pip install -q --no-deps --force-reinstall "$WHEEL"
fi

# 4. torch (CPU build, pinned), then the package itself with dev extras.
# TORCH_INDEX_URL (e.g. https://download.pytorch.org/whl/cpu) is where pip looks for torch, for a
# Python whose CPU wheel is not at hand: from PyPI alone `torch==X` is the multi-GB CUDA build.
if ! "$VPY" -c "import torch" >/dev/null 2>&1; then
  log "installing torch==$TORCH_VERSION (CPU)${TORCH_INDEX_URL:+ from $TORCH_INDEX_URL}"
  "$VPY" -m pip install -q "torch==$TORCH_VERSION" ${TORCH_INDEX_URL:+--index-url "$TORCH_INDEX_URL"}
fi
log "installing autorobotist[dev] (editable)"
"$VPY" -m pip install -q -e "$ROOT[dev]"
"$VPY" -c "import evogym.simulator_cpp as s, torch, autorobotist; print('[setup] ok: evogym simulator', getattr(s, 'AUTOROBOTIST_SIMULATOR_BUILD', 'stock'), 'torch', torch.__version__, 'autorobotist', autorobotist.__version__)"
touch "$VENV/.autorobotist-setup"
