#!/usr/bin/env bash
# Builds the libFuzzer targets (fuzz/, clang++-14, ASan + UBSan) in build-fuzz/ and runs each one for
# SECONDS seconds (default 60), two or more at once (one per core). Exits non-zero if any target finds a crash, a
# sanitizer report, a timeout or an out-of-memory; the reproducing input is kept under
# build-fuzz/artifacts/<target>/ and its path printed.
#   scripts/fuzz.sh [SECONDS]        PSMNET_FUZZ_RUNS=N runs N inputs per target instead of a time limit
#   PSMNET_FUZZ_TARGETS="npy pfm"    runs only those targets
set -uo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_TARGET="${1:-60}"
CXX_FUZZ="${CXX_FUZZ:-clang++-14}"
TARGETS="${PSMNET_FUZZ_TARGETS:-checkpoint_zip checkpoint_legacy unpickler npy pfm calib}"
B=build-fuzz

cmake -S . -B "$B" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER="$CXX_FUZZ" \
  -DPSMNET_BUILD_FUZZERS=ON -DPSMNET_BUILD_TESTS=OFF >/dev/null || exit 1
# shellcheck disable=SC2086
cmake --build "$B" -j2 --target $(for t in $TARGETS; do echo "fuzz_$t"; done) >/dev/null || exit 1

# Seeds: the committed fuzz/seeds/<target>/ plus the fixtures that fit the target. libFuzzer reads them
# and adds what it finds to build-fuzz/corpus/<target>/, which later runs start from.
seed_files() {
  case "$1" in
    checkpoint_zip)
      for f in tests/data/tiny/*.tar tests/data/hostile/*.tar; do
        head -c 2 "$f" 2>/dev/null | grep -q PK && echo "$f"
      done ;;
    checkpoint_legacy)
      for f in tests/data/tiny/*.tar tests/data/hostile/*.tar tests/data/hostile/*.pkl; do
        head -c 2 "$f" 2>/dev/null | grep -q PK || echo "$f"
      done ;;
    unpickler) ls tests/data/hostile/*.pkl ;;
    *) ;;
  esac
}
max_len() {
  case "$1" in
    npy|pfm|calib) echo 4096 ;;
    *) echo 16384 ;;  # the tiny checkpoints are < 5 KB; the real data.pkl seeds are used as a 16 KB prefix
  esac
}

# One target's run; its verdict line goes to $B/verdict_<target>.
fuzz_one() {
  local t=$1 seeds="$B/seeds/$1" corpus="$B/corpus/$1" artifacts="$B/artifacts/$1/" limit log rc execs
  rm -rf "$seeds" && mkdir -p "$seeds" "$corpus" "$artifacts"
  [ -d "fuzz/seeds/$t" ] && cp fuzz/seeds/"$t"/* "$seeds"/
  for f in $(seed_files "$t"); do cp "$f" "$seeds/"; done
  if [ -n "${PSMNET_FUZZ_RUNS:-}" ]; then limit="-runs=$PSMNET_FUZZ_RUNS"; else limit="-max_total_time=$SECONDS_PER_TARGET"; fi
  log="$B/fuzz_$t.log"
  echo "== fuzz_$t ($limit, -max_len=$(max_len "$t"))"
  "$B/fuzz/fuzz_$t" "$limit" -max_len="$(max_len "$t")" -rss_limit_mb=2048 -timeout=10 \
    -print_final_stats=1 -artifact_prefix="$artifacts" "$corpus" "$seeds" >"$log" 2>&1
  rc=$?
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  if [ "$rc" -ne 0 ]; then
    { tail -n 60 "$log"
      echo "FAIL fuzz_$t (exit $rc, full log $log); reproducing input:"
      grep -o "Test unit written to .*" "$log" || ls "$artifacts"; } >&2
    echo "fuzz_$t: FAIL after ${execs:-?} executions" > "$B/verdict_$t"
  else
    echo "fuzz_$t: ok, ${execs:-?} executions" > "$B/verdict_$t"
  fi
}

# As many targets at once as there are cores (each libFuzzer run is one process on one core): the same
# fuzzing time per target in half the wall time on a 2-core CI machine.
jobs_at_once=$(nproc 2>/dev/null || echo 1)
running=0
for t in $TARGETS; do
  rm -f "$B/verdict_$t"
  fuzz_one "$t" &
  running=$((running + 1))
  if [ "$running" -ge "$jobs_at_once" ]; then wait -n; running=$((running - 1)); fi
done
wait
status=0
for t in $TARGETS; do
  if [ -f "$B/verdict_$t" ]; then cat "$B/verdict_$t"; else echo "fuzz_$t: FAIL (no verdict)"; status=1; fi
  grep -q ': ok,' "$B/verdict_$t" 2>/dev/null || status=1
done
exit $status
