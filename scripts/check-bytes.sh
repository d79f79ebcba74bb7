#!/usr/bin/env bash
# Byte-identity check of every output of `cito`.
#
#   scripts/check-bytes.sh BINARY OUTDIR
#       Runs a fixed list of commands with BINARY, every output file (Parquet, CSV,
#       PNG, SVG, every stdout, every non-empty stderr but that of `figures`, the exit codes)
#       into OUTDIR (created; must be empty or missing), then writes the sha256 of
#       every file, sorted by name, to OUTDIR/SHA256SUMS. Works from any directory.
#       Exit 3 (with the command and its stderr) when a command's exit status is not
#       the expected one: such a binary already fails the check.
#
#   scripts/check-bytes.sh --compare DIR_A DIR_B
#       cmp of every file of A against B (and B's files missing in A); exit 1 naming
#       each differing or missing file, 0 when the two trees are byte-identical.
#
# Why it is built this way:
# * The commands run in a scratch directory that holds a symlink `data` to the repo's
#   data/ and writes to `out/…`: every path that could reach an output (titles of
#   plots, error messages, metadata) is then relative and the same whatever OUTDIR
#   and wherever the script is started from.
# * stdout is part of the output (expect, validate and plan print their results), so
#   each command's stdout is kept as NAME.stdout, and so is stderr (NAME.stderr, when
#   not empty: error messages, warnings), except for `cito figures`, whose stderr
#   carries wall-clock times. Exit codes go to EXIT_CODES.
# * Sizes are small (3000 paths, 60 steps) so that the whole list runs in well under
#   three minutes on the shared 2-core machine; block sizes 1000 and 999 make several
#   blocks, a partial last block and a SIMD remainder, and --threads 1 vs 2 the two
#   merge schedules.
set -euo pipefail

usage() {
    echo "usage: $0 BINARY OUTDIR" >&2
    echo "       $0 --compare DIR_A DIR_B" >&2
    exit 2
}

# ---------------------------------------------------------------- --compare
if [[ ${1:-} == --compare ]]; then
    [[ $# -eq 3 ]] || usage
    a=$2
    b=$3
    [[ -d $a ]] || { echo "check-bytes: $a is not a directory" >&2; exit 2; }
    [[ -d $b ]] || { echo "check-bytes: $b is not a directory" >&2; exit 2; }
    bad=0
    n=0
    # Files of A, sorted, as paths relative to A (subdirectories included).
    while IFS= read -r -d '' f; do
        f=${f#./}
        n=$((n + 1))
        if [[ ! -e $b/$f ]]; then
            echo "MISSING in $b: $f"
            bad=$((bad + 1))
        elif ! cmp -s "$a/$f" "$b/$f"; then
            echo "DIFFERS: $f ($(cmp "$a/$f" "$b/$f" 2>&1 | head -n 1))"
            bad=$((bad + 1))
        fi
    done < <(cd "$a" && find . -type f -print0 | LC_ALL=C sort -z)
    # Files only B has are differences too: an output the other binary did not write.
    while IFS= read -r -d '' f; do
        f=${f#./}
        if [[ ! -e $a/$f ]]; then
            echo "MISSING in $a: $f"
            bad=$((bad + 1))
        fi
    done < <(cd "$b" && find . -type f -print0 | LC_ALL=C sort -z)
    if [[ $bad -ne 0 ]]; then
        echo "check-bytes: $bad file(s) differ or are missing ($n files in $a)"
        exit 1
    fi
    echo "check-bytes: all $n files identical"
    exit 0
fi

# ---------------------------------------------------------------- producing
[[ $# -eq 2 ]] || usage
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=$1
OUTDIR=$2
[[ -x $BIN ]] || { echo "check-bytes: $BIN is not an executable" >&2; exit 2; }
# Absolute: the commands run from a scratch directory.
BIN=$(cd "$(dirname "$BIN")" && pwd)/$(basename "$BIN")
mkdir -p "$OUTDIR"
OUTDIR=$(cd "$OUTDIR" && pwd)
if [[ -n $(ls -A "$OUTDIR") ]]; then
    # Refuse rather than delete: a stale file would be compared as if just written.
    echo "check-bytes: $OUTDIR is not empty; give a new or empty directory" >&2
    exit 2
fi

# The bundled scenarios, fixed here so that the list does not change silently; the
# glob check below says so if data/scenarios/ gained or lost a file.
SCENARIOS=(linear-4d-target linear-free linear-target paper-double-well paper-ekf
    paper-free paper-log-barrier paper-quadratic-target)
# Scenarios with a [potential]: weighted and closed-loop run on these (closed-loop is
# refused without one; that refusal is an error case below).
POTENTIAL=(linear-4d-target linear-target paper-double-well paper-ekf
    paper-log-barrier paper-quadratic-target)
found=$(cd "$ROOT/data/scenarios" && ls -1 ./*.toml | sed 's|^\./||; s|\.toml$||' | tr '\n' ' ')
if [[ "$found" != "${SCENARIOS[*]} " ]]; then
    echo "check-bytes: warning: data/scenarios/ holds [$found], the list is [${SCENARIOS[*]}]" >&2
fi

WORK=$(mktemp -d "${TMPDIR:-/tmp}/check-bytes.XXXXXX")
trap 'rm -rf "$WORK"' EXIT
ln -s "$ROOT/data" "$WORK/data"
mkdir "$WORK/out" "$WORK/in" "$WORK/log"
cd "$WORK"

START=$SECONDS
NCMD=0

# c NAME RC ARGS...: runs `cito ARGS`, its stdout into out/NAME.stdout and its stderr
# into out/NAME.stderr (removed when empty, so that a new message shows as a new file);
# the exit status must be RC, else the script stops with the stderr shown. Only
# `cito figures` prints wall times on stderr: for it, STDERR_TO_LOG=1 sends stderr
# to log/ instead, out of the comparison.
STDERR_TO_LOG=0
c() {
    local name=$1 want=$2
    shift 2
    local err="out/$name.stderr"
    [[ $STDERR_TO_LOG == 1 ]] && err="log/$name.stderr"
    local rc=0
    "$BIN" "$@" >"out/$name.stdout" 2>"$err" || rc=$?
    NCMD=$((NCMD + 1))
    echo "$name $rc" >>out/EXIT_CODES
    if [[ $rc -ne $want ]]; then
        echo "check-bytes: \`cito $*\` exited $rc, expected $want; stderr:" >&2
        cat "$err" >&2
        exit 3
    fi
    [[ -s $err ]] || rm -f "$err"
}

sc() { echo "data/scenarios/$1.toml"; }
has_potential() {
    local s
    for s in "${POTENTIAL[@]}"; do [[ $s == "$1" ]] && return 0; done
    return 1
}

SIZE=(--paths 3000 --steps 60 --seed 7 --quiet)

# ---- cito run: every scenario × every sampler that applies.
for s in "${SCENARIOS[@]}"; do
    samplers=(free)
    has_potential "$s" && samplers+=(weighted closed-loop)
    for m in "${samplers[@]}"; do
        # Default block (4096 > 3000: one partial block), default threads.
        c "run-$s-$m" 0 run "$(sc "$s")" --sampler "$m" "${SIZE[@]}" \
            --out "out/run-$s-$m.parquet"
        # With recorded paths (5 paths, every 7th step and the last one: 60 % 7 ≠ 0).
        c "run-$s-$m-paths" 0 run "$(sc "$s")" --sampler "$m" "${SIZE[@]}" \
            --out "out/run-$s-$m-p.parquet" --paths-out "out/run-$s-$m-paths.parquet" \
            --paths-keep 5 --paths-every 7
        # Several blocks, 1 and 2 threads (the two files must also be equal to each
        # other; --compare of two binaries checks each against its twin of the baseline).
        for t in 1 2; do
            c "run-$s-$m-b1000-t$t" 0 run "$(sc "$s")" --sampler "$m" "${SIZE[@]}" \
                --block 1000 --threads "$t" --out "out/run-$s-$m-b1000-t$t.parquet"
        done
        # A block that is not a multiple of the SIMD width, and a partial last block.
        c "run-$s-$m-b999" 0 run "$(sc "$s")" --sampler "$m" "${SIZE[@]}" \
            --block 999 --threads 2 --out "out/run-$s-$m-b999.parquet" \
            --paths-out "out/run-$s-$m-b999-paths.parquet" --paths-keep 3 --paths-every 10
    done
done

# ---- weighted: every resampler, and the resampling thresholds 0 (never), 1 (always).
for s in paper-quadratic-target linear-target paper-log-barrier; do
    for r in systematic stratified multinomial residual; do
        c "run-$s-weighted-$r" 0 run "$(sc "$s")" --sampler weighted "${SIZE[@]}" \
            --block 1000 --resampler "$r" --out "out/run-$s-weighted-$r.parquet" \
            --paths-out "out/run-$s-weighted-$r-paths.parquet" --paths-keep 4 --paths-every 5
    done
done
for th in 0 1 0.9; do
    c "run-paper-quadratic-target-weighted-th$th" 0 run "$(sc paper-quadratic-target)" \
        --sampler weighted "${SIZE[@]}" --block 1000 --resample-threshold "$th" \
        --out "out/run-paper-quadratic-target-weighted-th$th.parquet"
done

# The weighted sampler runs without a potential too (every weight is 1): kept, since it
# is a path of the code (no reweighting, no resampling) that the paper runs never take.
for s in linear-free paper-free; do
    c "run-$s-weighted" 0 run "$(sc "$s")" --sampler weighted "${SIZE[@]}" --block 1000 \
        --out "out/run-$s-weighted.parquet" --paths-out "out/run-$s-weighted-paths.parquet" \
        --paths-keep 3 --paths-every 9
done

# ---- closed-loop from drawn starts, on every scenario with a potential; --strict on one.
for s in "${POTENTIAL[@]}"; do
    c "run-$s-closed-loop-drawn" 0 run "$(sc "$s")" --sampler closed-loop "${SIZE[@]}" \
        --block 1000 --closed-loop-drawn --out "out/run-$s-closed-loop-drawn.parquet" \
        --paths-out "out/run-$s-closed-loop-drawn-paths.parquet" --paths-keep 4 --paths-every 6
done
c run-paper-quadratic-target-closed-loop-strict 0 run "$(sc paper-quadratic-target)" \
    --sampler closed-loop "${SIZE[@]}" --strict --out out/run-pqt-cl-strict.parquet
c run-paper-free-free-strict 0 run "$(sc paper-free)" \
    --sampler free "${SIZE[@]}" --strict --out out/run-pf-free-strict.parquet

# ---- a longer run of each paper sampler (more steps: drift of the accumulators).
c run-long-free 0 run "$(sc paper-free)" --sampler free --paths 2000 --steps 1000 \
    --seed 11 --block 512 --quiet --out out/run-long-free.parquet
c run-long-weighted 0 run "$(sc paper-quadratic-target)" --sampler weighted --paths 2000 \
    --steps 1000 --seed 11 --block 512 --quiet --out out/run-long-weighted.parquet
c run-long-closed-loop 0 run "$(sc paper-quadratic-target)" --sampler closed-loop \
    --paths 2000 --steps 1000 --seed 11 --block 512 --quiet --out out/run-long-closed-loop.parquet

# ---- a larger ensemble of each paper sampler: 5 blocks of the default 4096 (the last
# one partial), 2 threads, resampling across blocks.
c run-big-free 0 run "$(sc paper-free)" --sampler free --paths 20000 --steps 300 \
    --seed 12 --quiet --out out/run-big-free.parquet
c run-big-weighted 0 run "$(sc paper-quadratic-target)" --sampler weighted --paths 20000 \
    --steps 300 --seed 12 --quiet --out out/run-big-weighted.parquet
c run-big-closed-loop 0 run "$(sc paper-quadratic-target)" --sampler closed-loop \
    --paths 20000 --steps 300 --seed 12 --quiet --out out/run-big-closed-loop.parquet

# ---- cito moments: every scenario at its own K, and the variants at K = 60.
for s in "${SCENARIOS[@]}"; do
    c "moments-$s" 0 moments "$(sc "$s")" --out "out/moments-$s.parquet"
    c "moments-$s-k60-drawn" 0 moments "$(sc "$s")" --steps 60 --closed-loop-drawn \
        --out "out/moments-$s-k60-drawn.parquet"
    c "moments-$s-k60-nct" 0 moments "$(sc "$s")" --steps 60 --no-counter-term \
        --out "out/moments-$s-k60-nct.parquet"
done

# ---- cito expect: several terminal kinds, a grid file, threads/blocks, the identity.
printf 'x1,x2\n0.2,-0.1\n0.35,0.1\n0.5,0.5\n' >in/grid.csv
EX=(--paths 20000 --seed 1)
c expect-lt-x1 0 expect "$(sc linear-target)" --terminal x1 "${EX[@]}" --steps 5 \
    --from 0.2,-0.1 --from 0.35,0.1 --from 0.5,0.5 --out out/expect-lt-x1.parquet
c expect-lt-x1x2-t1 0 expect "$(sc linear-target)" --terminal 'x1*x2' "${EX[@]}" \
    --steps 5 --block 1000 --threads 1 --grid in/grid.csv --out out/expect-lt-x1x2-t1.parquet
c expect-lt-x1x2-t2 0 expect "$(sc linear-target)" --terminal 'x1*x2' "${EX[@]}" \
    --steps 5 --block 1000 --threads 2 --grid in/grid.csv --out out/expect-lt-x1x2-t2.parquet
c expect-lf-exp 0 expect "$(sc linear-free)" --terminal exp:0.5,-0.3 "${EX[@]}" \
    --steps 20 --from 0.1,0.2 --from -0.3,0.4 --out out/expect-lf-exp.parquet
c expect-pqt-box 0 expect "$(sc paper-quadratic-target)" --terminal 'box:0.1..0.3,-inf..0' \
    "${EX[@]}" --steps 3 --from 0.5,0.5 --from 0.2,-0.1 --out out/expect-pqt-box.parquet
c expect-plb-call 0 expect "$(sc paper-log-barrier)" --terminal call:x1:0.5 "${EX[@]}" \
    --steps 2 --from 0.5,0.5 --out out/expect-plb-call.parquet
c expect-pdw-put 0 expect "$(sc paper-double-well)" --terminal put:x2:0.1 "${EX[@]}" \
    --steps 2 --from 0.1,0.1 --block 999 --out out/expect-pdw-put.parquet
c expect-ekf-const 0 expect "$(sc paper-ekf)" --terminal const:2 "${EX[@]}" \
    --steps 2 --from 0.5,0.5 --out out/expect-ekf-const.parquet
c expect-lt-identity-x1 0 expect "$(sc linear-target)" --terminal x1 "${EX[@]}" \
    --steps 5 --identity --replicates 4 --particles 5000
c expect-pqt-identity-const 0 expect "$(sc paper-quadratic-target)" --terminal const \
    "${EX[@]}" --steps 3 --identity --replicates 3 --particles 4000 --block 1000
c expect-pf-identity-x2 0 expect "$(sc paper-free)" --terminal x2 "${EX[@]}" \
    --steps 3 --identity --replicates 3 --particles 3000

# ---- cito validate: the exact suite at CI size (pass, and a perturbed fail), one
# single case, the paper suite at a tiny size, and --calibrate over a few seeds.
c validate-exact 0 validate --suite data/validation/exact.toml --paths 2000 --steps 30 \
    --quiet --report out/validate-exact.parquet
c validate-exact-perturbed 1 validate --suite data/validation/exact.toml --paths 2000 \
    --steps 30 --perturb drift=1.5 --quiet --report out/validate-exact-perturbed.parquet
c validate-lt-weighted 0 validate "$(sc linear-target)" --sampler weighted --paths 1000 \
    --replicates 5 --steps 20 --seed 5 --resampler residual --block 300 --quiet \
    --report out/validate-lt-weighted.parquet
c validate-paper 0 validate --suite data/validation/paper.toml --paths 1000 --steps 40 \
    --every 5 --replicates 4 --quiet --report out/validate-paper.parquet
c validate-calibrate 0 validate "$(sc linear-free)" --sampler free --paths 500 --steps 10 \
    --seed 3 --calibrate --seeds 5 --quiet --report out/validate-calibrate.parquet

# ---- cito plan (the weighted plan runs a pilot ensemble).
c plan-lf-halfwidth 0 plan "$(sc linear-free)" --sampler free --half-width 0.1 --steps 50
c plan-lf-detect 0 plan "$(sc linear-free)" --sampler free --detect drift=1.05 --steps 50
c plan-lt-weighted 0 plan "$(sc linear-target)" --sampler weighted --half-width 0.2 \
    --steps 20 --pilot-paths 500 --replicates 5

# ---- cito observe: the bundled EKF series (all 5000 steps) and a short one.
c observe-ekf 0 observe "$(sc paper-ekf)" --seed 20261212 --out out/observe-ekf.csv
c observe-ekf-k60 0 observe "$(sc paper-ekf)" --seed 3 --steps 60 --out out/observe-ekf-k60.csv

# ---- cito plot, from the files above (PNG and SVG).
c plot-paths 0 plot paths out/run-paper-quadratic-target-closed-loop-paths.parquet \
    --reference out/moments-paper-quadratic-target.parquet --out out/plot-paths.png
c plot-controls 0 plot paths out/run-paper-quadratic-target-closed-loop-paths.parquet \
    --control --out out/plot-controls.svg
c plot-moments 0 plot moments out/run-paper-quadratic-target-weighted-b1000-t1.parquet \
    --reference out/moments-paper-quadratic-target.parquet --out out/plot-moments.png
c plot-moments-cl 0 plot moments out/run-paper-quadratic-target-closed-loop-b1000-t1.parquet \
    --control --out out/plot-moments-cl.svg
c plot-validation 0 plot validation out/validate-exact.parquet --out out/plot-validation.png
c plot-validation-case 0 plot validation out/validate-paper.parquet --case 2 \
    --out out/plot-validation-case.svg

# ---- cito figures at the gallery's own sizes (8 s on this machine) with the tables
# behind the figures, and a reduced SVG set with one thread.
STDERR_TO_LOG=1
c figures 0 figures --out-dir out/figures --keep-data
c figures-small 0 figures --out-dir out/figures-small --paths 1000 --steps 400 --format svg \
    --threads 1 --width 800 --height 500
STDERR_TO_LOG=0

# ---- error cases: the message on stderr is output too (exit status 2).
c err-closed-loop-no-potential 2 run "$(sc paper-free)" --sampler closed-loop \
    "${SIZE[@]}" --out out/never.parquet
c err-barrier-k5000 2 moments "$(sc paper-log-barrier)" --steps 5000 --out out/never.parquet
c err-ekf-nct 2 moments "$(sc paper-ekf)" --no-counter-term --out out/never.parquet
c err-expect-bad-terminal 2 expect "$(sc linear-target)" --terminal x3 "${EX[@]}" \
    --from 0.1,0.2 --out out/never.parquet
c err-observe-no-observation 2 observe "$(sc paper-free)" --seed 1 --out out/never.csv

# Nothing may have written the file of a failed command.
if [[ -e out/never.parquet || -e out/never.csv ]]; then
    echo "check-bytes: a failed command left an output file" >&2
    exit 3
fi

# ---- collect and hash.
cp -R out/. "$OUTDIR/"
(cd "$OUTDIR" && find . -type f ! -name SHA256SUMS -print0 | LC_ALL=C sort -z |
    xargs -0 sha256sum >SHA256SUMS)
echo "check-bytes: $NCMD commands, $(($(wc -l <"$OUTDIR/SHA256SUMS"))) files in $OUTDIR ($((SECONDS - START)) s)"
