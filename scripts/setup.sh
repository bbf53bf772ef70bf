#!/usr/bin/env bash
# All set-up on a fresh Debian 12 machine: Debian's YADE (+ h5py, Siconos for benchmarks, pytest for
# the test that imports the formats module in YADE's Python) and voro++ (+ g++ to build tribogen's
# small program on it) with apt, and the project's venv in .venv/. Idempotent: installs only what is
# missing.
set -euo pipefail
cd "$(dirname "$0")/.."
SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO="sudo"
need=()
for p in yade python3-h5py python3-siconos python3-pytest python3-venv voro++-dev g++; do
  dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
done
if ((${#need[@]})); then
  echo "setup: apt-get install ${need[*]}" >&2
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $($PY --version)" >&2
  $PY -m venv .venv
fi
stamp=.venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)
if [ ! -f "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv/bin/python -m pip install -q -e '.[test]'
  rm -f .venv/.installed-*; touch "$stamp"
fi
# tribogen's voro++ program (tribogen/voro/tribovoro.cpp), rebuilt when its source changes
.venv/bin/python -m tribogen.voro >/dev/null
