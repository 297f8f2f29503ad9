#!/usr/bin/env bash
# Install what the tests need (system packages where this is a Debian-like machine and we are root, then a
# virtual environment with the project and its test extras) and run the test suite. Arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."

# xvfb for the real-window tests; Mesa (llvmpipe) for OpenGL through EGL offscreen and GLX in Xvfb
# jackd2 and libasound2 for MIDI through python-rtmidi on a JACK dummy server
# chromium for the three.js playback test (headless, through puppeteer-core from tools/package.json)
# gcc for the engine's compiled steady frame (puppet/live/_frame.c, built by the install)
SYSTEM_PACKAGES=(xvfb xauth libegl1 libegl-mesa0 libgl1 libglx-mesa0 libgl1-mesa-dri jackd2 libasound2 chromium gcc)

if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  missing=()
  for p in "${SYSTEM_PACKAGES[@]}"; do
    dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test,opensim]"
# the compiled frame is optional for a user, not for the tests: where a C compiler is, it must have been built
if command -v cc >/dev/null 2>&1 && ! .venv/bin/python -c "import puppet.live._frame" 2>/dev/null; then
  echo "puppet/live/_frame.c was not built though a C compiler is here: see the pip install output" >&2
  exit 1
fi
# Blender as a Python module for the .glb import test, in an environment of its own (bpy pins numpy below 2);
# FACEPUPPET_BLENDER=0 skips it, and so does a Python bpy has no wheel for
if [ "${FACEPUPPET_BLENDER:-1}" != 0 ] && "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
  [ -x .venv-blender/bin/python ] || "$PY" -m venv .venv-blender
  if .venv-blender/bin/python -m pip install -q "bpy==5.0.1"; then
    export FACEPUPPET_BLENDER_PYTHON="$PWD/.venv-blender/bin/python"
  else
    echo "bpy could not be installed: the Blender test will skip"
  fi
fi
# the Khronos glTF validator and three.js with puppeteer-core, for the .glb export tests (Node.js and npm come
# with the machine)
if command -v npm >/dev/null 2>&1; then
  npm install --prefix tools --no-package-lock --no-audit --no-fund --silent >/dev/null
fi
.venv/bin/ruff check .
exec .venv/bin/python -m pytest "$@"
