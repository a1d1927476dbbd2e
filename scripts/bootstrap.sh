#!/usr/bin/env bash
# Idempotent set-up: Open3D's system libraries, a Python 3.11
# virtual environment, the package.
set -euo pipefail
cd "$(dirname "$0")/.."

missing=()
for pkg in libusb-1.0-0 libgl1 libgomp1 xvfb libxtst6; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
    echo "installing system libraries for Open3D: ${missing[*]}"
    apt-get install -y -q "${missing[@]}" >/dev/null 2>&1 || {
      apt-get update -q >/dev/null && apt-get install -y -q "${missing[@]}" >/dev/null; }
  else
    echo "Open3D needs system libraries: run 'sudo apt-get install -y ${missing[*]}' and retry." >&2
    exit 1
  fi
fi

PYTHON=${PYTHON:-python3.11}
if [ ! -x .venv/bin/python ]; then
  command -v "$PYTHON" >/dev/null || { echo "need $PYTHON on PATH (or set PYTHON=...)" >&2; exit 1; }
  "$PYTHON" -m venv .venv
fi
stamp=.venv/.installed
if [ ! -f "$stamp" ] || [ setup.py -nt "$stamp" ]; then
  .venv/bin/pip install -q --upgrade pip
  .venv/bin/pip install -q -e ".[dev,app,docs]"
  touch "$stamp"
fi

# Headless Chromium, for the test that opens a batch's report page and takes a screenshot.
if ! command -v chromium >/dev/null; then
  if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
    echo "installing chromium for the report page test"
    apt-get install -y -q chromium >/dev/null 2>&1 || { apt-get update -q >/dev/null && apt-get install -y -q chromium >/dev/null; }
  else
    echo "note: chromium not found: the report page test will fail; install it (apt-get install -y chromium)" >&2
  fi
fi

# Blender, for the tests that import a textured copy with its glTF and OBJ importers. Its glTF importer
# needs numpy in Blender's Python, which is Debian's system Python: python3-numpy (Debian's blender
# package does not depend on it).
missing=()
for pkg in blender python3-numpy; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
    echo "installing ${missing[*]} for the Blender import tests"
    apt-get install -y -q "${missing[@]}" >/dev/null 2>&1 || {
      apt-get update -q >/dev/null && apt-get install -y -q "${missing[@]}" >/dev/null; }
  else
    echo "note: ${missing[*]} not found: the Blender import tests will fail; install them" \
      "(apt-get install -y ${missing[*]})" >&2
  fi
fi

# Khronos' glTF validator, for the tests that check every GLB written (project-local, no global npm).
if [ ! -d .tools/node/node_modules/gltf-validator ]; then
  if ! command -v npm >/dev/null && [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
    echo "installing node and npm for the glTF validator"
    apt-get install -y -q nodejs npm >/dev/null 2>&1 || { apt-get update -q >/dev/null && apt-get install -y -q nodejs npm >/dev/null; }
  fi
  if command -v npm >/dev/null; then
    mkdir -p .tools/node
    printf '{"name": "text2mesh-tools", "private": true, "dependencies": {"gltf-validator": "2.0.0-dev.3.10"}}\n' \
      > .tools/node/package.json
    npm install --prefix .tools/node --no-audit --no-fund --silent >/dev/null
  else
    echo "note: node/npm not found: the glTF validator tests will fail; install them (apt-get install -y nodejs npm)" >&2
  fi
fi
