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
# The NSCD engine's numba kernels, compiled ahead of the first run into numba's cache (cache=True:
# solver/**/__pycache__/*.nbi, *.nbc of this checkout, or $NUMBA_CACHE_DIR when set): a short run of
# the demo's scene on the tiny sample, plain and cohesive (the cohesive law has kernels of its
# own). A fresh clone's first run otherwise spends ~150 s compiling. Done again when the solver's
# sources change (a stamp beside the cache: deleting the cache deletes it).
sources=$(find solver -name '*.py' -print0 | sort -z | xargs -0 sha1sum | sha1sum | cut -c1-12)
stamp_dir=${NUMBA_CACHE_DIR:-solver/__pycache__}
if [ ! -f "$stamp_dir/.warm-$sources" ]; then
  warm=$(mktemp -d)
  trap 'rm -rf "$warm"' EXIT
  t0=$(date +%s)
  .venv/bin/python -m tribogen generate configs/samples/tiny.toml -o "$warm/tiny.h5" >/dev/null 2>&1
  for cohesion in 0.0 0.01; do
    .venv/bin/python -m comparisons scene configs/scenes/demo_agree.toml --sample "$warm/tiny.h5" \
      --pressure 5e6 --set physics.cohesion=$cohesion --set run.duration=6e-7 --set run.snapshot_times=[6e-7] \
      -o "$warm/warm.toml" >/dev/null 2>&1
    NUMBA_NUM_THREADS=1 .venv/bin/python -m solver run "$warm/warm.toml" -o "$warm/warm.h5" \
      --progress-interval 1e9 >/dev/null 2>"$warm/warm.log" \
      || { echo "setup: the NSCD warm-up run failed:" >&2; tail -n 5 "$warm/warm.log" >&2; exit 1; }
  done
  mkdir -p "$stamp_dir"
  rm -f "$stamp_dir"/.warm-*
  touch "$stamp_dir/.warm-$sources"
  echo "setup: NSCD kernels compiled into numba's cache ($(( $(date +%s) - t0 )) s)" >&2
fi
