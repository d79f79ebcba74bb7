#!/usr/bin/env bash
# Instructions per path-step of each sampler, counted by callgrind.
#
#   scripts/instructions.sh BINARY [--scenario FILE --sampler S] [--paths N]
#
# Without options: free on data/scenarios/paper-free.toml, weighted and closed-loop on
# data/scenarios/paper-quadratic-target.toml. For each, `cito run` is counted twice
# under `valgrind --tool=callgrind` with one thread, N = 20000 paths, K = 100 and
# K = 200 steps; the difference of the total instruction counts (callgrind's
# "Collected"/"I refs") divided by N × 100 is the cost of one path-step with process
# start, scenario loading and the fixed part of the Parquet write cancelled out (the
# extra 100 output rows stay in; they are a few instructions per path-step at most).
#
# Why instruction counts: the machine is a shared VM whose speed moves by ±30 %, while
# the instruction count of a deterministic run is the same from run to run (to a few
# hundred instructions), so a 3 % budget can be checked at all.
#
# Note: valgrind emulates a CPU without AVX-512; a binary that picks its kernels at run
# time takes the AVX2 (or narrower) path under it. Compare binaries with this script
# only, never with perf counters of a native run.
set -euo pipefail

usage() {
    echo "usage: $0 BINARY [--scenario FILE --sampler free|weighted|closed-loop] [--paths N]" >&2
    exit 2
}

[[ $# -ge 1 ]] || usage
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=$1
shift
[[ -x $BIN ]] || { echo "instructions: $BIN is not an executable" >&2; exit 2; }
BIN=$(cd "$(dirname "$BIN")" && pwd)/$(basename "$BIN")

SCENARIO=""
SAMPLER=""
N=20000
while [[ $# -gt 0 ]]; do
    case $1 in
    --scenario) SCENARIO=${2:?}; shift 2 ;;
    --sampler) SAMPLER=${2:?}; shift 2 ;;
    --paths) N=${2:?}; shift 2 ;;
    *) usage ;;
    esac
done
if [[ -n $SCENARIO || -n $SAMPLER ]]; then
    [[ -n $SCENARIO && -n $SAMPLER ]] || { echo "instructions: give both --scenario and --sampler" >&2; exit 2; }
    [[ -f $SCENARIO ]] || { echo "instructions: no scenario file $SCENARIO" >&2; exit 2; }
    CASES=("$SAMPLER $SCENARIO")
else
    CASES=("free $ROOT/data/scenarios/paper-free.toml"
        "weighted $ROOT/data/scenarios/paper-quadratic-target.toml"
        "closed-loop $ROOT/data/scenarios/paper-quadratic-target.toml")
fi

if ! command -v valgrind >/dev/null 2>&1; then
    echo "instructions: valgrind is not installed (apt-get update && apt-get install -y valgrind)" >&2
    exit 2
fi

# The outputs of the measured runs are of no interest: a scratch directory, removed
# whatever happens.
WORK=$(mktemp -d "${TMPDIR:-/tmp}/instructions.XXXXXX")
trap 'rm -rf "$WORK"' EXIT

# ir SAMPLER SCENARIO STEPS: the total instruction count of one run.
ir() {
    local sampler=$1 scenario=$2 steps=$3 log
    log="$WORK/callgrind-$sampler-$steps.log"
    if ! valgrind --tool=callgrind --callgrind-out-file=/dev/null \
        "$BIN" run "$scenario" --sampler "$sampler" --paths "$N" --steps "$steps" \
        --seed 1 --threads 1 --quiet --out "$WORK/out-$sampler-$steps.parquet" \
        >"$log" 2>&1; then
        echo "instructions: the run failed under valgrind:" >&2
        cat "$log" >&2
        exit 3
    fi
    # "==PID== Collected : 123" (newer valgrind) or "==PID== I   refs:      1,234,567".
    local n
    n=$(sed -n 's/^==[0-9]*== Collected : *\([0-9]*\).*/\1/p' "$log" | tail -n 1)
    if [[ -z $n ]]; then
        n=$(sed -n 's/^==[0-9]*== I *refs: *\([0-9,]*\).*/\1/p' "$log" | tail -n 1 | tr -d ,)
    fi
    [[ -n $n ]] || { echo "instructions: no instruction total in the valgrind output:" >&2; cat "$log" >&2; exit 3; }
    echo "$n"
}

START=$SECONDS
echo "instructions per path-step (callgrind, 1 thread, N = $N, seed 1; (Ir(200) - Ir(100)) / (N * 100))"
printf '%-12s %-28s %16s %16s %10s\n' sampler scenario 'Ir(K=100)' 'Ir(K=200)' 'Ir/p-step'
for case in "${CASES[@]}"; do
    sampler=${case%% *}
    scenario=${case#* }
    a=$(ir "$sampler" "$scenario" 100)
    b=$(ir "$sampler" "$scenario" 200)
    per=$(awk -v a="$a" -v b="$b" -v n="$N" 'BEGIN { printf "%.2f", (b - a) / (n * 100) }')
    printf '%-12s %-28s %16s %16s %10s\n' "$sampler" "$(basename "$scenario" .toml)" "$a" "$b" "$per"
done
echo "($((SECONDS - START)) s)"
