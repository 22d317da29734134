#!/usr/bin/env bash
# Idempotent set-up: system packages, EvoGym 2.0.0 built from source for this Python, and the
# autorobotist package (with dev extras) in .venv.  Safe to run again; every step checks first.
#
# Why a source build: evogym 2.0.0 on PyPI declares requires-python <3.11 and bundles pybind11 2.9,
# which does not compile against Python 3.11+ (PyFrameObject became opaque).  We build its sdist with
# pybind11 2.13, lift the Python cap and the numpy<2 pin.  The wheel is cached in .cache/wheels.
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

# 3. EvoGym wheel, built once per Python version and cached.
PYTAG=$("$VPY" -c 'import sys; print(f"cp{sys.version_info[0]}{sys.version_info[1]}")')
mkdir -p "$CACHE/wheels" "$CACHE/build"
WHEEL=$(ls "$CACHE/wheels"/evogym-$EVOGYM_VERSION-$PYTAG-*.whl 2>/dev/null | head -n1 || true)
if [ -z "$WHEEL" ]; then
  log "building evogym $EVOGYM_VERSION from source for $PYTAG (about a minute)"
  SRC="$CACHE/build/evogym-$EVOGYM_VERSION"
  rm -rf "$SRC"
  if [ ! -f "$CACHE/build/evogym-$EVOGYM_VERSION.tar.gz" ]; then
    "$VPY" -m pip download -q --no-deps --no-binary :all: --ignore-requires-python \
      "evogym==$EVOGYM_VERSION" -d "$CACHE/build"
  fi
  tar xzf "$CACHE/build/evogym-$EVOGYM_VERSION.tar.gz" -C "$CACHE/build"
  PB_DIR=$("$VPY" -c 'import pybind11; print(pybind11.get_cmake_dir())')
  "$VPY" - "$SRC" "$PB_DIR" <<'PYEOF'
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
  (cd "$SRC" && "$VPY" -m pip wheel -q --no-deps --no-build-isolation -w "$CACHE/wheels" .)
  WHEEL=$(ls "$CACHE/wheels"/evogym-$EVOGYM_VERSION-$PYTAG-*.whl | head -n1)
  log "built $WHEEL"
fi
if ! "$VPY" -c "import evogym" >/dev/null 2>&1; then
  "$VPY" -m pip install -q --no-deps "$WHEEL"
fi

# 4. torch (CPU build, pinned), then the package itself with dev extras.
if ! "$VPY" -c "import torch" >/dev/null 2>&1; then
  log "installing torch==$TORCH_VERSION (CPU)"
  "$VPY" -m pip install -q "torch==$TORCH_VERSION"
fi
log "installing autorobotist[dev] (editable)"
"$VPY" -m pip install -q -e "$ROOT[dev]"
"$VPY" -c "import evogym, torch, autorobotist; print('[setup] ok: evogym', 'torch', torch.__version__, 'autorobotist', autorobotist.__version__)"
touch "$VENV/.autorobotist-setup"
