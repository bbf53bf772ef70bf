#!/usr/bin/env bash
# The README's main job (`make demo`, after `make setup`): both engines on one scene where they are
# expected to agree, in demo/ (or $DEMO_DIR):
#   1. tribogen generates the tiny sample (45 grains, $AGREE_SAMPLE)   -> demo/sample.h5
#   2. the agreement scene is written beside it ($AGREE_TEMPLATE)     -> demo/agree.toml
#      (in both engines' valid regime: sliding at 0.1 m/s under 5 MPa with YADE at
#      E = 2.1e11 Pa, a penalty near the rigid limit: the template says why each value)
#   3. the NSCD engine runs it (one core: its kernels were compiled into numba's cache by
#      `make setup`), then YADE alone on the free cores (`yade -jN`)
#                                                                  -> demo/nscd.h5, demo/yade.h5
#   4. the cross-engine report, YADE as the reference              -> demo/report/index.html
#      ending with its verdict: "agree" is expected here; anything else exits 3
# DEMO_SURROGATE=1 then adds the second, explained example: the fast surrogate of the default
# validation scene on the default sample (configs/scenes/default_shear.toml, YADE 100x too soft
# for the rigid limit at 500 MPa), NSCD then YADE as above -> demo/surrogate/, whose verdict is
# "disagree" (README, "Why the engines disagree").
# Each stage's wall time goes to demo/timings.txt. Any failing stage stops the script with a
# message and a non-zero status; nothing is skipped or faked.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${DEMO_PYTHON:-.venv/bin/python}   # tests: the interpreter of the pipeline
OUT=${DEMO_DIR:-demo}
AGREE_SAMPLE=configs/samples/tiny.toml
AGREE_TEMPLATE=configs/scenes/demo_agree.toml
AGREE_PRESSURE=5e6  # Pa (see the template)
# the surrogate (DEMO_SURROGATE=1): DEMO_SAMPLE_CONFIG=configs/samples/tiny.toml runs it on 45 grains
SAMPLE_CONFIG=${DEMO_SAMPLE_CONFIG:-configs/samples/default.toml}
SCENE_TEMPLATE=configs/scenes/default_shear.toml
PRESSURE=5e8        # Pa: the paper's 125 N on 500 um x 500 um
# s per engine: a run past this is stopped (TERM, then KILL 30 s later) and counts as failed;
# YADE's CGAL has been seen to spend minutes in one intersection (yade::Simplify)
ENGINE_TIMEOUT=${DEMO_ENGINE_TIMEOUT:-600}
# Tests only: a program run as `STANDIN ENGINE THREADS SCENE RESULTS` instead of either engine
STANDIN=${DEMO_ENGINE_STANDIN:-}

fail() { echo "demo: $*" >&2; exit 1; }

[ -x "$PY" ] || fail "$PY missing: run 'make setup' first"
for f in "$AGREE_SAMPLE" "$AGREE_TEMPLATE" "$SAMPLE_CONFIG" "$SCENE_TEMPLATE" solver/run.py yade_runs/run_scene.py; do
  [ -f "$f" ] || fail "$f does not exist: that part of the pipeline is not runnable yet"
done
[ -n "$STANDIN" ] || command -v yade >/dev/null || fail "yade is not on PATH (scripts/setup.sh installs Debian's yade)"

# YADE's threads: the cores not busy (the CPU count less the 1-minute load, at least 1), or
# DEMO_YADE_THREADS; the NSCD run is done by then
free_cores() {
  awk -v n="$(nproc)" '{ f = int(n - $1 + 0.5); if (f < 1) f = 1; if (f > n) f = n; print f }' /proc/loadavg
}
YADE_THREADS=${DEMO_YADE_THREADS:-$(free_cores)}

mkdir -p "$OUT"
TIMINGS="$OUT/timings.txt"
: > "$TIMINGS"
T_START=$(date +%s.%N)
elapsed() { awk -v a="$1" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }'; }
record() { printf '%-18s %8.1f s\n' "$1" "$2" | tee -a "$TIMINGS" >&2; }

# run_engine DIR NAME CMD...: CMD's output, prefixed with [NAME], to stderr and to DIR/NAME.log;
# its exit status to DIR/NAME.rc. YADE's CGAL intersection warnings ("Unhandled switch case")
# come thousands a second: they are counted in the log, not printed.
run_engine() {
  local dir=$1 name=$2; shift 2
  rm -f "$dir/$name.rc"
  { local t0; t0=$(date +%s.%N)
    set +e; "$@"; echo $? > "$dir/$name.rc"; set -e
    elapsed "$t0" > "$dir/$name.seconds"
  } 2>&1 | awk -v name="$name" '
      /Unhandled switch case/ { spam++; next }
      { print "[" name "] " $0; fflush() }
      END { if (spam) print "[" name "] (" spam " CGAL \"Unhandled switch case\" warnings not shown)" }' \
    | tee "$dir/$name.log" >&2
}

# run_nscd DIR SCENE / run_yade DIR SCENE THREADS: one engine on SCENE, results DIR/<engine>.h5
run_nscd() {
  if [ -n "$STANDIN" ]; then run_engine "$1" nscd "$STANDIN" nscd 1 "$2" "$1/nscd.h5"; return; fi
  run_engine "$1" nscd timeout --kill-after=30 "$ENGINE_TIMEOUT" env NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 \
    "$PY" -m solver run "$2" -o "$1/nscd.h5"
}
run_yade() {
  if [ -n "$STANDIN" ]; then run_engine "$1" yade "$STANDIN" yade "$3" "$2" "$1/yade.h5"; return; fi
  local jobs=(); [ "$3" -gt 1 ] && jobs=("-j$3")
  # YADE runs Debian's python3.11 and numpy: a clean environment, nothing of the venv
  run_engine "$1" yade timeout --kill-after=30 "$ENGINE_TIMEOUT" env -i HOME="$HOME" LANG=C.UTF-8 \
    PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    yade -n "${jobs[@]}" -x yade_runs/run_scene.py "$2" "$1/yade.h5"
}

# check DIR: the engines' exit statuses; with one failed, the other's report alone and exit 1
check() {
  local dir=$1 failed=() passed=() name rc
  for name in nscd yade; do
    rc=$(cat "$dir/$name.rc" 2>/dev/null || echo "none")
    if [ "$rc" != 0 ]; then
      case "$rc" in
        124) echo "demo: $name stopped at the time limit, ${ENGINE_TIMEOUT} s (DEMO_ENGINE_TIMEOUT)" >&2 ;;
        137) echo "demo: $name killed (the time limit of ${ENGINE_TIMEOUT} s, or a signal)" >&2 ;;
      esac
      echo "demo: $name failed (exit status $rc); last lines of $dir/$name.log:" >&2
      tail -n 15 "$dir/$name.log" >&2
      failed+=("$name")
    else
      record "$dir: $name" "$(cat "$dir/$name.seconds")"
      passed+=("$name")
    fi
  done
  rm -rf "$dir"/report_*_only
  if ((${#failed[@]})); then
    # what did run is still shown, under a name that says it is not the comparison
    if ((${#passed[@]})); then
      "$PY" -m comparisons report "$dir/${passed[0]}.h5" -o "$dir/report_${passed[0]}_only" >/dev/null
      echo "demo: the ${passed[0]} results alone are in $dir/report_${passed[0]}_only/index.html" >&2
    fi
    fail "${failed[*]} failed: no cross-engine report"
  fi
}

# report DIR: the cross-engine report of DIR (YADE the reference); prints the verdict
report() {
  local t; t=$(date +%s.%N)
  "$PY" -m comparisons report "$1/yade.h5" "$1/nscd.h5" -o "$1/report" 2>&1 >/dev/null | tee "$1/report.log" >&2
  record "$1: report" "$(elapsed "$t")"
  "$PY" -c 'import json, sys; print(json.load(open(sys.argv[1]))["comparison"]["verdict"])' \
    "$1/report/summary.json"
}

# ---- 1. the agreement: both engines in their valid regime
t=$(date +%s.%N)
"$PY" -m tribogen generate "$AGREE_SAMPLE" -o "$OUT/sample.h5" >/dev/null
record generate "$(elapsed "$t")"
"$PY" -m comparisons scene "$AGREE_TEMPLATE" --sample "$OUT/sample.h5" --pressure "$AGREE_PRESSURE" \
  --set "yade.threads=$YADE_THREADS" -o "$OUT/agree.toml" >/dev/null
rm -f "$OUT/nscd.h5" "$OUT/yade.h5"
run_nscd "$OUT" "$OUT/agree.toml"
echo "demo: YADE on $YADE_THREADS thread(s)" >&2
run_yade "$OUT" "$OUT/agree.toml" "$YADE_THREADS"
check "$OUT"
verdict=$(report "$OUT")

# ---- 2. (DEMO_SURROGATE=1) the fast surrogate, expected to disagree
if [ "${DEMO_SURROGATE:-0}" = 1 ]; then
  SUR="$OUT/surrogate"
  mkdir -p "$SUR"
  "$PY" -m tribogen generate "$SAMPLE_CONFIG" -o "$SUR/sample.h5" >/dev/null
  "$PY" -m comparisons scene "$SCENE_TEMPLATE" --sample "$SUR/sample.h5" --pressure "$PRESSURE" \
    -o "$SUR/default_shear.toml" >/dev/null
  rm -f "$SUR/nscd.h5" "$SUR/yade.h5"
  run_nscd "$SUR" "$SUR/default_shear.toml"
  run_yade "$SUR" "$SUR/default_shear.toml" "$YADE_THREADS"
  check "$SUR"
  sur_verdict=$(report "$SUR")
  echo "demo: the surrogate ($SUR/report/index.html): verdict $sur_verdict, as expected of a YADE" \
       "100x too soft for the rigid limit (its grains overlap by tens of % of a grain; README," \
       "\"Why the engines disagree\")" >&2
fi

record total "$(elapsed "$T_START")"
echo "demo: report in $OUT/report/index.html, timings in $TIMINGS" >&2
if [ "$verdict" != agree ]; then
  echo "demo: verdict: $verdict, where agreement is expected (both engines in their valid regime)" >&2
  exit 3
fi
echo "demo: verdict: agree (both engines in their valid regime)" >&2
